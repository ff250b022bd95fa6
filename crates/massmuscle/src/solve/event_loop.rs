//! The generic event loop every protocol runs on: it drives the integrator
//! step by step through the breakpoints of the system's input (never
//! stepping across one), watches a list of [`Event`]s between steps,
//! locates each crossing on the dense output (Brent's method), and *lands*
//! on it: the step is retaken so that it ends exactly at the event, and the
//! state there is as accurate as at any step end.

use super::context::RunContext;
use super::events::brent_root;
use super::{OdeSystem, Piecewise, Radau5, RadauOptions, SolverError, SolverStats};

/// Which sign change of `g` counts.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Direction {
    /// From negative to non-negative.
    Rising,
    /// From positive to non-positive.
    Falling,
    /// Either of the two (one evaluation of `g` where two events on the
    /// same function would need two).
    Either,
}

/// The event function: `g(t, y, dydt)`, where `dydt` is the solver's
/// derivative at step ends and `None` at points of the dense output.
pub type EventFunction<'a> = Box<dyn Fn(f64, &[f64], Option<&[f64]>) -> f64 + 'a>;

/// A condition on the state at a located root (see [`Event::accept`]).
pub type RootCondition<'a> = Box<dyn Fn(f64, &[f64]) -> bool + 'a>;

/// An event: a sign change of `g` in `direction`.
pub struct Event<'a> {
    /// The event function.
    pub g: EventFunction<'a>,
    /// Which crossing counts.
    pub direction: Direction,
    /// Whether the integration ends there.
    pub terminal: bool,
    /// A condition the state at the located root must meet (else the
    /// crossing is ignored): e.g. a velocity minimum counts as the
    /// shortening peak only while the muscle shortens.
    pub accept: Option<RootCondition<'a>>,
    /// Whether each step is also checked at [`INSIDE_CHECKS`] points of its
    /// dense output, the first crossing taken: a long step can carry `g`
    /// across zero and back (an extremum of a smooth quantity, the free
    /// end's first velocity peak, would go unseen) or across it three
    /// times (Brent's method on the whole step may find a later root). A
    /// step with one sign change only is searched whole, as without.
    pub check_inside: bool,
}

/// Interior points (equally spaced) at which an event with
/// [`Event::check_inside`] is evaluated on every step.
pub const INSIDE_CHECKS: usize = 3;

pub use super::trajectory::Trajectory;

/// How the loop ended.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum LoopEnd {
    /// A terminal event (its index) was located and landed on.
    Event(usize),
    /// The final time was reached.
    Finished,
}

/// A failed integration and the state it failed from.
#[derive(Debug, Clone)]
pub struct LoopError {
    /// What the solver said.
    pub error: SolverError,
    /// The time of the state below, s.
    pub t: f64,
    /// The state at the start of the failed step.
    pub y: Vec<f64>,
    /// The samples recorded up to the failure (when recording).
    pub trajectory: Option<Box<Trajectory>>,
}

/// What [`run_events`] leaves behind.
pub struct LoopResult {
    /// How it ended.
    pub end: LoopEnd,
    /// Final time, s.
    pub t: f64,
    /// Final state.
    pub y: Vec<f64>,
    /// Quadratures integrated to the final time.
    pub quadratures: Vec<f64>,
    /// The quadratures at each requested stop time reached: `(t, values)`.
    pub at_stops: Vec<(f64, Vec<f64>)>,
    /// Solver counters.
    pub stats: SolverStats,
    /// The samples, if recorded.
    pub trajectory: Option<Trajectory>,
}

/// What an event loop watches and where it stops, and under which context:
/// the plan of [`run_events`] and [`run_events_observed`] beside the system,
/// its start, its end and the solver's options.
#[derive(Clone, Copy)]
pub struct LoopPlan<'a> {
    /// The events watched between steps.
    pub events: &'a [Event<'a>],
    /// Sorted times at which a step ends exactly, where the protocol needs
    /// the quadratures (e.g. cycle ends); the integration carries on from
    /// there without a restart, since the system is smooth across them.
    pub stops: &'a [f64],
    /// The cancel flag, recording and requested sample times.
    pub ctx: &'a RunContext,
}

