//! Simulation II with an automatic prestretch: the smallest initial strain
//! in `(0, 0.5]` whose velocity peak falls where the muscle passes its
//! optimal length (docs/model.md 6, a **[decision]**). The residual
//! `r(eps) = L(t_peak)/L0 - 1` need not be monotone, so the search scans a
//! grid upwards from `eps = 0` (simulation I itself) and refines the first
//! sign change with Brent's method, never bisecting blindly.

use super::{contraction_from_strain, Contraction, Metrics, Outcome, Status};
use crate::config::SimulationPlan;
use crate::error::SimulationError;
use crate::solve::events::brent_root;
use crate::solve::SolverStats;

/// Largest prestretch searched.
pub const PRESTRETCH_MAX: f64 = 0.5;
/// Spacing of the scan.
pub const SCAN_STEP: f64 = 0.02;
/// The root is located to this absolute tolerance in strain.
pub const PRESTRETCH_TOLERANCE: f64 = 1e-10;

struct Search<'a> {
    plan: &'a SimulationPlan,
    stats: SolverStats,
    integrations: usize,
    /// Best interior result so far: (|residual|, strain).
    best: Option<(f64, f64)>,
    /// Every contraction run so far, by initial strain, kept (`Some`) when
    /// no trajectory is wanted: the answer is always one of them (a scan
    /// point, Brent's last iterate or the best point), so the final run is
    /// looked up, not repeated (the same bits: a run is deterministic).
    runs: Vec<(f64, Option<Contraction>)>,
    /// Whether the answer must carry its trajectory.
    record: bool,
}

impl Search<'_> {
    /// Residual at `strain`, or `None` if that run has no interior peak.
    fn residual(&mut self, strain: f64) -> Result<Option<f64>, SimulationError> {
        let c = contraction_from_strain(self.plan, strain, false)?;
        self.stats.accumulate(&c.stats);
        self.integrations += 1;
        let r = (c.peak.interior && c.peak.velocity < 0.0)
            .then(|| c.peak.length / self.plan.muscle.optimal_length - 1.0);
        self.runs.push((strain, (!self.record).then_some(c)));
        if let Some(r) = r {
            if self.best.is_none_or(|(b, _)| r.abs() < b) {
                self.best = Some((r.abs(), strain));
            }
        }
        Ok(r)
    }

    /// The answer's contraction from `strain`: looked up among the runs of
    /// the search when it kept one, else run (recorded if wanted). A run
    /// repeated only to record its trajectory is not counted again, so the
    /// solver counts describe the search and are the same with or without a
    /// trajectory (the CLI's `--json` and Python's `simulate` agree).
    fn contraction(&mut self, strain: f64) -> Result<Contraction, SimulationError> {
        let earlier = self.runs.iter_mut().find(|(e, _)| *e == strain);
        let searched = earlier.is_some();
        if let Some(c) = earlier.and_then(|(_, c)| c.take()) {
            return Ok(c);
        }
        let c = contraction_from_strain(self.plan, strain, self.record)?;
        if !searched {
            self.stats.accumulate(&c.stats);
            self.integrations += 1;
        }
        Ok(c)
    }
}

/// Runs simulation II with the prestretch found automatically.
pub fn auto_prestretch(plan: &SimulationPlan, record: bool) -> Result<Outcome, SimulationError> {
    let mut search = Search {
        plan,
        stats: SolverStats::default(),
        integrations: 0,
        best: None,
        runs: Vec::new(),
        record,
    };
    let mut prev = (0.0, search.residual(0.0)?);
    let steps = (PRESTRETCH_MAX / SCAN_STEP).round() as usize;
    let mut root = None;
    for k in 1..=steps {
        let strain = k as f64 * SCAN_STEP;
        let r = search.residual(strain)?;
        if let (Some(ra), Some(rb)) = (prev.1, r) {
            if rb == 0.0 {
                root = Some(strain);
                break;
            }
            if ra.signum() != rb.signum() {
                let mut failure = None;
                let found = brent_root(
                    |e| match search.residual(e) {
                        Ok(Some(r)) => r,
                        Ok(None) => f64::NAN,
                        Err(err) => {
                            failure = Some(err);
                            f64::NAN
                        }
                    },
                    prev.0,
                    strain,
                    ra,
                    rb,
                    PRESTRETCH_TOLERANCE,
                    100,
                );
                if let Some(err) = failure {
                    return Err(err);
                }
                root = Some(found);
                break;
            }
        }
        prev = (strain, r);
    }
    let (strain, reachable) = match root {
        Some(e) if e > 0.0 => (e, true),
        _ => (
            search
                .best
                .map_or(PRESTRETCH_MAX, |(_, e)| e.max(SCAN_STEP)),
            false,
        ),
    };
    let c = search.contraction(strain)?;
    let mut outcome = Outcome::from_contraction(plan, c, Some(strain));
    if let (false, Metrics::Shortening(m)) = (reachable, &mut outcome.metrics) {
        m.status = Status::Unreachable;
    }
    outcome.stats = search.stats;
    outcome.integrations = search.integrations;
    Ok(outcome)
}
