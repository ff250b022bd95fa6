//! The length-controlled protocols (docs/model.md 11-12): isometric,
//! sinusoid (work loops), ramp and strain table, with or without a series
//! tendon. The driven point follows the prescribed strain; the metrics are
//! the end force's extremes (located on the dense output as sign changes
//! of `dF_end/dt`), the work done on the driven point and the metabolic
//! energy, per cycle for a work loop, and the rise times of an isometric
//! contraction (a second pass, once the peak is known).
//!
//! Here is what those protocols share: their keys' common checks, the run
//! along the path, and the extremes; each protocol's own keys and metrics
//! are in its module ([`super::isometric`], [`super::sinusoid`],
//! [`super::ramp`], [`super::strain_table`]).

use super::contraction::{solver_options, EnergyBalance, StopReason};
use super::events::{events_on, EventSpec, END_FORCE_EXTREME};
use super::metrics::{Energetics, LengthControlMetrics, Metrics};
use super::Outcome;
use crate::config::keys::{bounds, range_error};
use crate::config::{LengthControl, SimulationConfig, SimulationPlan, DRIVEN_STRAIN_RANGE};
use crate::error::{ConfigError, SimulationError};
use crate::model::chain::{work, NEWTON_ITERATIONS_UNDER_LENGTH_CONTROL};
use crate::model::ends::{EndCondition, StrainPath, Tendon};
use crate::model::Chain;
use crate::solve::{run_events, Direction, LoopResult, RunContext};
use crate::solve::{RadauOptions, SolverStats};

/// The solver options of a length-controlled run: those of a free
/// contraction, with more Newton iterations. Under length control segments
/// come to rest and reverse again and again, so steps straddle the Fv kink
/// far more often than in a free contraction (which crosses it once per
/// segment); see [`NEWTON_ITERATIONS_UNDER_LENGTH_CONTROL`] for the
/// measurements. Free contractions keep ten: there fifteen are neutral
/// (+0.2 % instructions at N = 16, +3.3 % at N = 256), and the seed study's
/// table is pinned bit for bit.
///
/// The works (the work loop's metric among them) are under error control,
/// with `atol` in units of `F0 L0`: riding along, the work per cycle was
/// up to 11x rtol off (N = 64, one cycle, rtol 1e-9), under control within
/// 0.5 rtol. The metabolic energy rides along: its rate is clipped at zero
/// strain rate, and under control every step across a segment's return to
/// rest failed its test (the isometric contraction with a tendon at
/// N = 256 crawled).
pub fn length_control_options(chain: &Chain, plan: &SimulationPlan) -> RadauOptions {
    let mut quadrature_atol =
        vec![plan.solver.atol * chain.f0 * chain.l0 * chain.segments() as f64; work::TOTAL];
    quadrature_atol[work::METABOLIC] = f64::INFINITY;
    RadauOptions {
        max_newton_iterations: NEWTON_ITERATIONS_UNDER_LENGTH_CONTROL,
        quadrature_atol: Some(quadrature_atol),
        // Work loop N = 16, rtol 1e-8: 27 % more right-hand sides with it,
        // for a work error that is no better per cost (issue 26).
        order_reduction_control: false,
        ..solver_options(chain, &plan.solver, plan.muscle.fibre.epsdot0)
    }
}