impl<'a> LoopPlan<'a> {
    /// Watches `events`, stops at `stops`, under `ctx`.
    pub fn new(events: &'a [Event<'a>], stops: &'a [f64], ctx: &'a RunContext) -> Self {
        Self { events, stops, ctx }
    }
}

/// Integrates `sys` from `(0, y0)` to `t_final` through its breakpoints,
/// watching the plan's events and ending a step exactly at each of its
/// stops, under its context; `on_event(k, t, y)` is called at every
/// located event `k` (terminal or not) after landing on it.
pub fn run_events<S: OdeSystem + Piecewise>(
    sys: &S,
    y0: &[f64],
    t_final: f64,
    opts: RadauOptions,
    plan: LoopPlan<'_>,
    on_event: impl FnMut(usize, f64, &[f64]),
) -> Result<LoopResult, LoopError> {
    run_events_observed(sys, y0, t_final, opts, plan, &mut (), on_event)
}

/// Follows an integration step by step: told of every accepted step (with
/// the integrator, whose stages and Newton matrices it may use), of every
/// step undone to land on an event, and of every piece entered. The forward
/// sensitivities (`solve::sensitivity`) ride along the event loop this way.
pub trait StepObserver<S: OdeSystem + ?Sized> {
    /// The system entered the piece that starts at `t` (at the start, and
    /// at each breakpoint, where the integrator restarts).
    fn piece_entered(&mut self, _t: f64) {}
    /// A step was accepted; `ode` stands at its end.
    fn accepted(&mut self, _ode: &mut Radau5<'_, S>) -> Result<(), SolverError> {
        Ok(())
    }
    /// The last accepted step was undone (to land on an event inside it).
    fn rewound(&mut self) {}
}

/// Observes nothing.
impl<S: OdeSystem + ?Sized> StepObserver<S> for () {}

/// [`run_events`] with an [`StepObserver`] told of each step.
pub fn run_events_observed<S: OdeSystem + Piecewise, O: StepObserver<S>>(
    sys: &S,
    y0: &[f64],
    t_final: f64,
    mut opts: RadauOptions,
    plan: LoopPlan<'_>,
    observer: &mut O,
    mut on_event: impl FnMut(usize, f64, &[f64]),
) -> Result<LoopResult, LoopError> {
    let LoopPlan { events, stops, ctx } = plan;
    // A failure hands back the samples recorded so far.
    let fail = |error: SolverError, t: f64, y: &[f64], traj: &mut Option<Trajectory>| LoopError {
        error,
        t,
        y: y.to_vec(),
        trajectory: traj.take().map(Box::new),
    };
    if opts.cancel.is_none() {
        opts.cancel = ctx.cancel.clone();
    }

    // Setup: the first piece, the integrator, the samples, the events at 0.
    sys.enter_piece(0.0);
    observer.piece_entered(0.0);
    let edges = Edges {
        sys,
        stops,
        t_final,
    };
    let mut reached = StopsReached::new(stops);
    let mut ode = Radau5::new(sys, 0.0, y0, edges.bound(0.0), opts)
        .map_err(|e| fail(e, 0.0, y0, &mut None))?;
    let (mut traj, t_eval) = new_trajectory(sys, ctx);
    let t_eval: &[f64] = t_eval.as_deref().unwrap_or(&[]);
    sample(&mut traj, &ode, sys, t_eval);
    let mut watch = Watch::new(events, y0, &ode);
    let mut buf = vec![0.0; sys.dim()];

    loop {
        // A step; a failed one leaves the state at its start.
        ode.step()
            .map_err(|e| fail(e, ode.t(), ode.y(), &mut traj))?;
        observer
            .accepted(&mut ode)
            .map_err(|e| fail(e, ode.t(), ode.y(), &mut traj))?;
        sample(&mut traj, &ode, sys, t_eval);

        // The events in it: the earliest accepted crossing, landed on.
        let g_now = evaluate_at_step_end(events, &ode);
        let first = first_crossing(events, &watch, &g_now, &ode, &mut buf);
        watch.step_taken(g_now);
        if let Some((t_event, k, crossed_rising)) = first {
            land(&mut ode, t_event, &mut traj, sys, t_eval, observer)
                .map_err(|e| fail(e, ode.t(), ode.y(), &mut traj))?;
            watch.landed(events, k, crossed_rising, &ode);
            on_event(k, ode.t(), ode.y());
            if events[k].terminal {
                return Ok(finish(ode, LoopEnd::Event(k), traj, reached.at));
            }
        }

        // The end of a piece: the stops there, then the end of the run or
        // the next piece.
        if ode.finished() {
            reached.reach(ode.t(), ode.quadratures());
            if ode.t() >= t_final {
                return Ok(finish(ode, LoopEnd::Finished, traj, reached.at));
            }
            next_piece(&mut ode, &edges, observer, &mut traj, events, &mut watch)
                .map_err(|e| fail(e, ode.t(), ode.y(), &mut traj))?;
        }
    }
}

