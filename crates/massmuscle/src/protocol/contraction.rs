//! One contraction from a rest state (simulations I and II): the velocity
//! peak of the free end and the strain limit as events on the generic
//! event loop ([`crate::solve::run_events`]), which locates each on the dense output
//! and lands on it.

use super::events::{events_on, EventSpec, STRAIN_LIMIT, VELOCITY_PEAK};
use super::metrics::Energetics;
use crate::config::{SolverSettings, StopRules};
use crate::error::SimulationError;
use crate::model::chain::{work, NEWTON_ITERATIONS_AT_KINK};
use crate::model::Chain;
use crate::solve::{run_events, Direction, Event, LoopEnd, RunContext, Trajectory};
use crate::solve::{OdeSystem, RadauOptions, SolverStats};
use serde::Serialize;

/// Why the integration ended.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize)]
#[serde(rename_all = "snake_case")]
pub enum StopReason {
    /// The velocity peak was passed and located.
    Peak,
    /// A segment reached the strain limit.
    StrainLimit,
    /// `t_end` was reached.
    TEnd,
    /// The time limit was reached.
    TimeLimit,
}

impl StopReason {
    /// What stopped the run, in the words of the keys a user sets.
    pub fn describe(&self) -> &'static str {
        match self {
            StopReason::Peak => "the velocity peak was located",
            StopReason::StrainLimit => "a segment reached strain-limit",
            StopReason::TEnd => "t-end was reached",
            StopReason::TimeLimit => "time-limit was reached",
        }
    }
}

/// The extremum of the free end's velocity.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Peak {
    /// Time, s.
    pub t: f64,
    /// Velocity of the free end, m/s (negative: shortening).
    pub velocity: f64,
    /// Muscle length there, m.
    pub length: f64,
    /// Whether it is an interior local minimum (as opposed to the end of the run).
    pub interior: bool,
}

/// Energy accounting at the end of the run, J.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct EnergyBalance {
    /// Kinetic energy at the end.
    pub kinetic: f64,
    /// Work done on the masses by the contractile elements.
    pub work_active: f64,
    /// Work done on the masses by the parallel elastic elements.
    pub work_passive: f64,
    /// Work done on the masses by the parallel dampers (never positive).
    pub work_damping: f64,
    /// Work done on the free end by the external force.
    pub work_load: f64,
    /// Decrease of the elastic energy stored in the parallel elements
    /// (equals `work_passive` exactly in the continuous model).
    pub passive_energy_released: f64,
    /// `kinetic - (work_active + work_passive + work_damping + work_load)`:
    /// zero up to the integration error.
    pub residual: f64,
}

/// Result of one contraction.
#[derive(Debug, Clone)]
pub struct Contraction {
    /// The extremum of the free end's velocity.
    pub peak: Peak,
    /// Why the run ended.
    pub stop_reason: StopReason,
    /// Final time, s.
    pub t_final: f64,
    /// Final state `[x2, v2, ..., xN, vN]`.
    pub y_final: Vec<f64>,
    /// Energy accounting (`None` when the chain does not integrate it).
    pub energy: Option<EnergyBalance>,
    /// Work on the load, metabolic energy, efficiency (the same condition).
    pub energetics: Option<Energetics>,
    /// Solver counters.
    pub stats: SolverStats,
    /// The solution, if asked for.
    pub trajectory: Option<Trajectory>,
}

/// The solver options of a chain: the user's tolerances, the absolute
/// ones scaled by `L0` for positions and `L0 |epsdot0|` for velocities (the
/// activation, a fraction, takes the plain `atol`), and the Newton
/// iterations the Fv kink needs.
pub fn solver_options(chain: &Chain, solver: &SolverSettings, epsdot0: f64) -> RadauOptions {
    let n = chain.dim();
    let length_scale = chain.l0 * chain.segments() as f64;
    let mut atol = vec![solver.atol; n];
    for k in 0..chain.mechanical_dim() / 2 {
        atol[2 * k] = solver.atol * length_scale;
        atol[2 * k + 1] = solver.atol * length_scale * epsdot0.abs();
    }
    RadauOptions {
        rtol: solver.rtol,
        atol,
        max_steps: solver.max_steps,
        max_newton_iterations: NEWTON_ITERATIONS_AT_KINK,
        ..Default::default()
    }
}

/// The events of a free contraction under `stop` rules: the velocity
/// peak of the free end (a local minimum of `v_N` while it is negative;
/// terminal unless `t_end` is given, when every peak is a candidate) and
/// the strain limit (terminal; not with `t_end`).
pub fn events(stop: &StopRules) -> Vec<EventSpec> {
    let stop_at_first_peak = stop.t_end.is_none();
    let mut events = vec![EventSpec {
        name: VELOCITY_PEAK,
        // A local minimum of the end velocity: acceleration crosses - to +.
        g: Box::new(|chain, _, y, dydt| match dydt {
            Some(d) => d[chain.mechanical_dim() - 1],
            None => chain.end_acceleration(y).unwrap_or(f64::NAN),
        }),
        direction: Direction::Rising,
        terminal: stop_at_first_peak,
        accept: Some(Box::new(|chain, _, y| chain.end_velocity(y) < 0.0)),
        solver_derivative: true,
        // Long steps can pass a shallow first peak unseen (a slow muscle,
        // activation 0.7, scale 2, prestretched 0.42, rtol 1e-8).
        check_inside: true,
    }];
    if stop_at_first_peak {
        let strain_limit = stop.strain_limit;
        events.push(EventSpec {
            name: STRAIN_LIMIT,
            g: Box::new(move |chain, t, y, _| chain.min_strain(t, y).0 - strain_limit),
            direction: Direction::Falling,
            terminal: true,
            accept: None,
            solver_derivative: false,
            check_inside: false,
        });
    }
    events
}

