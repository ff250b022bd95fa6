//! The seed study against the continuum (docs/continuum.md): the
//! convergence study (`massmuscle study --name convergence`, every point of
//! the seed grid with `masses = "auto"`), its table of the N = 16 results'
//! discretisation error, the collapse of the strain-rate ratio in the
//! inertia number `Pi = |epsdot0| L0 sqrt(rho / sigma0)`, and `Pi` of real
//! muscles. The seed study's report reads the convergence study's
//! `convergence.json` when it is in the study folder's `convergence/`.

use super::runner::{run_sweep, PointResult, SweepOptions};
use super::spec::{SweepSpec, STUDY_SPEC};
use crate::error::Error;
use crate::output::figures::{panel_figure, PanelData, PanelFigure};
use crate::output::write_atomic;
use crate::protocol::continuum::LimitStatus;
use crate::protocol::Status;
use serde::{Deserialize, Serialize};
use std::fmt::Write as _;
use std::path::Path;
use std::time::Instant;

/// `n-tol` of the convergence study.
pub const CONVERGENCE_TOLERANCE: f64 = 1e-4;
/// `n-max` of the convergence study.
pub const CONVERGENCE_MAX_MASSES: usize = 256;
/// The subfolder of a seed study folder the report looks in.
pub const CONVERGENCE_DIR: &str = "convergence";
/// The convergence study's rows, as the report reads them.
pub const CONVERGENCE_JSON: &str = "convergence.json";
/// The N whose error the table reports (the seed study's).
pub const SEED_MASSES: usize = 16;
/// The metric the table reports.
const METRIC: &str = "max_strain_rate_ratio";

/// The seed study's spec with `masses = "auto"`.
pub fn convergence_spec() -> String {
    STUDY_SPEC.replace(
        "masses = 16",
        &format!(
            "masses = \"auto\"\nn-tol = {CONVERGENCE_TOLERANCE:e}\nn-max = {CONVERGENCE_MAX_MASSES}"
        ),
    )
}

/// One grid point of the convergence table.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ConvergenceRow {
    /// `I` or `II`.
    pub simulation: String,
    /// `slow` or `fast`.
    pub fibre: String,
    /// Activation, as written in the spec.
    pub activation: String,
    /// Scale factor, as written in the spec.
    pub scale: String,
    /// Muscle mass, kg.
    pub mass_kg: f64,
    /// The finest run's status (`ok`, `peak_not_interior`, ...).
    pub status: Status,
    /// `max_strain_rate_ratio` at N = 16.
    pub at_16: f64,
    /// Its continuum value (extrapolated where a power law holds).
    pub continuum: f64,
    /// The estimated discretisation error of the finest N, absolute.
    pub error: f64,
    /// Observed order in N.
    pub order: Option<f64>,
    /// How the sequence converged.
    pub limit: LimitStatus,
    /// The N run.
    pub masses: Vec<usize>,
}

impl ConvergenceRow {
    /// `|ratio(16) - continuum| / |continuum|`.
    pub fn relative_error_16(&self) -> f64 {
        ((self.at_16 - self.continuum) / self.continuum).abs()
    }
}

fn coord<'a>(r: &'a PointResult, key: &str) -> Option<&'a str> {
    r.coordinates
        .iter()
        .find(|(k, _)| k == key)
        .map(|(_, v)| v.as_str())
}

/// The table's rows from a convergence sweep's results (points that
/// failed or have no N = 16 value are left out).
pub fn convergence_rows(results: &[PointResult]) -> Vec<ConvergenceRow> {
    results
        .iter()
        .filter_map(|r| {
            let c = r.continuum.as_ref()?;
            let m = c.metric(METRIC)?;
            let i = m.masses.iter().position(|n| *n == SEED_MASSES)?;
            Some(ConvergenceRow {
                simulation: r.simulation.clone(),
                fibre: coord(r, "fibre")?.to_string(),
                activation: coord(r, "activation")?.to_string(),
                scale: coord(r, "scale")?.to_string(),
                mass_kg: r.mass_kg,
                status: r.status,
                at_16: m.values[i],
                continuum: m.value,
                error: m.error,
                order: m.order,
                limit: m.status,
                masses: m.masses.clone(),
            })
        })
        .collect()
}

