//! Simulation II with an automatic prestretch: the smallest initial strain
//! in `(0, 0.5]` whose velocity peak falls where the muscle passes its
//! optimal length (docs/model.md 6, a **[decision]**). The residual
//! `r(eps) = L(t_peak)/L0 - 1` need not be monotone, so the search scans a
//! grid upwards from `eps = 0` (simulation I itself) and refines the first
//! sign change with Brent's method, never bisecting blindly.
//!
//! **The point `eps = 0` is run in full only when its value can matter.**
//! Up to its velocity peak (the first minimum of `v_N`) the free end
//! accelerates towards shortening once it moves that way, so a muscle that
//! has fallen below `L0` before its peak is shorter still at the peak:
//! `r(0) < 0`. A run from `L0` usually falls below `L0 (1 - m)` in its
//! first few steps, and stopping it there proves `r(0) < 0` (a run that
//! peaks first is the full run). The margin `m` (100 rtol, at least 1e-9)
//! keeps the proof clear of the integration error: a peak within `m L0`
//! of shortening after the crossing is no proof, and gets the full run. With that proof the first pair of the
//! scan decides nothing unless `r(0.02) >= 0`, and `r(0)` is run in full
//! only then, or for the closest point (reported when no sign change turns
//! up, taken over every point). The scan takes the same decisions on the
//! same values as one that runs `eps = 0` in full first: one integration
//! fewer in most searches (a muscle that lengthens first, under a load
//! above its force, gets no proof and the full run).
//!
//! **The scan judges most points by a sign run.** The scan compares signs
//! only; Brent's method needs values, and the answer is always an exact
//! run (the plan's tolerances). So each scan point is first run at rtol
//! [`SIGN_RTOL`] (atol scaled alike: about 0.4 of the cost), and that
//! run's residual stands in for the exact one only when its sign is
//! certain: an interior peak, `|r| >` [`SIGN_BOUND`] (eight times the
//! largest difference from the exact residual seen over the study's grid
//! and off it),
//! the peak [`SIGN_CLEARANCE`] clear of the strain limit, no velocity
//! minimum passed inside one of its long steps (`passes_a_minimum`), and
//! no acceleration that comes back from near zero before the peak
//! (`grazes_a_peak`: there the exact run may peak first where the sign
//! run does not); otherwise the point is run exactly. The decisions are then those of
//! an all-exact scan (every one, over the study's grid); the values
//! Brent's method starts from at the bracket's ends may be a sign run's,
//! so a root moves within its tolerance (1e-10). Not with a `t_end` (the
//! peak is then the deepest of several minima, which a sign run may rank
//! differently), nor when the plan's rtol is within a factor 10 of
//! [`SIGN_RTOL`].

use super::contraction::Ended;
use super::isotonic::STOP_RULE_KEYS;
use super::{contraction, EventSpec};
use super::{
    contraction_above, contraction_from_strain, Contraction, MetricKind, Metrics, Outcome,
    Protocol, Status,
};
use crate::config::keys::range_error;
use crate::config::{PrestretchSetting, PrestretchWord, SimulationConfig, SimulationPlan};
use crate::error::{ConfigError, SimulationError};
use crate::model::Chain;
use crate::solve::events::brent_root;
use crate::solve::{RunContext, SolverError, SolverStats, Trajectory};

/// Largest prestretch searched.
pub const PRESTRETCH_MAX: f64 = 0.5;
/// Spacing of the scan.
pub const SCAN_STEP: f64 = 0.02;
/// The root is located to this absolute tolerance in strain.
pub const PRESTRETCH_TOLERANCE: f64 = 1e-10;
/// The smallest margin `m` of the proof that `r(0) < 0` (module docs): a
/// run from `L0` must fall below `L0 (1 - m)` before its peak, with
/// `m = max(this, 100 rtol)`, well above the integration error of `L`
/// (near-balanced loads put peaks 1e-12 L0 of shortening after `L0`).
const BELOW_OPTIMAL: f64 = 1e-9;
/// Relative tolerance of the scan's sign runs (atol scaled alike): 0.39 of
/// the right-hand sides of an exact run at the default 1e-8, over the
/// study's scan points.
pub const SIGN_RTOL: f64 = 1e-5;
/// A sign run decides the scan only if `|r|` (L/L0) exceeds this: the
/// trusted sign runs of the study's grid (9415 of 11 250 points, every
/// scan point of every muscle) were within 1.18e-3 of the exact residual
/// (`sign_runs_over_the_study_grid_by_hand`), and those of 1800 random
/// muscles off it within 1.06e-3 (`sign_runs_off_the_grid_by_hand`).
/// Nearer the root the point is run exactly.
pub const SIGN_BOUND: f64 = 0.01;
/// ... and only if its peak came at least this far (strain) above the
/// strain limit, which an exact run might meet first (at rtol 1e-4, three
/// sign runs peaked 2.5e-4..1.1e-3 above it where the exact run met it).
pub const SIGN_CLEARANCE: f64 = 0.01;
/// Sign runs are used when the plan's rtol is at least this much tighter
/// than [`SIGN_RTOL`]; otherwise they would save little and every run is
/// exact.
const SIGN_GAIN: f64 = 10.0;

