//! Bounds on the work a command may start: the number of worker threads
//! and a work estimate that refuses, before anything runs, a simulation or
//! sweep that would take hours (unless forced).

use crate::config::{ProtocolKind, SimulationPlan};
use crate::error::ConfigError;
use crate::model::drive::Excitation;

/// Worker threads allowed per core: more only adds switching, and a typo
/// (`--jobs 100000`) would start thousands of threads.
pub const JOBS_PER_CORE: usize = 8;

/// Runs estimated to take longer than this (s, wall time) need `--force`.
pub const WORK_LIMIT_SECONDS: f64 = 3600.0;

/// The cores of this machine.
pub fn cores() -> usize {
    std::thread::available_parallelism().map_or(1, |n| n.get())
}

/// The most worker threads allowed here.
pub fn max_jobs() -> usize {
    JOBS_PER_CORE * cores()
}

/// The number of worker threads for `requested` (`None`: one per core),
/// refused outside 1 ..= [`max_jobs`].
pub fn jobs(requested: Option<usize>) -> Result<usize, ConfigError> {
    match requested {
        None => Ok(cores()),
        Some(j) if (1..=max_jobs()).contains(&j) => Ok(j),
        Some(j) => Err(ConfigError::new(
            "jobs",
            j,
            format!(
                "an integer from 1 to {} ({JOBS_PER_CORE} per core; this machine has {})",
                max_jobs(),
                cores()
            ),
        )),
    }
}

/// A deliberately generous estimate of the wall time of one simulation on
/// one core, s. Measured on this model (see docs/performance.md's
/// section): about 150 to 300 accepted steps at the default tolerances,
/// slowly more at tighter ones (about rtol^-0.1), a few dozen more after
/// each excitation breakpoint (the integrator restarts there), and per
/// step about 2e-5 s plus 2e-6 s per mass; an automatic prestretch runs
/// about ten contractions.
pub fn estimate_seconds(plan: &SimulationPlan) -> f64 {
    let n = plan.muscle.masses as f64;
    let span = plan.stop.t_end.unwrap_or(plan.stop.time_limit);
    let breakpoints = match plan.muscle.drive.as_ref().map(|d| &d.excitation) {
        None => 0.0,
        Some(Excitation::Step { .. }) => 2.0,
        Some(Excitation::Bursts {
            on, off, frequency, ..
        }) => 2.0 * frequency * (off.unwrap_or(span).min(span) - on).max(0.0) + 2.0,
        Some(Excitation::Table { t, .. }) => t.len() as f64,
    };
    let steps = 300.0 * (1e-8 / plan.solver.rtol).powf(0.1) + 40.0 * breakpoints;
    let steps = steps.min(plan.solver.max_steps as f64);
    let per_step = 2e-5 + 2e-6 * n;
    let contractions = match (plan.protocol, plan.prestretch) {
        (ProtocolKind::Prestretch, None) => 10.0,
        _ => 1.0,
    };
    let energy = if plan.energy { 1.3 } else { 1.0 };
    steps * per_step * contractions * energy
}

/// Refuses `seconds` of estimated work beyond [`WORK_LIMIT_SECONDS`]
/// unless `force`; `what` says what it is, `flag` what to pass.
pub fn check_work(seconds: f64, force: bool, what: &str) -> Result<(), ConfigError> {
    if force || seconds <= WORK_LIMIT_SECONDS {
        return Ok(());
    }
    Err(ConfigError::new(
        "work",
        format!("{what} estimated at {:.1} hours", seconds / 3600.0),
        format!(
            "at most {:.0} hour of estimated work (fewer masses, a looser rtol, a shorter t-end or fewer points; \
             or --force to run it anyway)",
            WORK_LIMIT_SECONDS / 3600.0
        ),
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::SimulationConfig;

    #[test]
    fn jobs_are_bounded_by_a_multiple_of_the_cores() {
        assert_eq!(jobs(None).unwrap(), cores());
        assert_eq!(jobs(Some(1)).unwrap(), 1);
        assert_eq!(jobs(Some(max_jobs())).unwrap(), max_jobs());
        for bad in [0, max_jobs() + 1, 100_000] {
            let e = jobs(Some(bad)).unwrap_err();
            assert_eq!(e.field, "jobs");
            assert!(e.to_string().contains(&max_jobs().to_string()), "{e}");
        }
    }

    #[test]
    fn the_estimate_passes_a_default_run_and_refuses_hours_of_bursts_on_a_long_chain() {
        let default = SimulationConfig::default().resolve().unwrap();
        assert!(estimate_seconds(&default) < 0.1);
        let big = SimulationConfig {
            masses: Some(100_000),
            excitation: Some(crate::config::ExcitationKind::Bursts),
            burst_frequency: Some(1000.0),
            t_end: Some(10.0),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        let e = check_work(estimate_seconds(&big), false, "this simulation").unwrap_err();
        assert!(e.to_string().contains("--force"), "{e}");
        assert!(check_work(estimate_seconds(&big), true, "this simulation").is_ok());
    }
}