/// What the convergence study did.
#[derive(Debug)]
pub struct ConvergenceReport {
    /// The rows of its table.
    pub rows: Vec<ConvergenceRow>,
    /// Points computed in this run / resumed.
    pub computed: usize,
    /// Points found done.
    pub resumed: usize,
    /// Wall time, s.
    pub wall_seconds: f64,
}

/// Runs (or resumes) the convergence study into `dir`: the sweep
/// (`convergence.csv`, with the continuum columns), `convergence.json` and
/// `convergence.md`.
pub fn run_convergence_study(
    dir: &Path,
    opts: &SweepOptions,
    progress: &(dyn Fn(usize, usize) + Sync),
) -> Result<ConvergenceReport, Error> {
    let start = Instant::now();
    let text = convergence_spec();
    let spec = SweepSpec::parse(&text)?;
    let opts = SweepOptions {
        table_name: "convergence.csv".into(),
        ..opts.clone()
    };
    let sweep = run_sweep(&spec, &text, dir, &opts, progress)?;
    let rows = convergence_rows(&sweep.results);
    let wall_seconds = start.elapsed().as_secs_f64();
    write_atomic(
        &dir.join(CONVERGENCE_JSON),
        serde_json::to_string_pretty(&serde_json::json!({
            "program": "massmuscle",
            "version": crate::VERSION,
            "n_tol": CONVERGENCE_TOLERANCE,
            "n_max": CONVERGENCE_MAX_MASSES,
            "metric": METRIC,
            "wall_seconds": wall_seconds,
            "sweep_wall_seconds": sweep.wall_seconds,
            "jobs": sweep.jobs,
            "rows": rows,
        }))
        .expect("JSON")
        .as_bytes(),
    )?;
    let md = format!(
        "# The seed study against the continuum\n\nGenerated by massmuscle {} (`massmuscle study --name convergence`; \
         sweep wall time {:.1} s on {} threads, {} points computed, {} resumed).\n\n{}",
        crate::VERSION,
        sweep.wall_seconds,
        sweep.jobs,
        sweep.computed,
        sweep.resumed,
        convergence_markdown(&rows)
    );
    write_atomic(&dir.join("convergence.md"), md.as_bytes())?;
    Ok(ConvergenceReport {
        rows,
        computed: sweep.computed,
        resumed: sweep.resumed,
        wall_seconds,
    })
}

/// The rows a convergence study wrote into `dir`, if it did.
pub fn read_convergence(dir: &Path) -> Option<(Vec<ConvergenceRow>, f64)> {
    let text = std::fs::read_to_string(dir.join(CONVERGENCE_JSON)).ok()?;
    let doc: serde_json::Value = serde_json::from_str(&text).ok()?;
    let rows = serde_json::from_value(doc.get("rows")?.clone()).ok()?;
    Some((rows, doc.get("wall_seconds")?.as_f64()?))
}

/// `x` as a short scientific number.
fn sci(x: f64) -> String {
    format!("{x:.1e}")
}

/// The median of `v` (sorted in place); `None` when empty.
fn median(v: &mut [f64]) -> Option<f64> {
    v.sort_by(f64::total_cmp);
    (!v.is_empty()).then(|| v[v.len() / 2])
}