/// Simulation II: from a uniform prestretch, given or found automatically.
#[derive(Debug, Clone, Copy)]
pub struct Prestretch;

impl Protocol for Prestretch {
    fn name(&self) -> &'static str {
        "prestretch"
    }

    fn own_keys(&self) -> &'static [&'static str] {
        // The prestretch, and the stop rules of a free contraction.
        const KEYS: [&str; 3] = ["prestretch", STOP_RULE_KEYS[0], STOP_RULE_KEYS[1]];
        &KEYS
    }

    fn table_label(&self) -> &'static str {
        "II"
    }

    fn metric_kind(&self) -> MetricKind {
        MetricKind::Shortening
    }

    fn resolve(
        &self,
        config: &SimulationConfig,
        plan: &mut SimulationPlan,
    ) -> Result<(), ConfigError> {
        plan.prestretch = match config.prestretch {
            Some(PrestretchSetting::Fixed(e)) => {
                if !(e.is_finite() && e > 0.0 && e <= PRESTRETCH_MAX) {
                    return Err(range_error("prestretch", e));
                }
                Some(e)
            }
            Some(PrestretchSetting::Word(PrestretchWord::Auto)) | None => None,
        };
        Ok(())
    }

    fn write_keys(&self, plan: &SimulationPlan, config: &mut SimulationConfig) {
        config.prestretch = Some(plan.prestretch.map_or(
            PrestretchSetting::Word(PrestretchWord::Auto),
            PrestretchSetting::Fixed,
        ));
    }

    fn events(&self, plan: &SimulationPlan) -> Vec<EventSpec> {
        contraction::events(&plan.stop)
    }

    fn run(&self, plan: &SimulationPlan, ctx: &RunContext) -> Result<Outcome, SimulationError> {
        match plan.prestretch {
            Some(strain) => {
                let c = contraction_from_strain(plan, strain, ctx)?;
                Ok(Outcome::from_contraction(plan, c, Some(strain)))
            }
            None => auto_prestretch(plan, ctx),
        }
    }
}

/// One run of the search.
struct Run {
    strain: f64,
    /// `None`: no interior peak.
    residual: Option<f64>,
    /// Whether the run had the plan's tolerances; a sign run (the scan's,
    /// at [`SIGN_RTOL`]) is kept only when its residual's sign is certain,
    /// and never answers.
    exact: bool,
    /// Kept when no trajectory is wanted: the answer is always one of the
    /// exact runs (a scan point, Brent's last iterate or the closest
    /// point), so the final run is looked up, not repeated (the same bits:
    /// a run is deterministic). Taken by [`Search::contraction`].
    contraction: Option<Contraction>,
}

struct Search<'a> {
    plan: &'a SimulationPlan,
    /// The plan at the sign runs' tolerances; `None` when the plan's own
    /// are no tighter (every run is then exact).
    sign_plan: Option<SimulationPlan>,
    stats: SolverStats,
    integrations: usize,
    /// Every kept run, in the order a scan that runs `eps = 0` first
    /// evaluates them (for the closest point, the first of equals).
    runs: Vec<Run>,
    /// The caller's context (the answer carries the trajectory if it
    /// records); `quiet` is it without recording, for the search's runs.
    ctx: &'a RunContext,
    quiet: RunContext,
}

impl<'a> Search<'a> {
    fn new(plan: &'a SimulationPlan, ctx: &'a RunContext) -> Self {
        Search {
            plan,
            sign_plan: sign_plan(plan),
            stats: SolverStats::default(),
            integrations: 0,
            runs: Vec::new(),
            ctx,
            quiet: ctx.without_recording(),
        }
    }

    /// Residual at `strain` from an exact run, or `None` if that run has no
    /// interior peak.
    fn residual(&mut self, strain: f64) -> Result<Option<f64>, SimulationError> {
        let run = self.exact_run(strain)?;
        let r = run.residual;
        self.push(run);
        Ok(r)
    }