/// The edges of a run, where a step must end: the system's breakpoints,
/// the plan's stops and the final time.
struct Edges<'a, S> {
    sys: &'a S,
    /// Sorted stop times, s.
    stops: &'a [f64],
    /// The final time, s.
    t_final: f64,
}

impl<S: Piecewise> Edges<'_, S> {
    /// The first stop after `t`.
    fn next_stop(&self, t: f64) -> Option<f64> {
        self.stops.iter().copied().find(|&s| s > t)
    }

    /// The first edge after `t`.
    fn next_edge(&self, t: f64) -> f64 {
        let b = self
            .sys
            .next_breakpoint(t)
            .map_or(self.t_final, |b| b.min(self.t_final));
        self.next_stop(t).map_or(b, |s| s.min(b))
    }

    /// The end of the next step from `t`: the next edge, with the edges
    /// that coincide with it (see [`coincide`]).
    fn bound(&self, t: f64) -> f64 {
        let mut b = self.next_edge(t);
        while b < self.t_final {
            let c = self.next_edge(b);
            if !coincide(b, c) {
                break;
            }
            b = c;
        }
        b
    }

    /// The last breakpoint that coincides with `t` (or `t`): where the
    /// piece to enter at `t` starts.
    fn piece_start(&self, t: f64) -> f64 {
        let mut te = t;
        while let Some(b) = self.sys.next_breakpoint(te).filter(|&b| coincide(te, b)) {
            te = b;
        }
        te
    }
}

/// The stops reached so far and the quadratures there.
struct StopsReached<'a> {
    /// Sorted stop times, s.
    stops: &'a [f64],
    /// How many of them were reached.
    passed: usize,
    /// `(t, quadratures)` at each stop reached.
    at: Vec<(f64, Vec<f64>)>,
}

impl<'a> StopsReached<'a> {
    fn new(stops: &'a [f64]) -> Self {
        Self {
            stops,
            passed: 0,
            at: Vec::new(),
        }
    }

    /// Records every stop up to `t` not yet reached (one that coincides
    /// with a breakpoint just after it is reached there).
    fn reach(&mut self, t: f64, quadratures: &[f64]) {
        while let Some(&s) = self.stops.get(self.passed).filter(|&&s| s <= t) {
            self.at.push((s, quadratures.to_vec()));
            self.passed += 1;
        }
    }
}