/// The N-convergence section: the worst and typical relative error of the
/// N = 16 ratio against the continuum over the converged rows, the rows
/// that did not converge, and per simulation and fibre the error of every
/// grid point (rows: activation; columns: scale factor).
pub fn convergence_markdown(rows: &[ConvergenceRow]) -> String {
    let mut md = String::new();
    let _ = writeln!(
        md,
        "## Discretisation error of the N = {SEED_MASSES} results\n\n\
         Every point of the seed grid run with `masses = \"auto\"` (N = 8, 16, 32, ... up to {CONVERGENCE_MAX_MASSES}, \
         n-tol {CONVERGENCE_TOLERANCE:e}; docs/continuum.md). Each cell is `|r(16) - r*| / |r*|` for the ratio \
         r = max_strain_rate / epsdot0, r* its continuum value (Richardson-extrapolated where the N-sequence is one power law). \
         Marks: `~` converged but not a power law (r* is the finest N's value); `!` not converged by N = {CONVERGENCE_MAX_MASSES} \
         (the cell is then against the finest N or an unconfirmed extrapolation: a lower bound of the error); \
         `*` the point's status is not `ok` (simulation I: the strain limit stopped it before its peak; II: `unreachable`).\n"
    );
    for sim in ["I", "II"] {
        let of_sim: Vec<&ConvergenceRow> = rows.iter().filter(|r| r.simulation == sim).collect();
        let converged: Vec<&&ConvergenceRow> =
            of_sim.iter().filter(|r| r.limit.is_converged()).collect();
        let mut errors: Vec<f64> = converged.iter().map(|r| r.relative_error_16()).collect();
        let worst = converged
            .iter()
            .max_by(|a, b| a.relative_error_16().total_cmp(&b.relative_error_16()));
        let typical = median(&mut errors);
        let not: Vec<&&ConvergenceRow> =
            of_sim.iter().filter(|r| !r.limit.is_converged()).collect();
        let _ = writeln!(
            md,
            "- Simulation {sim}: {} of {} points converged; over them the N = 16 error is typically (median) {} and at worst {}{}.",
            converged.len(),
            of_sim.len(),
            typical.map_or("-".into(), sci),
            worst.map_or("-".into(), |w| sci(w.relative_error_16())),
            worst.map_or(String::new(), |w| format!(
                " ({} q={} scale={}, status `{}`)",
                w.fibre, w.activation, w.scale, w.status
            )),
        );
        if !not.is_empty() {
            let statuses: std::collections::BTreeMap<&str, usize> =
                not.iter().fold(Default::default(), |mut m, r| {
                    *m.entry(r.status.as_str()).or_default() += 1;
                    m
                });
            let worst_not = not
                .iter()
                .map(|r| r.relative_error_16())
                .fold(0.0_f64, f64::max);
            let _ = writeln!(
                md,
                "  Not converged by N = {CONVERGENCE_MAX_MASSES}: {} points (statuses {}); their N = 16 error is at least {} at worst.",
                not.len(),
                statuses
                    .iter()
                    .map(|(s, n)| format!("`{s}` {n}"))
                    .collect::<Vec<_>>()
                    .join(", "),
                sci(worst_not)
            );
        }
    }
    let _ = writeln!(md);
    let mut scales: Vec<&str> = vec![];
    let mut activations: Vec<&str> = vec![];
    for r in rows {
        if !scales.contains(&r.scale.as_str()) {
            scales.push(&r.scale);
        }
        if !activations.contains(&r.activation.as_str()) {
            activations.push(&r.activation);
        }
    }
    for sim in ["I", "II"] {
        for fibre in ["slow", "fast"] {
            let _ = writeln!(
                md,
                "### Simulation {sim}, {fibre} fibres: N = 16 error by activation (rows) and scale factor (columns)\n"
            );
            let _ = writeln!(md, "| q | {} |", scales.join(" | "));
            let _ = writeln!(md, "|---|{}", "---|".repeat(scales.len()));
            for a in &activations {
                let cells: Vec<String> = scales
                    .iter()
                    .map(|s| {
                        rows.iter()
                            .find(|r| {
                                r.simulation == sim
                                    && r.fibre == fibre
                                    && r.activation == *a
                                    && r.scale == *s
                            })
                            .map_or(String::new(), |r| {
                                let mark = match r.limit {
                                    LimitStatus::Converged => "",
                                    LimitStatus::ConvergedNotPowerLaw => "~",
                                    LimitStatus::NotConverged => "!",
                                };
                                let star = if r.status == Status::Ok { "" } else { "*" };
                                format!("{}{mark}{star}", sci(r.relative_error_16()))
                            })
                    })
                    .collect();
                let _ = writeln!(md, "| {a} | {} |", cells.join(" | "));
            }
            let _ = writeln!(md);
        }
    }
    md
}

/// A figure curve: its label and `(Pi, ratio, ok)` points.
type Curve = (String, Vec<(f64, f64, bool)>);