    /// The scan's residual at `strain`: a sign run's when its sign is
    /// certain ([`sign_run`]: an interior peak clear of the strain
    /// limit, `|r|` above [`SIGN_BOUND`], no velocity minimum passed inside
    /// a step), else the exact run's. The scan only compares signs, so it
    /// takes the decisions of an all-exact scan (module docs). A sign run
    /// that fails (a looser tolerance can meet a step-size or step-count
    /// limit the exact run does not) decides nothing either; only a
    /// cancellation ends the search.
    fn scan_residual(&mut self, strain: f64) -> Result<Option<f64>, SimulationError> {
        if let Some(sign_plan) = &self.sign_plan {
            let (stats, certain) = match sign_run(self.plan, sign_plan, strain, &self.quiet) {
                Ok(run) => run,
                Err(e) if matches!(e.cause, SolverError::Cancelled { .. }) => return Err(e),
                Err(_) => return self.residual(strain),
            };
            self.count(&stats);
            if let Some(r) = certain {
                self.push(Run {
                    strain,
                    residual: Some(r),
                    exact: false,
                    contraction: None,
                });
                return Ok(Some(r));
            }
        }
        self.residual(strain)
    }

    /// An exact run from `strain`, counted.
    fn exact_run(&mut self, strain: f64) -> Result<Run, SimulationError> {
        let c = contraction_from_strain(self.plan, strain, &self.quiet)?;
        self.count(&c.stats);
        Ok(Run {
            strain,
            residual: residual_of(self.plan, &c),
            exact: true,
            contraction: (!self.ctx.record).then_some(c),
        })
    }

    /// Counts one integration: the counters describe the work of the search.
    fn count(&mut self, stats: &SolverStats) {
        self.stats.accumulate(stats);
        self.integrations += 1;
    }

    /// Keeps `run` in scan order.
    fn push(&mut self, run: Run) {
        if run.strain == 0.0 {
            // Run late (see the module docs), but first in the order.
            self.runs.insert(0, run);
        } else {
            self.runs.push(run);
        }
    }

    /// The residual at `eps = 0`, run once when first asked for.
    fn residual_at_zero(&mut self) -> Result<Option<f64>, SimulationError> {
        match self.runs.first() {
            Some(run) if run.strain == 0.0 => Ok(run.residual),
            _ => self.residual(0.0),
        }
    }

    /// Whether `r(0) < 0` is proved by a run from `L0` stopped where it
    /// falls below `L0 (1 - m)` before its peak (module docs).
    /// A run that peaks first is the full run and is kept as `r(0)`; a run
    /// with a `t_end` (whose peak is the deepest, not the first) proves
    /// nothing and is run in full.
    fn zero_is_negative(&mut self) -> Result<bool, SimulationError> {
        if self.plan.stop.t_end.is_some() {
            self.residual_at_zero()?;
            return Ok(false);
        }
        let margin = BELOW_OPTIMAL.max(100.0 * self.plan.solver.rtol);
        let floor = self.plan.muscle.optimal_length * (1.0 - margin);
        match contraction_above(self.plan, 0.0, &self.quiet, Some(floor))? {
            Ended::BelowFloor(stats) => {
                self.count(&stats);
                Ok(true)
            }
            Ended::Contraction(c) => {
                self.count(&c.stats);
                self.push(Run {
                    strain: 0.0,
                    residual: residual_of(self.plan, &c),
                    exact: true,
                    contraction: (!self.ctx.record).then_some(*c),
                });
                Ok(false)
            }
        }
    }

    /// The closest interior result, `(|residual|, strain)`: the first of
    /// equals in scan order, among exact runs. Needs `eps = 0` too. A sign
    /// run's `|r|` is within its bound of the exact one, so every sign run
    /// that could be closer than the best bound so far is run exactly
    /// first (in place, keeping the order); the rest cannot be closest.
    fn closest(&mut self) -> Result<Option<(f64, f64)>, SimulationError> {
        self.residual_at_zero()?;
        loop {
            let best_upper = self
                .runs
                .iter()
                .filter_map(|run| {
                    let slack = if run.exact { 0.0 } else { SIGN_BOUND };
                    run.residual.map(|r| r.abs() + slack)
                })
                .fold(f64::INFINITY, f64::min);
            let contender = self.runs.iter().position(|run| {
                !run.exact
                    && run
                        .residual
                        .is_some_and(|r| r.abs() - SIGN_BOUND <= best_upper)
            });
            let Some(i) = contender else { break };
            let strain = self.runs[i].strain;
            self.runs[i] = self.exact_run(strain)?;
        }
        let mut best: Option<(f64, f64)> = None;
        for run in self.runs.iter().filter(|run| run.exact) {
            if let Some(r) = run.residual {
                if best.is_none_or(|(b, _)| r.abs() < b) {
                    best = Some((r.abs(), run.strain));
                }
            }
        }
        Ok(best)
    }

    /// The answer's contraction from `strain`: looked up among the exact
    /// runs of the search when it kept one, else run (recorded if wanted).
    /// A run repeated only to record its trajectory is not counted again,
    /// so the solver counts describe the search and are the same with or
    /// without a trajectory (the CLI's `--json` and Python's `simulate`
    /// agree).
    fn contraction(&mut self, strain: f64) -> Result<Contraction, SimulationError> {
        let earlier = self
            .runs
            .iter_mut()
            .find(|run| run.exact && run.strain == strain);
        let searched = earlier.is_some();
        if let Some(c) = earlier.and_then(|run| run.contraction.take()) {
            return Ok(c);
        }
        let c = contraction_from_strain(self.plan, strain, self.ctx)?;
        if !searched {
            self.count(&c.stats);
        }
        Ok(c)
    }
}