/// The trajectory to record into (if the context records) and the
/// requested sample times.
fn new_trajectory<S: OdeSystem>(
    sys: &S,
    ctx: &RunContext,
) -> (Option<Trajectory>, Option<std::sync::Arc<[f64]>>) {
    let record = ctx.record;
    let t_eval = if record { ctx.t_eval.clone() } else { None };
    let traj = record.then(|| Trajectory {
        dim: sys.dim(),
        quadratures: sys.quadrature_dim(),
        requested: t_eval.as_ref().map(|_| {
            Box::new(Trajectory {
                dim: sys.dim(),
                quadratures: sys.quadrature_dim(),
                ..Default::default()
            })
        }),
        ..Default::default()
    });
    (traj, t_eval)
}

/// The event functions at the step end where `ode` stands.
fn evaluate_at_step_end<S: OdeSystem>(events: &[Event<'_>], ode: &Radau5<'_, S>) -> Vec<f64> {
    let t1 = ode.t();
    events
        .iter()
        .map(|e| (e.g)(t1, ode.y(), Some(ode.dydt())))
        .collect()
}

/// The event functions' state between steps.
struct Watch {
    /// Each event function at the start of the next step.
    g_prev: Vec<f64>,
    /// For `Either` events: the direction crossed at the point just
    /// landed on, not counted in the next step.
    blocked: Vec<Option<Direction>>,
}

impl Watch {
    /// The event functions at the start `(0, y0)`, where `ode` stands.
    fn new<S: OdeSystem>(events: &[Event<'_>], y0: &[f64], ode: &Radau5<'_, S>) -> Self {
        Self {
            g_prev: events
                .iter()
                .map(|e| (e.g)(0.0, y0, Some(ode.dydt())))
                .collect(),
            blocked: vec![None; events.len()],
        }
    }

    /// A step ended with the event functions at `g_now`.
    fn step_taken(&mut self, g_now: Vec<f64>) {
        self.g_prev = g_now;
        self.blocked.iter_mut().for_each(|b| *b = None);
    }

    /// `ode` landed on the root of event `k`, crossed rising or not.
    fn landed<S: OdeSystem>(
        &mut self,
        events: &[Event<'_>],
        k: usize,
        crossed_rising: bool,
        ode: &Radau5<'_, S>,
    ) {
        for (j, e) in events.iter().enumerate() {
            // The landed point sits on event k's root: do not count it
            // twice. An `Either` event keeps g there (like a second event
            // of the other direction would) and blocks the direction just
            // crossed for one step.
            self.g_prev[j] = if j == k && e.direction != Direction::Either {
                0.0
            } else {
                (e.g)(ode.t(), ode.y(), Some(ode.dydt()))
            };
        }
        if events[k].direction == Direction::Either {
            self.blocked[k] = Some(if crossed_rising {
                Direction::Rising
            } else {
                Direction::Falling
            });
        }
    }

    /// The integrator restarted at `t` on a new piece: the event functions
    /// there, none blocked.
    fn piece_restarted<S: OdeSystem>(&mut self, events: &[Event<'_>], t: f64, ode: &Radau5<'_, S>) {
        for (j, e) in events.iter().enumerate() {
            self.blocked[j] = None;
            self.g_prev[j] = (e.g)(t, ode.y(), Some(ode.dydt()));
        }
    }
}

/// The earliest accepted crossing `(t, event index, crossed rising)` in the
/// last step of `ode`, located by Brent's method on its dense output;
/// `g_now` are the event functions at its end, `buf` a state-sized scratch.
fn first_crossing<S: OdeSystem>(
    events: &[Event<'_>],
    watch: &Watch,
    g_now: &[f64],
    ode: &Radau5<'_, S>,
    buf: &mut [f64],
) -> Option<(f64, usize, bool)> {
    let (t0, t1) = (ode.t_prev(), ode.t());
    let time_tol = 4.0 * f64::EPSILON * t1.max(1e-300);
    let mut first: Option<(f64, usize, bool)> = None;
    for (k, e) in events.iter().enumerate() {
        let crosses = |ga: f64, gb: f64| {
            let rising = ga < 0.0 && gb >= 0.0;
            let falling = ga > 0.0 && gb <= 0.0;
            match e.direction {
                Direction::Rising => rising,
                Direction::Falling => falling,
                Direction::Either => match watch.blocked[k] {
                    Some(Direction::Rising) => falling,
                    Some(Direction::Falling) => rising,
                    _ => rising || falling,
                },
            }
        };
        let (ga, gb) = (watch.g_prev[k], g_now[k]);
        // The step's parts in order: the whole step, or for an event
        // checked inside, its parts between the interior points (the first
        // crossing may sit before a later one the ends also show). A step
        // whose ends cross and whose interior shows no other sign change is
        // searched whole: the root located as without the check, bit for
        // bit.
        let mut whole = [(t1, gb); INSIDE_CHECKS + 2];
        whole[0] = (t0, ga);
        let parts = if e.check_inside {
            let parts = split_step(e, ode, buf, (t0, ga), (t1, gb));
            let changes = parts
                .windows(2)
                .filter(|p| (p[0].1 < 0.0) != (p[1].1 < 0.0))
                .count();
            if changes == 1 && crosses(ga, gb) {
                whole
            } else {
                parts
            }
        } else {
            whole
        };
        for pair in parts.windows(2) {
            let ((ta, ga), (tb, gb)) = (pair[0], pair[1]);
            if ta >= tb || !crosses(ga, gb) {
                continue;
            }
            let t_root = brent_root(
                |t| {
                    ode.dense_output(t, buf);
                    (e.g)(t, buf, None)
                },
                ta,
                tb,
                ga,
                gb,
                time_tol,
                200,
            );
            if let Some(accept) = &e.accept {
                ode.dense_output(t_root, buf);
                if !accept(t_root, buf) {
                    // A rejected root: a later part may hold an accepted one.
                    continue;
                }
            }
            if first.is_none_or(|(t, _, _)| t_root < t) {
                first = Some((t_root, k, ga < 0.0));
            }
            break;
        }
    }
    first
}

/// A step from `start` to `end` (each `(t, g)`) with `g` on its dense
/// output at [`INSIDE_CHECKS`] equally spaced points between, in order.
fn split_step<S: OdeSystem>(
    e: &Event<'_>,
    ode: &Radau5<'_, S>,
    buf: &mut [f64],
    start: (f64, f64),
    end: (f64, f64),
) -> [(f64, f64); INSIDE_CHECKS + 2] {
    let mut parts = [end; INSIDE_CHECKS + 2];
    parts[0] = start;
    let h = end.0 - start.0;
    for (j, part) in parts.iter_mut().enumerate().take(INSIDE_CHECKS + 1).skip(1) {
        let t = start.0 + h * j as f64 / (INSIDE_CHECKS + 1) as f64;
        ode.dense_output(t, buf);
        *part = (t, (e.g)(t, buf, None));
    }
    parts
}

/// Carries on past the end `t` of a piece (not the final time): across a
/// stop only, with the next bound; across a breakpoint (or several that
/// coincide), onto the piece after them, restarting the integrator there.
fn next_piece<S: OdeSystem + Piecewise, O: StepObserver<S>>(
    ode: &mut Radau5<'_, S>,
    edges: &Edges<'_, S>,
    observer: &mut O,
    traj: &mut Option<Trajectory>,
    events: &[Event<'_>],
    watch: &mut Watch,
) -> Result<(), SolverError> {
    let (sys, t) = (edges.sys, ode.t());
    let piece_start = edges.piece_start(t);
    if piece_start == t && sys.next_breakpoint(ode.t_prev()).is_none_or(|b| b > t) {
        // Only a stop: the system is smooth here, carry on.
        ode.set_t_bound(edges.bound(t));
        return Ok(());
    }
    sys.enter_piece(piece_start);
    observer.piece_entered(piece_start);
    ode.set_t_bound(edges.bound(piece_start));
    ode.restart()?;
    if let Some(tr) = traj.as_mut() {
        // The sample at the breakpoint shows the value after it.
        if let Some(u) = tr.input.last_mut() {
            *u = sys.input(t);
        }
    }
    watch.piece_restarted(events, t, ode);
    Ok(())
}

/// Breakpoints, stops and the final time closer than this, relative to
/// the time, are one edge: a step between them would be a few rounding
/// units long, below the smallest step the solver takes (a burst edge
/// computed as `on + (k + duty) / f` that falls on a cycle end `k / f`,
/// a strain-table row at 0.30000000000000004 and an onset at 0.3). The
/// pieces' formulas hold to within this of their ends.
pub const COINCIDENT_RTOL: f64 = 1e-12;

/// Whether edge `b` after edge `a` is the same edge ([`COINCIDENT_RTOL`]).
fn coincide(a: f64, b: f64) -> bool {
    b - a <= COINCIDENT_RTOL * a.abs().max(b.abs())
}

/// Records the solver's current state (if a trajectory is kept), and
/// before it the requested times `t_eval` the last step passed.
fn sample<S: OdeSystem + Piecewise>(
    traj: &mut Option<Trajectory>,
    ode: &Radau5<'_, S>,
    sys: &S,
    t_eval: &[f64],
) {
    let Some(tr) = traj.as_mut() else {
        return;
    };
    if let Some(req) = tr.requested.as_deref_mut() {
        let (t1, nq) = (ode.t(), tr.quadratures);
        // The previous sample: the start of the step just taken.
        let start = tr.t.last().map(|&t0| (t0, &tr.quad[tr.quad.len() - nq..]));
        while let Some(&t) = t_eval.get(req.len()) {
            if t > t1 {
                break;
            }
            match start {
                Some((t0, q0)) if t < t1 => sample_dense(req, ode, sys, t, t0, q0),
                // At the step's end (or at the start of the run).
                _ => req.push(t, ode.y(), ode.dydt(), ode.quadratures(), sys.input(t)),
            }
        }
    }
    tr.push(
        ode.t(),
        ode.y(),
        ode.dydt(),
        ode.quadratures(),
        sys.input(ode.t()),
    );
}

/// Samples the last step `[t0, ode.t()]` at `t` from its dense output;
/// `q0` are the quadratures at `t0`.
fn sample_dense<S: OdeSystem + Piecewise>(
    req: &mut Trajectory,
    ode: &Radau5<'_, S>,
    sys: &S,
    t: f64,
    t0: f64,
    q0: &[f64],
) {
    let n = sys.dim();
    let mut y = vec![0.0; n];
    ode.dense_output(t, &mut y);
    let mut dydt = vec![0.0; n];
    if sys.rhs(t, &y, &mut dydt).is_err() {
        dydt.fill(f64::NAN);
    }
    let mut q = q0.to_vec();
    if !q.is_empty() {
        // 3-point Gauss-Legendre on [t0, t]: exact for polynomials of
        // degree 5, beyond the dense output's own order.
        let r = 0.15f64.sqrt();
        let (mut ys, mut g) = (vec![0.0; n], vec![0.0; q.len()]);
        for (node, weight) in [
            (0.5 - r, 5.0 / 18.0),
            (0.5, 8.0 / 18.0),
            (0.5 + r, 5.0 / 18.0),
        ] {
            let s = t0 + node * (t - t0);
            ode.dense_output(s, &mut ys);
            sys.quadrature(s, &ys, &mut g);
            for (qi, gi) in q.iter_mut().zip(&g) {
                *qi += weight * (t - t0) * gi;
            }
        }
    }
    req.push(t, &y, &dydt, &q, sys.input(t));
}

fn finish<S: OdeSystem>(
    ode: Radau5<'_, S>,
    end: LoopEnd,
    trajectory: Option<Trajectory>,
    at_stops: Vec<(f64, Vec<f64>)>,
) -> LoopResult {
    LoopResult {
        end,
        t: ode.t(),
        y: ode.y().to_vec(),
        quadratures: ode.quadratures().to_vec(),
        at_stops,
        stats: ode.stats(),
        trajectory,
    }
}

/// Re-integrates the last step so that it ends exactly at `t_event`.
fn land<S: OdeSystem + Piecewise, O: StepObserver<S>>(
    ode: &mut Radau5<'_, S>,
    t_event: f64,
    traj: &mut Option<Trajectory>,
    sys: &S,
    t_eval: &[f64],
    observer: &mut O,
) -> Result<(), SolverError> {
    if t_event >= ode.t() {
        return Ok(());
    }
    let bound = ode.t_bound();
    if ode.rewind() {
        observer.rewound();
    }
    if let Some(tr) = traj.as_mut() {
        tr.pop();
    }
    ode.set_t_bound(t_event);
    while !ode.finished() {
        ode.step()?;
        observer.accepted(ode)?;
        sample(traj, ode, sys, t_eval);
    }
    ode.set_t_bound(bound);
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::{BandMatrix, Bandwidth, DomainError};

    /// `y' = 1`: Radau IIA is exact, so one step of length 1 from `y = 0`
    /// is accepted whole.
    struct Ramp;

    impl OdeSystem for Ramp {
        fn dim(&self) -> usize {
            1
        }
        fn bandwidth(&self) -> Bandwidth {
            Bandwidth { lower: 0, upper: 0 }
        }
        fn rhs(&self, _: f64, _: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
            dy[0] = 1.0;
            Ok(())
        }
        fn jacobian(
            &self,
            _: f64,
            _: &[f64],
            jac: &mut BandMatrix<f64>,
        ) -> Result<(), DomainError> {
            jac.set(0, 0, 0.0);
            Ok(())
        }
    }

    impl Piecewise for Ramp {
        fn next_breakpoint(&self, _: f64) -> Option<f64> {
            None
        }
        fn enter_piece(&self, _: f64) {}
        fn input(&self, _: f64) -> f64 {
            0.0
        }
    }

    /// The first accepted rising crossing of `g` (terminal) on [0, 1], taken
    /// in one step, and the steps taken.
    fn located(g: fn(f64) -> f64, check_inside: bool, accept_above: f64) -> (Option<f64>, usize) {
        let events = [Event {
            g: Box::new(move |_, y, _| g(y[0])),
            direction: Direction::Rising,
            terminal: true,
            accept: Some(Box::new(move |_, y| y[0] > accept_above)),
            check_inside,
        }];
        let opts = RadauOptions {
            rtol: 1e-6,
            atol: vec![1e-8],
            h_initial: Some(1.0),
            ..Default::default()
        };
        let mut found = None;
        let run = run_events(
            &Ramp,
            &[0.0],
            1.0,
            opts,
            LoopPlan::new(&events, &[], &RunContext::default()),
            |_, t, _| found = Some(t),
        )
        .unwrap_or_else(|_| panic!("the run failed"));
        (found, run.stats.steps)
    }

    /// A dip of `g` below zero inside the one step (from 0.45 to 0.55),
    /// which its ends do not show, is found only with the interior checks.
    /// With rising crossings at 0.1, 0.5 and 0.9 (`-cos(5 pi y)`, falling
    /// ones between), the ends cross too: the first is taken, and where the
    /// condition rejects it, a later part's.
    #[test]
    fn crossings_inside_one_step_are_found_in_order() {
        let dip = |y: f64| (y - 0.5) * (y - 0.5) - 0.0025;
        assert_eq!(located(dip, false, 0.0), (None, 1));
        let (t, _) = located(dip, true, 0.0);
        assert!(t.is_some_and(|t| (t - 0.55).abs() < 1e-9), "{t:?}");
        let waves = |y: f64| -(5.0 * std::f64::consts::PI * y).cos();
        let (t, _) = located(waves, true, 0.0);
        assert!(t.is_some_and(|t| (t - 0.1).abs() < 1e-9), "{t:?}");
        let (t, _) = located(waves, true, 0.6);
        assert!(t.is_some_and(|t| (t - 0.9).abs() < 1e-9), "{t:?}");
    }
}