/// The inertia number of each of `results`, from the plan of its point of
/// `spec` (0 for an index outside it).
pub fn inertia_numbers(spec: &SweepSpec, results: &[PointResult]) -> Vec<f64> {
    results
        .iter()
        .map(|r| {
            spec.points
                .get(r.index)
                .map_or(0.0, |p| p.plan.muscle.inertia_number())
        })
        .collect()
}

/// `strain_rate_vs_pi.svg` and `.png`: the ratio of every seed study point
/// against its inertia number `Pi`, one panel per simulation, one curve per
/// fibre and activation (curves of one q, k and load collapse onto one).
/// `pis[i]` is the `Pi` of `results[i]`.
pub fn collapse_figure(dir: &Path, results: &[PointResult], pis: &[f64]) -> Result<(), Error> {
    let mut panels = vec![];
    for sim in ["I", "II"] {
        let mut curves: Vec<Curve> = vec![];
        for (r, pi) in results.iter().zip(pis).filter(|(r, _)| r.simulation == sim) {
            let (Some(fibre), Some(q), Some(m)) =
                (coord(r, "fibre"), coord(r, "activation"), r.shortening())
            else {
                continue;
            };
            let label = format!("{fibre} {q}");
            let point = (*pi, m.max_strain_rate_ratio, r.status == Status::Ok);
            match curves.iter_mut().find(|(l, _)| *l == label) {
                Some((_, pts)) => pts.push(point),
                None => curves.push((label, vec![point])),
            }
        }
        for (_, pts) in &mut curves {
            pts.sort_by(|a, b| a.0.total_cmp(&b.0));
        }
        panels.push(PanelData {
            title: if sim == "I" {
                "simulation I: isotonic from L0".into()
            } else {
                "simulation II: prestretched, peak at L0".into()
            },
            curves,
        });
    }
    let fig = PanelFigure {
        title: "Maximum strain rate / epsdot0 against the inertia number Pi = |epsdot0| L0 sqrt(rho / sigma0)".into(),
        x_desc: "Pi (log scale)".into(),
        y_desc: "epsdot_max / epsdot0".into(),
        log_x: true,
        legend_prefix: String::new(),
        panels,
        note: "legend: fibre and activation q; x: point not 'ok'. Slow and fast fibres differ in k (0.18, 0.29), so only curves of one fibre and q can coincide".into(),
    };
    panel_figure(dir, "strain_rate_vs_pi", &fig)
}

/// A real muscle's inertia number inputs (see docs/continuum.md for the
/// sources of every figure).
#[derive(Debug, Clone, Copy)]
pub struct RealMuscle {
    /// Species and muscle.
    pub name: &'static str,
    /// Optimal fibre (fascicle) length, m.
    pub fibre_length_m: f64,
    /// Maximum isometric stress, Pa.
    pub stress_pa: f64,
    /// Where the length and stress come from (author, year, journal).
    pub source: &'static str,
}

/// Muscle density used for every row: 1059.7 kg/m^3 of fresh rabbit and dog
/// muscle (Mendez and Keys 1960, Metabolism 9: 184-188), rounded.
pub const MUSCLE_DENSITY: f64 = 1060.0;