/// The residual `L(t_peak)/L0 - 1` of a run, `None` without an interior
/// shortening peak.
fn residual_of(plan: &SimulationPlan, c: &Contraction) -> Option<f64> {
    (c.peak.interior && c.peak.velocity < 0.0)
        .then(|| c.peak.length / plan.muscle.optimal_length - 1.0)
}

/// A sign run from `strain`: `sign_plan`'s run, recorded at its step ends
/// (no energy terms, which cost and are not needed) for
/// [`passes_a_minimum`] and [`grazes_a_peak`]; its counters, and its
/// residual if the exact run's (at `plan`) is sure to have its sign: an
/// interior peak at least [`SIGN_CLEARANCE`] above the strain limit, with
/// `|r| >` [`SIGN_BOUND`], no velocity minimum passed inside a step before
/// it and no acceleration coming back from near zero. A sign run
/// without an interior peak decides nothing: it meets the strain limit
/// with the velocity all but flat (the free end's acceleration a
/// thousandth of its largest, at the study's points), so an exact run may
/// peak just before.
fn sign_run(
    plan: &SimulationPlan,
    sign_plan: &SimulationPlan,
    strain: f64,
    ctx: &RunContext,
) -> Result<(SolverStats, Option<f64>), SimulationError> {
    let mut chain = Chain::new(&sign_plan.muscle);
    chain.energy_accounting = false;
    let y0 = chain.uniform_state(strain);
    let recording = RunContext {
        record: true,
        t_eval: None,
        cancel: ctx.cancel.clone(),
    };
    let c = contraction::run_contraction_above(
        &chain,
        &y0,
        &sign_plan.solver,
        &sign_plan.stop,
        sign_plan.muscle.fibre.epsdot0,
        &recording,
        None,
    )
    .map(Ended::without_floor)?;
    let lowest = chain.min_strain(c.t_final, &c.y_final).0;
    let clear = lowest - plan.stop.strain_limit >= SIGN_CLEARANCE;
    let missed = c.trajectory.as_ref().is_none_or(|tr| {
        let steps = free_end_steps(&chain, tr);
        passes_a_minimum(&steps) || grazes_a_peak(&steps)
    });
    let certain = residual_of(plan, &c).filter(|r| clear && !missed && r.abs() > SIGN_BOUND);
    Ok((c.stats, certain))
}

/// Whether some step of `tr` passes a minimum of the free end's velocity
/// between its ends: the event loop looks for the acceleration's sign
/// change at step ends and at three points inside
/// ([`crate::solve::Event::check_inside`]), and a dip within one long
/// step of a sign run can still go unseen (before those points were
/// checked, a sign run at 1e-5 stepped over the first peak of a slow 1 g
/// muscle prestretched 0.3, found a later one, and put `r` at 0.19 for
/// 0.28). On each step the velocity's cubic Hermite interpolant (from the
/// end velocities and accelerations) is checked for an acceleration that
/// goes from negative to positive inside the step, or at its end on every
/// step but the last (which ends on the located peak).
fn passes_a_minimum(steps: &[StepAcceleration]) -> bool {
    let last = steps.len().saturating_sub(1);
    steps.iter().enumerate().any(|(i, a)| {
        let upto = if i == last {
            HERMITE_SAMPLES - 1
        } else {
            HERMITE_SAMPLES
        };
        let mut seen_negative = a[0] < 0.0;
        a[1..=upto].iter().any(|&a| {
            let turns = seen_negative && a > 0.0;
            seen_negative |= a < 0.0;
            turns
        })
    })
}

/// The free end's acceleration over one step at `HERMITE_SAMPLES + 1`
/// equally spaced points, both ends included.
type StepAcceleration = [f64; HERMITE_SAMPLES + 1];

/// The free end's acceleration over every step of `tr` of nonzero length,
/// sampled once for [`passes_a_minimum`] and [`grazes_a_peak`]: the start
/// as recorded, then the derivative of the velocity's cubic Hermite
/// interpolant from the end velocities and accelerations, `a0 (1 - s) +
/// a1 s + c s (1 - s)` with the mean `(v1 - v0) / h` over the step, at
/// `s = j / HERMITE_SAMPLES` (at `s = 1` it is `a1`).
fn free_end_steps(chain: &Chain, tr: &Trajectory) -> Vec<StepAcceleration> {
    let v = chain.mechanical_dim() - 1;
    let sample = |k: usize| (tr.t[k], tr.y[k * tr.dim + v], tr.dydt[k * tr.dim + v]);
    (1..tr.t.len())
        .filter_map(|k| {
            let ((t0, v0, a0), (t1, v1, a1)) = (sample(k - 1), sample(k));
            let h = t1 - t0;
            if h <= 0.0 {
                return None;
            }
            let c = 6.0 * ((v1 - v0) / h - 0.5 * (a0 + a1));
            let mut a = [a0; HERMITE_SAMPLES + 1];
            for (j, a) in a.iter_mut().enumerate().skip(1) {
                let s = j as f64 / HERMITE_SAMPLES as f64;
                *a = a0 * (1.0 - s) + a1 * s + c * s * (1.0 - s);
            }
            Some(a)
        })
        .collect()
}