/// How a run with a length floor ended (see [`run_contraction_above`]).
pub(crate) enum Ended {
    /// The run as without a floor.
    Contraction(Box<Contraction>),
    /// The muscle shortened to the floor before its velocity peak; the
    /// solver counters of the run so far.
    BelowFloor(SolverStats),
}

impl Ended {
    /// The contraction of a run without a floor (which always has one).
    pub(crate) fn without_floor(self) -> Contraction {
        match self {
            Ended::Contraction(c) => *c,
            Ended::BelowFloor(_) => unreachable!("only a length floor ends a run early"),
        }
    }
}

/// Runs `chain` from the rest state `y0` under `stop` rules, watching the
/// [`events`] of a free contraction.
pub fn run_contraction(
    chain: &Chain,
    y0: &[f64],
    solver: &SolverSettings,
    stop: &StopRules,
    epsdot0: f64,
    ctx: &RunContext,
) -> Result<Contraction, SimulationError> {
    run_contraction_above(chain, y0, solver, stop, epsdot0, ctx, None).map(Ended::without_floor)
}

/// [`run_contraction`], ended early if the muscle shortens to
/// `length_floor` (m) before its velocity peak. Up to that moment the run
/// takes exactly the steps of the run without a floor, so a run that
/// reaches its peak first is that run, bit for bit. A floor needs the run
/// to stop at its first peak (no `t_end`).
pub(crate) fn run_contraction_above(
    chain: &Chain,
    y0: &[f64],
    solver: &SolverSettings,
    stop: &StopRules,
    epsdot0: f64,
    ctx: &RunContext,
    length_floor: Option<f64>,
) -> Result<Ended, SimulationError> {
    let stop_at_first_peak = stop.t_end.is_none();
    assert!(
        stop_at_first_peak || length_floor.is_none(),
        "a length floor needs a run that stops at its first peak"
    );
    let specs = events(stop);
    let mut events = events_on(&specs, chain);
    let floor_index = events.len();
    if let Some(floor) = length_floor {
        events.push(Event {
            g: Box::new(move |_, y, _| chain.length(y) - floor),
            direction: Direction::Falling,
            terminal: true,
            accept: None,
            check_inside: false,
        });
    }
    let name_of = |k: usize| specs.get(k).map(|spec| spec.name);
    let mut best = Peak {
        t: 0.0,
        velocity: chain.end_velocity(y0),
        length: chain.length(y0),
        interior: false,
    };
    let t_final = stop.t_end.unwrap_or(stop.time_limit);
    let opts = solver_options(chain, solver, epsdot0);
    let loop_plan = crate::solve::LoopPlan::new(&events, &[], ctx);
    let run = run_events(chain, y0, t_final, opts, loop_plan, |k, t, y| {
        if name_of(k) == Some(VELOCITY_PEAK) {
            let v = chain.end_velocity(y);
            if v < best.velocity || !best.interior {
                best = Peak {
                    t,
                    velocity: v,
                    length: chain.length(y),
                    interior: true,
                };
            }
        }
    })
    .map_err(|e| {
        let segment = (!e.y.is_empty()).then(|| chain.min_strain(e.t, &e.y).1 + 1);
        SimulationError::from_solver(e.error, segment).with_partial(e.trajectory)
    })?;
    let reason = match run.end {
        LoopEnd::Event(k) if k == floor_index && length_floor.is_some() => {
            return Ok(Ended::BelowFloor(run.stats))
        }
        LoopEnd::Event(k) => match name_of(k) {
            Some(VELOCITY_PEAK) => StopReason::Peak,
            Some(STRAIN_LIMIT) => StopReason::StrainLimit,
            _ => unreachable!("event {k} is not terminal or does not exist"),
        },
        LoopEnd::Finished if stop.t_end.is_some() => StopReason::TEnd,
        LoopEnd::Finished => StopReason::TimeLimit,
    };
    // The end of the run is a candidate when no interior peak beats it.
    let y_end = &run.y;
    let v_end = chain.end_velocity(y_end);
    if v_end < best.velocity {
        best = Peak {
            t: run.t,
            velocity: v_end,
            length: chain.length(y_end),
            interior: false,
        };
    }
    let q = &run.quadratures;
    let kinetic = chain.kinetic_energy(y_end) - chain.kinetic_energy(y0);
    let energy = (q.len() >= work::COUNT).then(|| EnergyBalance {
        kinetic,
        work_active: q[work::ACTIVE],
        work_passive: q[work::PASSIVE],
        work_damping: q[work::DAMPING],
        work_load: q[work::LOAD],
        passive_energy_released: chain.passive_energy(0.0, y0) - chain.passive_energy(run.t, y_end),
        residual: kinetic - (q[work::ACTIVE] + q[work::PASSIVE] + q[work::LOAD] + q[work::DAMPING]),
    });
    let energetics = (q.len() == work::TOTAL).then(|| Energetics::from_quadratures(q));
    Ok(Ended::Contraction(Box::new(Contraction {
        peak: best,
        energetics,
        stop_reason: reason,
        t_final: run.t,
        y_final: run.y,
        energy,
        stats: run.stats,
        trajectory: run.trajectory,
    })))
}
