//! The isometric contraction (docs/model.md 11): the driven point held at
//! `e(t) = e0`, usually behind a series tendon and driven by an
//! excitation; the metrics are the end force's peak and its rise times
//! (a second pass, once the peak is known).

use super::length::{
    length_control_options, resolve_offset, resolve_run_end, run_length_control, set_path,
    write_shared_keys, ExtraPasses, LengthRun,
};
use super::metrics::{IsometricMetrics, MetricKind, Metrics};
use super::{length, EventSpec};
use super::{Outcome, Protocol, RunContext};
use crate::config::{LengthControl, SimulationConfig, SimulationPlan};
use crate::error::{ConfigError, SimulationError};
use crate::model::ends::StrainPath;
use crate::model::Chain;
use crate::solve::{run_events, Direction, Event, SolverStats};

/// The isometric contraction.
#[derive(Debug, Clone, Copy)]
pub struct Isometric;

impl Protocol for Isometric {
    fn name(&self) -> &'static str {
        "isometric"
    }

    fn own_keys(&self) -> &'static [&'static str] {
        &["strain-offset"]
    }

    fn metric_kind(&self) -> MetricKind {
        MetricKind::Isometric
    }

    fn resolve(
        &self,
        config: &SimulationConfig,
        plan: &mut SimulationPlan,
    ) -> Result<(), ConfigError> {
        let offset = resolve_offset(config, plan, self.name())?;
        let t_end = resolve_run_end(config, None, self.name())?;
        let path = StrainPath::Constant { offset };
        set_path(plan, LengthControl { path, cycles: None }, t_end);
        Ok(())
    }

    fn write_keys(&self, plan: &SimulationPlan, config: &mut SimulationConfig) {
        write_shared_keys(plan, config);
    }

    fn events(&self, _: &SimulationPlan) -> Vec<EventSpec> {
        length::events()
    }

    fn run(&self, plan: &SimulationPlan, ctx: &RunContext) -> Result<Outcome, SimulationError> {
        run_length_control(plan, ctx, &[], |run, extra| peak_and_rise(run, extra, ctx))
    }
}

/// The end force's peak, and the times it rises 50 % and 90 % of the way
/// there from its initial value (none if it never rose).
fn peak_and_rise(
    run: &LengthRun<'_>,
    extra: &mut ExtraPasses,
    ctx: &RunContext,
) -> Result<Metrics, SimulationError> {
    let (t_peak, peak) = run.max_force;
    let rise = peak - run.start_force;
    let (t50, t90) = if rise > 1e-12 * run.chain.f0 {
        let levels = [run.start_force + 0.5 * rise, run.start_force + 0.9 * rise];
        let found = rise_times(
            run.chain,
            run.y0,
            run.plan,
            run.t_end,
            &levels,
            &mut extra.stats,
            ctx,
        )?;
        extra.integrations += 1;
        (found[0], found[1])
    } else {
        (None, None)
    };
    Ok(Metrics::Isometric(IsometricMetrics {
        peak_end_force_n: peak,
        t_peak_end_force: t_peak,
        force_rise_time_50_s: t50,
        force_rise_time_90_s: t90,
    }))
}

/// The first times the end force rises through each of `levels` (a second
/// pass over the same run, stopping at the first crossing of the highest
/// level, which a continuous force reaches after every lower one: the rest
/// of the run, a third of the steps of a typical isometric contraction, is
/// not integrated again).
fn rise_times(
    chain: &Chain,
    y0: &[f64],
    plan: &SimulationPlan,
    t_end: f64,
    levels: &[f64],
    stats: &mut SolverStats,
    ctx: &RunContext,
) -> Result<Vec<Option<f64>>, SimulationError> {
    let highest = (0..levels.len()).max_by(|&a, &b| levels[a].total_cmp(&levels[b]));
    let events: Vec<Event<'_>> = levels
        .iter()
        .enumerate()
        .map(|(k, &level)| Event {
            g: Box::new(move |t, y, _| chain.end_force(t, y) - level),
            direction: Direction::Rising,
            terminal: Some(k) == highest,
            accept: None,
            check_inside: false,
        })
        .collect();
    let mut found: Vec<Option<f64>> = vec![None; levels.len()];
    // A level the force starts at is reached at t = 0.
    chain.enter_piece(0.0);
    let f_start = chain.end_force(0.0, y0);
    for (k, level) in levels.iter().enumerate() {
        if f_start >= *level {
            found[k] = Some(0.0);
        }
    }
    if found.iter().all(Option::is_some) {
        return Ok(found);
    }
    let opts = length_control_options(chain, plan);
    let run = run_events(
        chain,
        y0,
        t_end,
        opts,
        crate::solve::LoopPlan::new(&events, &[], &ctx.without_recording()),
        |k, t, y| {
            if found[k].is_none() {
                found[k] = Some(polished_crossing(chain, t, y, levels[k]));
            }
        },
    )
    .map_err(|e| SimulationError::from_solver(e.error, None))?;
    stats.accumulate(&run.stats);
    Ok(found)
}

/// The crossing time of `level`, polished by one Newton step on the state
/// the loop landed on. The loop finds the crossing on the dense output
/// (the collocation polynomial, accurate to about the internal tolerance)
/// and then lands there with a step, whose end is as accurate as any step
/// end: `F_end` there misses the level by the dense output's error, and
/// `dF_end/dt` (analytic) turns that miss into a time correction (at
/// rtol 1e-9, N = 16: 1e-9 and 1.4e-10 relative from rtol 1e-12 for the
/// 50 % and 90 % times, against 1.2e-9 and 6.4e-9 unpolished).
fn polished_crossing(chain: &Chain, t: f64, y: &[f64], level: f64) -> f64 {
    let miss = chain.end_force(t, y) - level;
    match chain.end_force_rate(t, y) {
        Ok(rate) if rate > 0.0 => {
            let dt = miss / rate;
            // A Newton step far larger than the dense output's error would
            // mean a force that is not locally linear here: keep the root.
            if dt.is_finite() && dt.abs() <= 1e-3 * t.max(f64::MIN_POSITIVE) {
                t - dt
            } else {
                t
            }
        }
        _ => t,
    }
}
