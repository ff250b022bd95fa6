//! The `massmuscle` command. It parses input and calls the library; no
//! physics lives here. Exit status: 0 success, 1 a simulation failed,
//! 2 bad input.

use clap::{Args, Parser, Subcommand};
use massmuscle::config::{
    PrestretchSetting, ProtocolKind, SimulationConfig, DEFAULT_ATOL, DEFAULT_RTOL,
};
use massmuscle::Error;
use std::path::PathBuf;
use std::process::ExitCode;
use std::time::Instant;

mod study_cmd;

/// Mass-enhanced Hill-type muscle simulations: a chain of point masses
/// joined by contractile segments, scaled from a rat muscle (1 g) to an
/// elephant's (16 kg). SI units; shortening is a negative strain rate.
#[derive(Parser)]
#[command(name = "massmuscle", version, about, long_about = None)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    /// Run one simulation and report its maximum strain rate.
    Simulate(Box<SimulateArgs>),
    /// Reproduce the whole study: simulations I and II over scale x
    /// activation x fibre, Figure S1, tables, figures and a report.
    Study(study_cmd::StudyArgs),
    /// Run a parameter sweep described by a TOML spec, in parallel,
    /// resumably.
    Sweep(study_cmd::SweepArgs),
}

/// Flags shared by every command that describes a simulation. Each flag has
/// a TOML key of the same name for `--config`.
#[derive(Args, Default, Clone)]
pub struct SimulationFlags {
    /// TOML file with the same keys as these flags (flags override it).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Fibre type preset [default: fast].
    #[arg(long, value_parser = ["slow", "fast"])]
    fibre: Option<String>,
    /// Custom maximum unloaded strain rate, 1/s (negative); overrides the preset.
    #[arg(long, allow_hyphen_values = true)]
    epsdot0: Option<f64>,
    /// Custom force-velocity curvature k (> 0); overrides the preset.
    #[arg(long, allow_hyphen_values = true)]
    curvature: Option<f64>,
    /// Activation q in (0, 1] [default: 1.0].
    #[arg(long, allow_hyphen_values = true)]
    activation: Option<f64>,
    /// Linear scale factor of the rat plantaris (1 = 1.05 g, 25 = 16.33 kg) [default: 1].
    #[arg(long, conflicts_with = "mass", allow_hyphen_values = true)]
    scale: Option<f64>,
    /// Muscle mass in kg (solves for the scale factor) instead of --scale.
    #[arg(long, allow_hyphen_values = true)]
    mass: Option<f64>,
    /// Number of point masses N >= 2, the fixed one included [default: 16].
    #[arg(long)]
    masses: Option<usize>,
    /// External force as a fraction of F0 [default: 0.01].
    #[arg(long, allow_hyphen_values = true)]
    load: Option<f64>,
    /// Relative tolerance.
    #[arg(long, help = format!("Relative tolerance [default: {DEFAULT_RTOL:e}; peak strain rate accurate to < 1e-6 relative]"), allow_hyphen_values = true)]
    rtol: Option<f64>,
    /// Absolute tolerance.
    #[arg(long, help = format!("Absolute tolerance, dimensionless: times L0 for positions, L0 |epsdot0| for velocities [default: {DEFAULT_ATOL:e}]"), allow_hyphen_values = true)]
    atol: Option<f64>,
    /// Integrate to exactly T seconds instead of the stop rules; the peak is the extremum over [0, T].
    #[arg(long, value_name = "T", allow_hyphen_values = true)]
    t_end: Option<f64>,
    /// Give up at this time, s [default: 100 / |epsdot0|].
    #[arg(long, allow_hyphen_values = true)]
    time_limit: Option<f64>,
    /// Stop when any segment strain reaches this value [default: -0.5].
    #[arg(long, allow_hyphen_values = true)]
    strain_limit: Option<f64>,
    /// isotonic (simulation I) or prestretch (simulation II) [default: isotonic].
    #[arg(long)]
    protocol: Option<String>,
    /// Simulation II initial strain: "auto" or a number in (0, 0.5] [default: auto].
    #[arg(long)]
    prestretch: Option<String>,
    /// Step limit of the integrator [default: 1000000].
    #[arg(long)]
    max_steps: Option<usize>,
    /// Skip the energy accounting (work of segments and load) in the summary.
    #[arg(long)]
    no_energy: bool,
}