/// The muscles of docs/continuum.md's table. Every row uses the model's
/// sigma0 = 200 kPa (measured specific tensions of 154-318 kPa move Pi by
/// a factor 0.79-1.14); the lengths are optimal fibre (fascicle) lengths,
/// except the two rows named as model values or estimates.
pub const REAL_MUSCLES: &[RealMuscle] = &[
    RealMuscle {
        name: "rat plantaris (the model's base muscle)",
        fibre_length_m: 0.034,
        stress_pa: 200e3,
        source: "model value, not a measured fibre length: the seed study's base muscle (docs/model.md 2), whose L0 is the whole muscle's length; the pennate fibres are shorter (rat hindlimb architecture: Eng et al. 2008, J Exp Biol 211: 2336-2345)",
    },
    RealMuscle {
        name: "cat soleus",
        fibre_length_m: 0.038,
        stress_pa: 200e3,
        source: "3.8 +- 0.6 cm optimal fascicle length (sonomicrometry, in situ), Scott, Brown and Loeb 1996, J Muscle Res Cell Motil 17: 207-219; its measured peak stress is 318 kPa",
    },
    RealMuscle {
        name: "human soleus",
        fibre_length_m: 0.044,
        stress_pa: 200e3,
        source: "4.40 cm fibre length, Ward et al. 2009, Clin Orthop Relat Res 467: 1074-1082, Table 3 (21 cadaveric lower limbs)",
    },
    RealMuscle {
        name: "human vastus lateralis",
        fibre_length_m: 0.0994,
        stress_pa: 200e3,
        source: "9.94 cm fibre length, Ward et al. 2009, Clin Orthop Relat Res 467: 1074-1082, Table 3",
    },
    RealMuscle {
        name: "horse serratus ventralis thoracis (forelimb, anti-gravity)",
        fibre_length_m: 0.049,
        stress_pa: 200e3,
        source: "49 mm mean fascicle length (range 35-65 mm, 6 cadavers), Payne, Veenman and Wilson 2005, J Anat 206: 193-204, Table 3",
    },
    RealMuscle {
        name: "horse brachiocephalicus and omotransversarius (forelimb protractor)",
        fibre_length_m: 0.693,
        stress_pa: 200e3,
        source: "693 mm mean fascicle length (range 170-995 mm, 6 cadavers), Payne, Veenman and Wilson 2005, J Anat 206: 193-204, Table 3",
    },
    RealMuscle {
        name: "elephant limb muscle (estimate: the seed's 16 kg muscle)",
        fibre_length_m: 0.85,
        stress_pa: 200e3,
        source: "estimate, not a measurement: the seed study's scale-25 muscle (docs/model.md 2); no published elephant limb fascicle length was found (docs/continuum.md, Sources)",
    },
];

/// `Pi = |epsdot0| L0 sqrt(rho / sigma0)`.
pub fn inertia_number(epsdot0: f64, length: f64, density: f64, stress: f64) -> f64 {
    epsdot0.abs() * length * (density / stress).sqrt()
}

/// The table of `Pi` of [`REAL_MUSCLES`] with the model's slow (5 L0/s)
/// and fast (10 L0/s) fibres.
pub fn real_muscles_markdown() -> String {
    let mut md = String::from(
        "| muscle | L0 (m) | sigma0 (kPa) | Pi, slow (5 L0/s) | Pi, fast (10 L0/s) | L0 from |\n|---|---|---|---|---|---|\n",
    );
    for m in REAL_MUSCLES {
        let pi = |e: f64| inertia_number(e, m.fibre_length_m, MUSCLE_DENSITY, m.stress_pa);
        let _ = writeln!(
            md,
            "| {} | {} | {:.0} | {:.4} | {:.4} | {} |",
            m.name,
            m.fibre_length_m,
            m.stress_pa / 1e3,
            pi(5.0),
            pi(10.0),
            m.source
        );
    }
    md
}

/// The N-convergence section of the seed grid as measured and stored:
/// [`convergence_markdown`] of `reference/convergence/convergence.json`
/// (a test holds the two equal, and the stored N = 16 values to the seed
/// study's). The seed report shows it when its folder holds no fresh
/// convergence study: measured once (about 6 min), not assumed.
pub const STORED_CONVERGENCE: &str = include_str!("convergence_n16.md");

/// The commit whose `massmuscle study --name convergence` wrote the stored
/// table.
pub const STORED_CONVERGENCE_COMMIT: &str = "a51ba7d";