/// The end condition of a length-controlled plan: the last mass driven,
/// or a tendon whose far end is driven and whose initial strain carries
/// the last segment's initial static force.
pub fn end_condition(plan: &SimulationPlan, lc: &LengthControl) -> EndCondition {
    let m = &plan.muscle;
    let muscle_length = m.optimal_length;
    let Some(setting) = &plan.tendon else {
        return EndCondition::Prescribed {
            path: lc.path.clone(),
            muscle_length,
        };
    };
    let e0 = lc.path.value(0.0);
    let mut tendon = Tendon {
        slack_length: setting.slack * muscle_length,
        strain_at_f0: setting.strain_at_f0,
        f0: m.max_isometric_force(),
        law: setting.law.clone(),
        thickness: 0.0,
        pennation_shortfall: 0.0,
    };
    // At rest every segment is at e(0): the last one's static force.
    let chain = Chain::new(m);
    let a0 = m.drive.as_ref().map_or(m.activation, |d| d.initial);
    let last = chain.segments() - 1;
    let mut force = chain.segment_force(last, e0, 0.0, a0).force;
    if setting.pennation > 0.0 {
        // Constant thickness h = L0 sin(alpha_0); the fibre at L0 (1 + e0)
        // carries `force`, the tendon its projection `force cos(alpha)`.
        tendon.thickness = muscle_length * setting.pennation.sin();
        let fibre = muscle_length * (1.0 + e0);
        let (p, dp) = tendon.projection(fibre);
        tendon.pennation_shortfall = fibre - p;
        force /= dp;
    }
    let initial_strain = tendon.strain_for_force(force.max(0.0));
    EndCondition::Tendon {
        tendon,
        path: lc.path.clone(),
        muscle_length,
        initial_strain,
    }
}

/// The chain of a length-controlled plan, from rest at strain `e(0)`.
fn chain_and_start(plan: &SimulationPlan, lc: &LengthControl) -> (Chain, Vec<f64>) {
    let mut chain = Chain::with_end(&plan.muscle, end_condition(plan, lc));
    // Work and metabolic energy are the protocols' metrics: always on.
    chain.energy_accounting = true;
    let y0 = chain.uniform_state(lc.path.value(0.0));
    (chain, y0)
}

/// An extreme of the end force found so far.
#[derive(Debug, Clone, Copy)]
struct Extreme {
    t: f64,
    force: f64,
}

/// The events of a length-controlled run: the end force's local maxima
/// and minima, as one event on `dF_end/dt` in either direction (as two
/// events, its evaluation at every step end was 11 % of a work loop's
/// instructions).
pub fn events() -> Vec<EventSpec> {
    vec![EventSpec {
        name: END_FORCE_EXTREME,
        g: Box::new(|chain, t, y, _| chain.end_force_rate(t, y).unwrap_or(f64::NAN)),
        direction: Direction::Either,
        terminal: false,
        accept: None,
        solver_derivative: false,
        check_inside: false,
    }]
}

/// Runs `chain` over `[0, t_end]` watching the [`events`] of length
/// control (and with steps ending at `stops`), tracking the end force's
/// extremes.
fn run_tracking_extremes(
    chain: &Chain,
    y0: &[f64],
    plan: &SimulationPlan,
    t_end: f64,
    stops: &[f64],
    ctx: &RunContext,
) -> Result<(LoopResult, Extreme, Extreme), SimulationError> {
    let specs = events();
    let events = events_on(&specs, chain);
    let f_start = chain.end_force(0.0, y0);
    let mut max = Extreme {
        t: 0.0,
        force: f_start,
    };
    let mut min = max;
    let opts = length_control_options(chain, plan);
    let loop_plan = crate::solve::LoopPlan::new(&events, stops, ctx);
    let run = run_events(chain, y0, t_end, opts, loop_plan, |_, t, y| {
        let force = chain.end_force(t, y);
        if force > max.force {
            max = Extreme { t, force };
        }
        if force < min.force {
            min = Extreme { t, force };
        }
    })
    .map_err(|e| {
        let segment = (!e.y.is_empty()).then(|| chain.min_strain(e.t, &e.y).1 + 1);
        SimulationError::from_solver(e.error, segment).with_partial(e.trajectory)
    })?;
    let f_end = chain.end_force(run.t, &run.y);
    if f_end > max.force {
        max = Extreme {
            t: run.t,
            force: f_end,
        };
    }
    if f_end < min.force {
        min = Extreme {
            t: run.t,
            force: f_end,
        };
    }
    Ok((run, max, min))
}

/// The energies of a state (kinetic, a driven last mass included; and
/// passive elastic), J. Call with the chain on the piece that holds `t`.
fn energies(chain: &Chain, t: f64, y: &[f64]) -> (f64, f64) {
    (
        chain.kinetic_energy(y) + chain.driven_kinetic_energy(t),
        chain.passive_energy(t, y),
    )
}