/// Whether the free end's acceleration along `tr` comes back from near
/// zero before the end: a local maximum (the acceleration is negative up
/// to the first peak) within [`GRAZING`] of its largest magnitude, looked
/// for at each step's start and at the points of its Hermite interpolant
/// ([`free_end_steps`]) that [`passes_a_minimum`] checks too, so a
/// maximum inside a long step counts too. There the exact solution's
/// acceleration may just touch zero and cross it, a first peak that the
/// sign run's looser solution does not have at all, so no check of its
/// steps for a crossing can find it: off the study's grid a sign run at
/// 1e-5 came within 9e-2 m/s^2 of zero (3e-6 of the largest magnitude)
/// where the exact run peaked, went on to a later peak and reported `r`
/// 0.237 for 0.411 (slow, activation 0.42, scale 2.44, prestretch 0.46;
/// `sign_runs_off_the_grid_by_hand`). A value that is not finite counts as
/// grazing (the run is then not trusted). The mirror case, a sign run
/// that peaks at a grazing crossing the exact run does not have, is not
/// looked for: it would put the sign run's residual above the exact one,
/// and no trusted sign run over the grid or off it has differed by more
/// than 1.2e-3.
fn grazes_a_peak(steps: &[StepAcceleration]) -> bool {
    let Some(last) = steps.last() else {
        return false;
    };
    let along: Vec<f64> = steps
        .iter()
        .flat_map(|a| &a[..HERMITE_SAMPLES])
        .chain(std::iter::once(&last[HERMITE_SAMPLES]))
        .copied()
        .collect();
    if along.iter().any(|a| !a.is_finite()) {
        return true;
    }
    let largest = along.iter().fold(0.0_f64, |m, a| m.max(a.abs()));
    along
        .windows(3)
        .any(|w| w[1] > w[0] && w[1] >= w[2] && w[1] > -GRAZING * largest)
}

/// How close to zero, relative to its largest magnitude, a local maximum
/// of the free end's acceleration makes a sign run untrusted
/// ([`grazes_a_peak`]).
const GRAZING: f64 = 0.01;

/// Parts of a step at whose ends [`free_end_steps`] evaluates the
/// quadratic (the step's start is its known end value).
const HERMITE_SAMPLES: usize = 32;

/// `plan` at the sign runs' tolerances: rtol [`SIGN_RTOL`], atol scaled by
/// the same factor; `None` if the plan's rtol is not [`SIGN_GAIN`] times
/// tighter, or with a `t_end` (whose peak is the deepest of several
/// minima: a sign run may pick another).
fn sign_plan(plan: &SimulationPlan) -> Option<SimulationPlan> {
    let worth_it = plan.solver.rtol * SIGN_GAIN <= SIGN_RTOL;
    (worth_it && plan.stop.t_end.is_none()).then(|| {
        let mut p = plan.clone();
        p.solver.atol *= SIGN_RTOL / plan.solver.rtol;
        p.solver.rtol = SIGN_RTOL;
        p
    })
}