impl SimulationFlags {
    /// The configuration: the `--config` file (if any) overridden by flags.
    pub fn to_config(&self) -> Result<SimulationConfig, Error> {
        let flags = SimulationConfig {
            fibre: self.fibre.clone(),
            epsdot0: self.epsdot0,
            curvature: self.curvature,
            activation: self.activation,
            scale: self.scale,
            mass: self.mass,
            masses: self.masses,
            load: self.load,
            rtol: self.rtol,
            atol: self.atol,
            t_end: self.t_end,
            time_limit: self.time_limit,
            strain_limit: self.strain_limit,
            protocol: self
                .protocol
                .as_deref()
                .map(str::parse::<ProtocolKind>)
                .transpose()?,
            prestretch: self
                .prestretch
                .as_deref()
                .map(str::parse::<PrestretchSetting>)
                .transpose()?,
            max_steps: self.max_steps,
            energy: self.no_energy.then_some(false),
            ..Default::default()
        };
        let base = match &self.config {
            Some(path) => SimulationConfig::from_toml_file(path)?,
            None => SimulationConfig::default(),
        };
        let mut merged = base.merged_with(&flags);
        // A flag's --scale or --mass replaces the file's choice of either.
        if flags.scale.is_some() {
            merged.mass = None;
        }
        if flags.mass.is_some() {
            merged.scale = None;
        }
        Ok(merged)
    }
}

#[derive(Args)]
struct SimulateArgs {
    #[command(flatten)]
    sim: SimulationFlags,
    /// Write timeseries.csv, segments.csv, timeseries.sto, summary.json and config.toml here.
    #[arg(long, value_name = "DIR")]
    out: Option<PathBuf>,
    /// Print the summary JSON on standard output (and nothing else).
    #[arg(long)]
    json: bool,
}

fn simulate(args: &SimulateArgs) -> Result<(), Error> {
    let plan = args.sim.to_config()?.resolve()?;
    let start = Instant::now();
    let outcome = massmuscle::simulate(&plan, args.out.is_some())?;
    let wall = start.elapsed().as_secs_f64();
    if let Some(dir) = &args.out {
        massmuscle::output::write_run_folder(dir, &outcome, wall)?;
    }
    if args.json {
        let summary = massmuscle::output::summary::summary_json(&outcome, wall);
        println!(
            "{}",
            serde_json::to_string_pretty(&summary).expect("JSON of plain values")
        );
    } else {
        let m = &plan.muscle;
        println!(
            "{} muscle, {:.4} kg (scale {:.4}), activation {}, N = {}, load {} F0, {}",
            m.fibre.name,
            m.mass(),
            m.scale,
            m.activation,
            m.masses,
            m.load,
            plan.protocol
        );
        if let Some(p) = outcome.prestretch {
            println!("prestretch            {p:.9}");
        }
        println!("status                {}", outcome.status.as_str());
        match outcome.status {
            massmuscle::Status::PeakNotInterior => println!(
                "  (no interior peak: the run stopped by {:?} first; the values are its end. A lower --strain-limit lets it run on)",
                outcome.stop_reason
            ),
            massmuscle::Status::Unreachable => {
                println!("  (no prestretch in (0, 0.5] puts the peak at L0; the best found is reported)")
            }
            _ => {}
        }
        println!(
            "max strain rate       {:.9e} 1/s (shortening < 0)",
            outcome.max_strain_rate
        );
        println!("  / epsdot0           {:.9}", outcome.max_strain_rate_ratio);
        println!("t at peak             {:.9e} s", outcome.t_peak);
        println!("L/L0 at peak          {:.9}", outcome.length_at_peak);
        let s = outcome.stats;
        println!(
            "solver                {} steps ({} rejected), {} rhs, {} jacobians, {} LU, {:.3} s",
            s.steps, s.rejected_steps, s.rhs_evals, s.jacobian_evals, s.lu_decompositions, wall
        );
        if let Some(dir) = &args.out {
            println!("wrote                 {}", dir.display());
        }
    }
    Ok(())
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match &cli.command {
        Command::Simulate(args) => simulate(args),
        Command::Study(args) => study_cmd::study(args),
        Command::Sweep(args) => study_cmd::sweep(args),
    };
    match result {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => {
            eprintln!("error: {e}");
            match e {
                Error::Config(_) => ExitCode::from(2),
                Error::Simulation(s) => {
                    if s.message.contains("collapsed") {
                        eprintln!("hint: the muscle shortened to zero length; stop earlier (a shorter --t-end, or the default stop rules with --strain-limit)");
                    } else {
                        eprintln!("hint: tighten --rtol or raise --max-steps");
                    }
                    ExitCode::from(1)
                }
                Error::Io { .. } | Error::Other(_) => ExitCode::from(1),
            }
        }
    }
}