/// The energy balance of a length-controlled run (see [`work`]) from the
/// energies at the start and at the end.
fn energy_balance(start: (f64, f64), end: (f64, f64), run: &LoopResult) -> EnergyBalance {
    let q = &run.quadratures;
    let kinetic = end.0 - start.0;
    EnergyBalance {
        kinetic,
        work_active: q[work::ACTIVE],
        work_passive: q[work::PASSIVE],
        work_damping: q[work::DAMPING],
        work_load: q[work::LOAD],
        passive_energy_released: start.1 - end.1,
        residual: kinetic - (q[work::ACTIVE] + q[work::PASSIVE] + q[work::LOAD] + q[work::DAMPING]),
    }
}

/// The keys every length-controlled protocol reads: the strain offset
/// (not the strain table's, whose rows give the strains).
pub const OFFSET_KEYS: &[&str] = &["strain-offset"];

/// The error for a key `protocol` needs and `config` lacks.
pub fn required(key: &str, protocol: &str) -> ConfigError {
    ConfigError::new(
        key,
        "(missing)",
        format!("a value with protocol = \"{protocol}\""),
    )
}

/// Whether `x` is a strain the driven point may be given.
pub fn is_driven_strain(x: f64) -> bool {
    let (lo, hi) = DRIVEN_STRAIN_RANGE;
    x.is_finite() && (lo..=hi).contains(&x)
}

/// The checks every length-controlled protocol shares, then its strain
/// offset `e0` (0 when not given).
pub fn resolve_offset(
    config: &SimulationConfig,
    plan: &SimulationPlan,
    protocol: &str,
) -> Result<f64, ConfigError> {
    if plan.tendon.is_none() && plan.muscle.masses < 3 {
        return Err(ConfigError::new(
            "masses",
            plan.muscle.masses,
            format!(
                "at least 3 with protocol = \"{protocol}\" and no tendon (the last mass is driven, so at least one must be free), or set tendon-slack"
            ),
        ));
    }
    let offset = config.strain_offset.unwrap_or(0.0);
    if !is_driven_strain(offset) {
        return Err(range_error("strain-offset", offset));
    }
    Ok(offset)
}

/// The end of the run a protocol's own keys imply (a work loop's cycles, a
/// table's last row), and the key to name if it is too far.
pub struct ImpliedEnd {
    /// The time, s.
    pub t: f64,
    /// The key that set it.
    pub key: &'static str,
    /// How, in words.
    pub what: &'static str,
}

/// The run's end: `t-end` if given, else the implied end (bounded like
/// an explicit `t-end`), else an error asking for `t-end`.
pub fn resolve_run_end(
    config: &SimulationConfig,
    implied: Option<ImpliedEnd>,
    protocol: &str,
) -> Result<f64, ConfigError> {
    if let Some(t) = config.t_end {
        return Ok(t);
    }
    let Some(end) = implied else {
        return Err(required("t-end", protocol));
    };
    if end.t.is_nan() || end.t > bounds::TIME {
        return Err(ConfigError::new(
            end.key,
            format!("a run to t = {:e} s ({})", end.t, end.what),
            format!(
                "a run of at most {:e} s, as for t-end (fewer cycles, a higher frequency, or a t-end)",
                bounds::TIME
            ),
        ));
    }
    Ok(end.t)
}

/// Puts a resolved path into `plan`: the run lasts `t_end` (no stop rules).
pub fn set_path(plan: &mut SimulationPlan, control: LengthControl, t_end: f64) {
    plan.length_control = Some(control);
    plan.stop.t_end = Some(t_end);
}

/// The keys of a length-controlled plan every such protocol writes: no
/// stop rules but `t-end`, and the strain offset of a path that has one.
pub fn write_shared_keys(plan: &SimulationPlan, config: &mut SimulationConfig) {
    (config.time_limit, config.strain_limit) = (None, None);
    config.strain_offset = match plan.length_control.as_ref().map(|lc| &lc.path) {
        Some(StrainPath::Constant { offset })
        | Some(StrainPath::Sinusoid { offset, .. })
        | Some(StrainPath::Ramp { offset, .. }) => Some(*offset),
        _ => None,
    };
}