/// Runs simulation II with the prestretch found automatically.
pub fn auto_prestretch(
    plan: &SimulationPlan,
    ctx: &RunContext,
) -> Result<Outcome, SimulationError> {
    let mut search = Search::new(plan, ctx);
    // `None`: r(0) proved negative but not run in full (module docs), so
    // the first pair decides nothing unless r(0.02) >= 0.
    let mut prev: (f64, Option<Option<f64>>) = if search.zero_is_negative()? {
        (0.0, None)
    } else {
        (0.0, Some(search.residual_at_zero()?))
    };
    let steps = (PRESTRETCH_MAX / SCAN_STEP).round() as usize;
    let mut root = None;
    for k in 1..=steps {
        let strain = k as f64 * SCAN_STEP;
        let r = search.scan_residual(strain)?;
        if prev.1.is_none() && r.is_some_and(|rb| rb >= 0.0 || rb.is_nan()) {
            prev.1 = Some(search.residual_at_zero()?);
        }
        if let (Some(Some(ra)), Some(rb)) = (prev.1, r) {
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
        prev = (strain, Some(r));
    }
    let (strain, reachable) = match root {
        Some(e) if e > 0.0 => (e, true),
        _ => (
            search
                .closest()?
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

#[cfg(test)]
mod tests {
    use super::*;
    use crate::config::{ProtocolKind, SimulationConfig};

    fn plan(fibre: &str, scale: f64, activation: f64, load: f64) -> SimulationPlan {
        let mut p = SimulationConfig {
            fibre: Some(fibre.parse().unwrap()),
            scale: Some(scale),
            activation: Some(activation),
            load: Some(load),
            ..Default::default()
        }
        .resolve()
        .unwrap();
        p.protocol = ProtocolKind::Prestretch;
        p
    }

    /// The search as first written: every scan point from `eps = 0` run in
    /// full, the first sign change refined, else the closest point.
    fn plain_search(p: &SimulationPlan) -> (f64, bool, usize) {
        let rhs = std::cell::Cell::new(0);
        let residual = |e: f64| {
            let c = contraction_from_strain(p, e, &RunContext::default()).unwrap();
            rhs.set(rhs.get() + c.stats.rhs_evals);
            residual_of(p, &c)
        };
        let mut seen: Vec<(f64, Option<f64>)> = vec![(0.0, residual(0.0))];
        let steps = (PRESTRETCH_MAX / SCAN_STEP).round() as usize;
        let mut root = None;
        for k in 1..=steps {
            let strain = k as f64 * SCAN_STEP;
            let (prev, r) = (seen[seen.len() - 1], residual(strain));
            seen.push((strain, r));
            if let (Some(ra), Some(rb)) = (prev.1, r) {
                if rb == 0.0 {
                    root = Some(strain);
                    break;
                }
                if ra.signum() != rb.signum() {
                    let g = |e: f64| {
                        let r = residual(e);
                        seen.push((e, r));
                        r.unwrap_or(f64::NAN)
                    };
                    root = Some(brent_root(
                        g,
                        prev.0,
                        strain,
                        ra,
                        rb,
                        PRESTRETCH_TOLERANCE,
                        100,
                    ));
                    break;
                }
            }
        }
        match root {
            Some(e) if e > 0.0 => (e, true, rhs.get()),
            _ => {
                let mut best: Option<(f64, f64)> = None;
                for &(e, r) in &seen {
                    if let Some(r) = r {
                        if best.is_none_or(|(b, _)| r.abs() < b) {
                            best = Some((r.abs(), e));
                        }
                    }
                }
                (
                    best.map_or(PRESTRETCH_MAX, |(_, e)| e.max(SCAN_STEP)),
                    false,
                    rhs.get(),
                )
            }
        }
    }

    /// The search (`r(0) < 0` proved instead of run, the scan on sign
    /// runs) finds the plain search's prestretch: a root below the first
    /// scan step (the 1 g muscle), a root further up, an unreachable
    /// optimum, and a muscle under a load above its force, which lengthens
    /// first (no proof: `eps = 0` is run in full). Brent's method starts
    /// from the sign runs' residuals at the bracket's ends, so a root
    /// moves within its tolerance; the closest point of an unreachable
    /// optimum, an exact run, is the same bit for bit. The answer is always
    /// an exact run: its metrics are those of a plain run from its strain.
    #[test]
    fn the_search_finds_what_the_plain_scan_finds() {
        let (mut rhs, mut plain_rhs) = (0, 0);
        for (p, proved) in [
            (plan("slow", 1.0, 0.2, 0.01), true),
            (plan("fast", 10.0, 0.6, 0.01), true),
            (plan("fast", 25.0, 0.2, 0.01), true),
            (plan("slow", 3.0, 0.3, 0.35), false),
        ] {
            let o = auto_prestretch(&p, &RunContext::default()).unwrap();
            let m = o.shortening().unwrap();
            let (strain, reachable, plain_work) = plain_search(&p);
            (rhs, plain_rhs) = (rhs + o.stats.rhs_evals, plain_rhs + plain_work);
            let found = m.prestretch.unwrap();
            assert_eq!(m.status != Status::Unreachable, reachable);
            if reachable {
                assert!(
                    (found - strain).abs() <= 2.0 * PRESTRETCH_TOLERANCE,
                    "{:?}: {found} against {strain}",
                    p.muscle.fibre
                );
            } else {
                assert_eq!(found, strain);
            }
            let plain = contraction_from_strain(&p, found, &RunContext::default()).unwrap();
            assert_eq!(m.t_peak, plain.peak.t);
            let ctx = RunContext::default();
            let mut search = Search::new(&p, &ctx);
            assert_eq!(search.zero_is_negative().unwrap(), proved);
        }
        // Sign runs were trusted: untrusted, each adds its cost to an exact
        // run's (these four save 6 %; the study's scans, longer, 29 %).
        assert!(
            rhs < plain_rhs,
            "{rhs} right-hand sides against {plain_rhs}"
        );
    }

    /// Every sign run the scan trusts has the exact run's sign, with its
    /// residual within half of [`SIGN_BOUND`] of the exact one (a margin
    /// the bound keeps; the study's grid showed at most 0.12 of it),
    /// over the scan points of muscles with roots low and high, with an
    /// unreachable optimum and with peaks near the strain limit (fast
    /// fibres from scale 16 on).
    #[test]
    fn trusted_sign_runs_have_the_exact_sign() {
        let mut trusted = 0;
        for p in [
            plan("slow", 1.0, 0.2, 0.01),
            plan("slow", 20.0, 0.5, 0.01),
            plan("fast", 10.0, 0.6, 0.01),
            plan("fast", 18.0, 1.0, 0.01),
            plan("fast", 25.0, 0.2, 0.01),
            // Its first peak at 0.42 is shallow (tests/protocols.rs).
            plan("slow", 2.0, 0.7, 0.01),
            // At 0.46 its exact run's acceleration just touches zero and
            // crosses it; the sign run's comes within 3e-6 of its largest
            // magnitude and goes on to a later peak (`grazes_a_peak`).
            plan("slow", 2.4405528460711476, 0.42050509351208093, 0.01),
        ] {
            let label = format!("{:?} scale {}", p.muscle.fibre, p.muscle.scale);
            let (t, worst) = scan_both_ways(&p, &label);
            assert!(worst < 0.5 * SIGN_BOUND, "{label}: a sign run {worst} off");
            trusted += t;
        }
        assert!(trusted > 40, "only {trusted} sign runs trusted");
    }

    /// Every scan point of `p` run both ways: asserts that each trusted
    /// sign run has the exact run's sign, prints those more than half of
    /// [`SIGN_BOUND`] off, and returns how many were trusted and the worst
    /// difference from the exact residual.
    fn scan_both_ways(p: &SimulationPlan, label: &str) -> (usize, f64) {
        let sign = sign_plan(p).expect("the default rtol is tight enough for sign runs");
        let ctx = RunContext::default();
        let (mut trusted, mut worst) = (0, 0.0_f64);
        for k in 1..=25 {
            let strain = k as f64 * SCAN_STEP;
            let Some(r) = sign_run(p, &sign, strain, &ctx).unwrap().1 else {
                continue;
            };
            trusted += 1;
            let exact = residual_of(p, &contraction_from_strain(p, strain, &ctx).unwrap());
            assert!(
                exact.is_some_and(|e| e.signum() == r.signum()),
                "{label} at {strain}: sign run {r}, exact {exact:?}"
            );
            let d = (exact.unwrap() - r).abs();
            if d > 0.5 * SIGN_BOUND {
                println!("{label} at {strain}: sign run {r}, exact {exact:?}");
            }
            worst = worst.max(d);
        }
        (trusted, worst)
    }

    /// A trajectory of `chain`'s size whose free end has the given
    /// `(t, velocity, acceleration)` samples (every other component zero).
    fn free_end_samples(chain: &Chain, samples: &[(f64, f64, f64)]) -> Trajectory {
        let dim = chain.mechanical_dim();
        let mut tr = Trajectory {
            dim,
            ..Trajectory::default()
        };
        for &(t, v, a) in samples {
            let (mut y, mut dydt) = (vec![0.0; dim], vec![0.0; dim]);
            (y[dim - 1], dydt[dim - 1]) = (v, a);
            tr.t.push(t);
            tr.y.extend(y);
            tr.dydt.extend(dydt);
        }
        tr
    }

    /// `grazes_a_peak` on made-up runs: an acceleration rising steadily to
    /// its peak is not grazing; one that comes back from near zero is, at
    /// a step end or inside a long step (where the step ends alone show
    /// nothing); one that comes back from far below zero is not; a value
    /// that is not finite is.
    #[test]
    fn a_run_that_comes_back_from_near_zero_acceleration_grazes() {
        let chain = Chain::new(&plan("slow", 1.0, 0.2, 0.01).muscle);
        let grazes = |samples: &[(f64, f64, f64)]| {
            grazes_a_peak(&free_end_steps(&chain, &free_end_samples(&chain, samples)))
        };
        // a = t - 1 on [0, 1]: v = t^2/2 - t.
        let steady: Vec<_> = (0..=10)
            .map(|k| {
                let t = k as f64 / 10.0;
                (t, 0.5 * t * t - t, t - 1.0)
            })
            .collect();
        assert!(!grazes(&steady));
        // Up to -1e-4 of -1 at t = 1, down again, then up to the peak.
        let at_ends = [
            (0.0, 0.0, -1.0),
            (1.0, -0.5, -1e-4),
            (2.0, -1.0, -0.5),
            (3.0, -1.3, 0.0),
        ];
        assert!(grazes(&at_ends));
        // Step ends at -1, -1, 0; inside the first step the interpolant
        // a0 (1 - s) + a1 s + 4 s (1 - s) reaches 0 at s = 1/2 (the mean
        // acceleration (v1 - v0) / h = -1/3).
        let inside = [(0.0, 0.0, -1.0), (1.0, -1.0 / 3.0, -1.0), (2.0, -1.0, 0.0)];
        assert!(grazes(&inside));
        // The same shape but coming back only to -0.5 of -1: far from zero.
        let far = [
            (0.0, 0.0, -1.0),
            (1.0, -0.75, -0.5),
            (2.0, -1.5, -0.9),
            (3.0, -1.9, 0.0),
        ];
        assert!(!grazes(&far));
        let mut broken = steady.clone();
        broken[4].2 = f64::NAN;
        assert!(grazes(&broken));
        assert!(!grazes(&steady[..1]));
    }

    /// Sign runs are used only when they save work and decide the same:
    /// not at a loose plan rtol, not with a `t_end`.
    #[test]
    fn sign_runs_only_where_they_pay_and_decide_alike() {
        let mut p = plan("slow", 1.0, 0.2, 0.01);
        let sign = sign_plan(&p).unwrap();
        assert_eq!(sign.solver.rtol, SIGN_RTOL);
        assert!(
            (sign.solver.atol / sign.solver.rtol - p.solver.atol / p.solver.rtol).abs() < 1e-12
        );
        p.solver.rtol = 0.5 * SIGN_RTOL;
        assert!(sign_plan(&p).is_none());
        p.solver.rtol = 1e-8;
        p.stop.t_end = Some(0.1);
        assert!(sign_plan(&p).is_none());
    }

    /// [`trusted_sign_runs_have_the_exact_sign`] over every scan point of
    /// the study's grid (both fibres, activations 0.2..1, scales 1..25,
    /// 11 250 points, about a minute): the worst error of a trusted sign
    /// run and how many were trusted, printed for docs/performance.md.
    #[test]
    #[ignore = "by hand: cargo test --release -p massmuscle --lib sign_runs_over_the_study_grid_by_hand -- --ignored --nocapture"]
    fn sign_runs_over_the_study_grid_by_hand() {
        let (mut trusted, mut points, mut worst) = (0, 0, 0.0_f64);
        for fibre in ["slow", "fast"] {
            for a in 2..=10 {
                for scale in 1..=25 {
                    let p = plan(fibre, scale as f64, a as f64 / 10.0, 0.01);
                    let (t, w) = scan_both_ways(&p, &format!("{fibre} a {a} scale {scale}"));
                    (trusted, points, worst) = (trusted + t, points + 25, worst.max(w));
                }
            }
        }
        println!("{trusted} of {points} sign runs trusted; worst error {worst:.3e}");
        assert!(worst < 0.5 * SIGN_BOUND);
    }

    /// The sign property off the study's grid: 450 muscles drawn at random
    /// (fibre, scale in [1, 25], activation in [0.2, 1]; `MM_SEED` picks the
    /// draw), every scan point run both ways. Asserts every trusted sign
    /// run has the exact run's sign and prints the worst difference. Off
    /// the grid the difference is not always within [`SIGN_BOUND`]: a sign
    /// run could miss a first peak where the exact run's acceleration just
    /// touches zero (seed 1: slow, activation 0.42, scale 2.44, prestretch
    /// 0.46, sign run 0.237 against 0.411) until `grazes_a_peak` stopped
    /// trusting such runs; now every trusted one is within half the bound
    /// (seeds 1-4: 9444, 9529, 9444, 9495 of 11 250 trusted, worst
    /// 1.03e-3, 9.4e-4, 1.06e-3, 1.0e-3).
    #[test]
    #[ignore = "by hand: MM_SEED=1 cargo test --release -p massmuscle --lib sign_runs_off_the_grid_by_hand -- --ignored --nocapture"]
    fn sign_runs_off_the_grid_by_hand() {
        let mut seed: u64 = std::env::var("MM_SEED")
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or(1);
        // A 64-bit LCG (Knuth's MMIX constants): reproducible, no dependency.
        let mut uniform = || {
            seed = seed
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            (seed >> 11) as f64 / (1u64 << 53) as f64
        };
        let (mut trusted, mut points, mut worst) = (0, 0, 0.0_f64);
        for _ in 0..450 {
            let fibre = if uniform() < 0.5 { "slow" } else { "fast" };
            let scale = 1.0 + 24.0 * uniform();
            let activation = 0.2 + 0.8 * uniform();
            let p = plan(fibre, scale, activation, 0.01);
            let (t, w) = scan_both_ways(&p, &format!("{fibre} a {activation} scale {scale}"));
            (trusted, points, worst) = (trusted + t, points + 25, worst.max(w));
        }
        println!("{trusted} of {points} sign runs trusted; worst difference {worst:.3e}");
        assert!(worst < 0.5 * SIGN_BOUND);
    }
}