/// What the seed study's report adds: the N-convergence table (from
/// `dir/convergence/convergence.json`, if a convergence study wrote it),
/// the collapse figure and the `Pi` of real muscles.
pub fn report_sections(dir: &Path, pis: &[f64]) -> String {
    let mut md = String::new();
    let _ = writeln!(md, "## The inertia number\n");
    let (lo, hi) = pis
        .iter()
        .fold((f64::INFINITY, 0.0_f64), |(a, b), p| (a.min(*p), b.max(*p)));
    let _ = writeln!(
        md,
        "The normalised results depend on the muscle only through `Pi = |epsdot0| L0 sqrt(rho / sigma0)` (with q, k, the curves \
         and the load; docs/model.md 7). The grid spans Pi = {lo:.4} to {hi:.4}.\n"
    );
    let _ = writeln!(
        md,
        "![Maximum strain rate ratio against Pi](strain_rate_vs_pi.png)\n"
    );
    let _ = writeln!(
        md,
        "Pi of real muscles (density {MUSCLE_DENSITY} kg/m^3; sources in docs/continuum.md):\n"
    );
    md.push_str(&real_muscles_markdown());
    md.push('\n');
    match read_convergence(&dir.join(CONVERGENCE_DIR)) {
        Some((rows, wall)) => {
            md.push_str(&convergence_markdown(&rows));
            let _ = writeln!(
                md,
                "From `{CONVERGENCE_DIR}/{CONVERGENCE_JSON}` (the convergence study, {wall:.1} s).\n"
            );
        }
        None => {
            md.push_str(STORED_CONVERGENCE);
            let _ = writeln!(
                md,
                "\nAs measured and stored with the code (`reference/convergence/{CONVERGENCE_JSON}`, written by \
                 `massmuscle study --name convergence` at commit {STORED_CONVERGENCE_COMMIT}; a test holds its N = {SEED_MASSES} \
                 values to this code's). To measure it afresh: `massmuscle study --name convergence --out DIR/{CONVERGENCE_DIR}` \
                 (DIR: this folder, about 6 min on 2 cores), then this study again.\n"
            );
        }
    }
    md
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_stored_convergence_section_is_the_stored_measurement_rendered() {
        let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../../reference/convergence");
        let (rows, _) = read_convergence(&dir).expect("reference/convergence/convergence.json");
        assert_eq!(rows.len(), 900);
        assert_eq!(convergence_markdown(&rows), STORED_CONVERGENCE);
    }

    fn row(scale: &str, at_16: f64, limit: LimitStatus, status: Status) -> ConvergenceRow {
        ConvergenceRow {
            simulation: "I".into(),
            fibre: "fast".into(),
            activation: "0.2".into(),
            scale: scale.into(),
            mass_kg: 1.0,
            status,
            at_16,
            continuum: 0.5,
            error: 1e-6,
            order: Some(1.0),
            limit,
            masses: vec![8, 16, 32, 64],
        }
    }

    #[test]
    fn the_table_marks_unconverged_rows_and_states_worst_and_typical_error() {
        let rows = [
            row("1", 0.5 * (1.0 + 1e-5), LimitStatus::Converged, Status::Ok),
            row(
                "2",
                0.5 * (1.0 + 3e-5),
                LimitStatus::ConvergedNotPowerLaw,
                Status::Ok,
            ),
            row("3", 0.5 * (1.0 + 2e-5), LimitStatus::Converged, Status::Ok),
            row(
                "25",
                0.5 * 1.05,
                LimitStatus::NotConverged,
                Status::PeakNotInterior,
            ),
        ];
        let md = convergence_markdown(&rows);
        assert!(md.contains("3 of 4 points converged"), "{md}");
        assert!(
            md.contains("typically (median) 2.0e-5 and at worst 3.0e-5"),
            "{md}"
        );
        assert!(md.contains("fast q=0.2 scale=2"), "{md}");
        assert!(md.contains("`peak_not_interior` 1"), "{md}");
        assert!(
            md.contains("| 0.2 | 1.0e-5 | 3.0e-5~ | 2.0e-5 | 5.0e-2!* |"),
            "{md}"
        );
    }

    #[test]
    fn the_inertia_number_is_the_muscles_and_scales_with_length_and_speed() {
        let plan = crate::config::SimulationConfig::default()
            .resolve()
            .unwrap();
        let m = &plan.muscle;
        let pi = inertia_number(m.fibre.epsdot0, m.optimal_length, m.density, m.max_stress);
        assert!((pi / m.inertia_number() - 1.0).abs() < 1e-12);
        let table = real_muscles_markdown();
        // The base muscle with fast fibres: 10 * 0.034 * sqrt(1060 / 2e5).
        assert!(table.contains(&format!("{:.4}", 10.0 * 0.034 * (0.0053f64).sqrt())));
        assert_eq!(table.lines().count(), 2 + REAL_MUSCLES.len());
    }
}