/// A finished length-controlled run, as a protocol's metrics read it.
pub struct LengthRun<'a> {
    /// The plan.
    pub plan: &'a SimulationPlan,
    /// Its path.
    pub control: &'a LengthControl,
    /// The chain it ran on, left on the piece that holds the end.
    pub chain: &'a Chain,
    /// The initial state.
    pub y0: &'a [f64],
    /// The end of the run, s.
    pub t_end: f64,
    /// The integration: its stops' quadratures (`at_stops`), final state.
    pub result: &'a LoopResult,
    /// End force at `t = 0`, N.
    pub start_force: f64,
    /// The end force's largest value over the run: `(t, force)`.
    pub max_force: (f64, f64),
    /// The end force's smallest value over the run: `(t, force)`.
    pub min_force: (f64, f64),
    /// End force at the end of the run, N.
    pub final_force: f64,
}

/// What a protocol's metrics add to a length-controlled run: a further
/// pass's solver counters, counted as an integration.
#[derive(Debug, Default)]
pub struct ExtraPasses {
    /// Their solver counters.
    pub stats: SolverStats,
    /// How many.
    pub integrations: usize,
}

/// Runs a length-controlled plan: its path over `[0, t_end]` with steps
/// ending at `stops` (where the works are read exactly), tracking the end
/// force's extremes, then `metrics` of the run (which may integrate again,
/// counting into the [`ExtraPasses`] it is given).
pub fn run_length_control(
    plan: &SimulationPlan,
    ctx: &RunContext,
    stops: &[f64],
    metrics: impl FnOnce(&LengthRun<'_>, &mut ExtraPasses) -> Result<Metrics, SimulationError>,
) -> Result<Outcome, SimulationError> {
    let lc = plan
        .length_control
        .as_ref()
        .expect("a length-controlled plan has its path");
    let t_end = plan.stop.t_end.expect("resolved with a t-end");
    let (chain, y0) = chain_and_start(plan, lc);
    // (The chain starts on the piece at t = 0; the loop moves it on.)
    let start_force = chain.end_force(0.0, &y0);
    let start = energies(&chain, 0.0, &y0);
    let (run, max, min) = run_tracking_extremes(&chain, &y0, plan, t_end, stops, ctx)?;
    // The loop left the chain on the last piece, which holds the end.
    let end = energies(&chain, run.t, &run.y);
    let final_force = chain.end_force(run.t, &run.y);
    let energetics = Energetics::from_quadratures(&run.quadratures);
    let mut extra = ExtraPasses::default();
    let finished = LengthRun {
        plan,
        control: lc,
        chain: &chain,
        y0: &y0,
        t_end,
        result: &run,
        start_force,
        max_force: (max.t, max.force),
        min_force: (min.t, min.force),
        final_force,
    };
    let metrics = metrics(&finished, &mut extra)?;
    let mut stats = run.stats;
    stats.accumulate(&extra.stats);
    Ok(Outcome {
        plan: plan.clone(),
        metrics,
        energetics: Some(energetics),
        stop_reason: StopReason::TEnd,
        t_final: run.t,
        y_final: run.y.clone(),
        energy: Some(energy_balance(start, end, &run)),
        stats,
        integrations: 1 + extra.integrations,
        trajectory: run.trajectory,
        continuum: None,
    })
}

/// The end-force extremes of a length-controlled run: the metrics of a
/// protocol without a metric of its own (`ramp`, `strain-table`).
pub fn end_force_extremes(run: &LengthRun<'_>) -> Metrics {
    Metrics::LengthControl(LengthControlMetrics {
        max_end_force_n: run.max_force.1,
        min_end_force_n: run.min_force.1,
        final_end_force_n: run.final_force,
    })
}

/// The chain a plan runs on (the constant-load chain for isotonic and
/// prestretch), for writers that rebuild it from a plan.
pub fn chain_of(plan: &SimulationPlan) -> Chain {
    match &plan.length_control {
        Some(lc) => chain_and_start(plan, lc).0,
        None => Chain::new(&plan.muscle),
    }
}
