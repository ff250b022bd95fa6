//! The protocols (docs/model.md 6 and 11): each one module that resolves
//! its own keys, builds its end condition and metrics, declares its events
//! once ([`Protocol::events`]: its run and the sensitivities use the same
//! list) and its table columns through its [`MetricKind`]:
//!
//! | protocol | module | metrics |
//! |---|---|---|
//! | `isotonic` (simulation I) | [`isotonic`] | [`ShorteningMetrics`] |
//! | `prestretch` (simulation II) | [`prestretch`] | [`ShorteningMetrics`] |
//! | `isometric` | [`isometric`] | [`IsometricMetrics`] |
//! | `sinusoid` (work loops) | [`sinusoid`] | [`WorkLoopMetrics`] |
//! | `ramp` | [`ramp`] | [`LengthControlMetrics`] |
//! | `strain-table` | [`strain_table`] | [`LengthControlMetrics`] |
//!
//! A protocol is a type implementing [`Protocol`]. Registering one for the
//! `protocol` key takes its name in `config::ProtocolKind`'s list and one
//! arm in [`behaviour`] (a `match` without a catch-all, so the compiler
//! asks for it). A protocol outside the registry (a library user's own)
//! runs through [`simulate_protocol`].

pub mod continuum;
pub mod contraction;
pub mod events;
pub mod isometric;
pub mod isotonic;
pub mod length;
pub mod massless;
pub mod metrics;
pub mod notes;
pub mod prestretch;
pub mod ramp;
pub mod sensitivity;
pub mod sinusoid;
pub mod strain_table;

pub use crate::solve::{RunContext, Trajectory};
pub use contraction::{Contraction, EnergyBalance, Peak, StopReason};
pub use events::EventSpec;
pub use metrics::{
    Energetics, IsometricMetrics, LengthControlMetrics, MetricKind, Metrics, ShorteningMetrics,
    Status, WorkLoopMetrics,
};
pub use sensitivity::{
    sensitivities, MetricSensitivity, Param, Sensitivities, SensitivityOptions, SeriesSensitivity,
};

use crate::config::{ProtocolKind, SimulationConfig, SimulationPlan};
use crate::error::{ConfigError, Error, SimulationError};
use crate::model::Chain;
use crate::solve::SolverStats;

/// One experiment: how it reads its keys, runs, and reports.
///
/// The shared keys (the muscle, its laws and drive, the solver, the stop
/// rules, the tendon) are resolved before [`Protocol::resolve`] sees the
/// plan; a protocol adds its own part (its path, prestretch, `t-end`).
pub trait Protocol: Sync {
    /// Its name: the `protocol` key's value for a registered protocol.
    fn name(&self) -> &'static str;

    /// The keys only some protocols read, this one among them. A key that
    /// a registered protocol lists here is refused, naming the protocols
    /// that read it, when the chosen protocol does not list it too.
    fn own_keys(&self) -> &'static [&'static str] {
        &[]
    }

    /// The label of its rows in a study table's `simulation` column.
    fn table_label(&self) -> &'static str {
        self.name()
    }

    /// The kind of its metrics, which declares its table columns and
    /// units ([`MetricKind::columns`]); known before it runs, so a failed
    /// sweep point still has its columns.
    fn metric_kind(&self) -> MetricKind;

    /// Validates its own keys of `config` into `plan`.
    fn resolve(
        &self,
        config: &SimulationConfig,
        plan: &mut SimulationPlan,
    ) -> Result<(), ConfigError>;

    /// Writes its keys of `plan` into `config`, the reverse of
    /// [`Protocol::resolve`] (for the `config.toml` that reproduces a run).
    fn write_keys(&self, plan: &SimulationPlan, config: &mut SimulationConfig) {
        let _ = (plan, config);
    }

    /// The events its run watches, declared once ([`EventSpec`]): its run
    /// builds the event loop's events from the same list, and the
    /// sensitivities ([`sensitivity`]) evaluate the same functions on the
    /// perturbed chains to move each located event. The registered
    /// protocols return their run's list ([`contraction::events`],
    /// [`length::events`]). The default is no events: a protocol whose run
    /// watches none, or one outside the registry (the sensitivities run
    /// registered protocols only), need not say anything.
    fn events(&self, plan: &SimulationPlan) -> Vec<EventSpec> {
        let _ = plan;
        Vec::new()
    }

    /// Runs `plan` under `ctx`.
    fn run(&self, plan: &SimulationPlan, ctx: &RunContext) -> Result<Outcome, SimulationError>;
}

/// The registered protocol behind `kind`.
pub fn behaviour(kind: ProtocolKind) -> &'static dyn Protocol {
    match kind {
        ProtocolKind::Isotonic => &isotonic::Isotonic,
        ProtocolKind::Prestretch => &prestretch::Prestretch,
        ProtocolKind::Isometric => &isometric::Isometric,
        ProtocolKind::Sinusoid => &sinusoid::Sinusoid,
        ProtocolKind::Ramp => &ramp::Ramp,
        ProtocolKind::StrainTable => &strain_table::StrainTable,
    }
}

/// Refuses a key that some registered protocol owns and `protocol` does
/// not read, naming the protocols that do.
fn refuse_foreign_keys(
    config: &SimulationConfig,
    protocol: &dyn Protocol,
) -> Result<(), ConfigError> {
    for &kind in ProtocolKind::ALL {
        for &key in behaviour(kind).own_keys() {
            if !config.is_set(key) || protocol.own_keys().contains(&key) {
                continue;
            }
            let owners: Vec<String> = ProtocolKind::ALL
                .iter()
                .filter(|k| behaviour(**k).own_keys().contains(&key))
                .map(|k| format!("\"{k}\""))
                .collect();
            let owners = match owners.split_last() {
                Some((last, rest)) if !rest.is_empty() => {
                    format!("{} or {last}", rest.join(", "))
                }
                _ => owners.concat(),
            };
            return Err(ConfigError::new(
                key,
                format!("given with protocol = \"{}\"", protocol.name()),
                format!("only with protocol = {owners}"),
            ));
        }
    }
    Ok(())
}

/// `config` resolved for `protocol`: the shared keys, then the refusal of
/// other protocols' keys, then the protocol's own.
fn resolve_for(
    config: &SimulationConfig,
    protocol: &dyn Protocol,
) -> Result<SimulationPlan, ConfigError> {
    let mut plan = config.resolve_shared()?;
    refuse_foreign_keys(config, protocol)?;
    protocol.resolve(config, &mut plan)?;
    Ok(plan)
}

impl SimulationConfig {
    /// Validates everything and resolves the scaling: the shared keys
    /// (`SimulationConfig::resolve_shared`) and the chosen protocol's.
    pub fn resolve(&self) -> Result<SimulationPlan, ConfigError> {
        let kind = self.protocol.unwrap_or(ProtocolKind::Isotonic);
        resolve_for(self, behaviour(kind))
    }
}

impl SimulationPlan {
    /// The configuration that reproduces this plan, every key explicit.
    pub fn to_config(&self) -> SimulationConfig {
        let mut config = self.shared_config();
        behaviour(self.protocol).write_keys(self, &mut config);
        config
    }
}

/// The result of one simulation, as reported in `summary.json`.
#[derive(Debug, Clone)]
pub struct Outcome {
    /// The validated input.
    pub plan: SimulationPlan,
    /// What the protocol measured.
    pub metrics: Metrics,
    /// Work, metabolic energy and efficiency (`None` when not integrated).
    pub energetics: Option<Energetics>,
    /// Why the (last) integration ended.
    pub stop_reason: StopReason,
    /// Final time of the (last) integration, s.
    pub t_final: f64,
    /// Final state of the (last) integration, `[x2, v2, ..., xN, vN]`
    /// (m, m/s), then the activation if it is a state.
    pub y_final: Vec<f64>,
    /// Energy accounting of the (last) integration (`None` if switched off).
    pub energy: Option<EnergyBalance>,
    /// Solver counters, summed over every integration the protocol ran.
    pub stats: SolverStats,
    /// Integrations run (more than one for an automatic prestretch, whose
    /// count and `stats` include the short run that proves `r(0) < 0` and
    /// the scan's sign runs at rtol 1e-5; see `protocol::prestretch`).
    pub integrations: usize,
    /// The solution of the reported integration, if asked for.
    pub trajectory: Option<Trajectory>,
    /// With `masses = "auto"`: every metric's continuum limit (the rest of
    /// the outcome is the finest N's).
    pub continuum: Option<continuum::Continuum>,
}

impl Outcome {
    /// How to read the metrics.
    pub fn status(&self) -> Status {
        self.metrics.status()
    }

    /// What a reader must know beside the status (see [`notes`]).
    pub fn notes(&self) -> Vec<String> {
        notes::status_notes(self)
    }

    /// The free-contraction metrics (simulations I and II), if these are they.
    pub fn shortening(&self) -> Option<&ShorteningMetrics> {
        self.metrics.shortening()
    }

    /// The outcome of a free contraction `c` of `plan`'s muscle, started
    /// from uniform strain `prestretch` (`None`: from `L0`), with its
    /// shortening metrics.
    pub fn from_contraction(
        plan: &SimulationPlan,
        c: Contraction,
        prestretch: Option<f64>,
    ) -> Self {
        let l0 = plan.muscle.optimal_length;
        let rate = c.peak.velocity / l0;
        let status = if c.peak.velocity >= 0.0 {
            Status::NoShortening
        } else if c.peak.interior {
            Status::Ok
        } else {
            Status::PeakNotInterior
        };
        let massless = plan.muscle.massless_strain_rate(prestretch.unwrap_or(0.0));
        Outcome {
            plan: plan.clone(),
            metrics: Metrics::Shortening(ShorteningMetrics {
                status,
                max_strain_rate: rate,
                max_strain_rate_ratio: rate / plan.muscle.fibre.epsdot0,
                t_peak: c.peak.t,
                length_at_peak: c.peak.length / l0,
                prestretch,
                prestretch_residual: prestretch.map(|_| c.peak.length / l0 - 1.0),
                massless_strain_rate: massless,
                massless_ratio: massless.map(|r| rate / r),
            }),
            energetics: c.energetics,
            stop_reason: c.stop_reason,
            t_final: c.t_final,
            y_final: c.y_final,
            energy: c.energy,
            stats: c.stats,
            integrations: 1,
            trajectory: c.trajectory,
            continuum: None,
        }
    }
}

/// The kind of metrics `protocol` produces.
pub fn metric_kind(protocol: ProtocolKind) -> MetricKind {
    behaviour(protocol).metric_kind()
}

/// Runs one contraction of `plan`'s muscle from rest at uniform `strain`.
pub fn contraction_from_strain(
    plan: &SimulationPlan,
    strain: f64,
    ctx: &RunContext,
) -> Result<Contraction, SimulationError> {
    contraction_above(plan, strain, ctx, None).map(contraction::Ended::without_floor)
}

/// [`contraction_from_strain`], ended early if the muscle shortens to
/// `length_floor` before its velocity peak
/// (see [`contraction::run_contraction_above`]).
fn contraction_above(
    plan: &SimulationPlan,
    strain: f64,
    ctx: &RunContext,
    length_floor: Option<f64>,
) -> Result<contraction::Ended, SimulationError> {
    let mut chain = Chain::new(&plan.muscle);
    // The time series carry the work columns, so recording needs them.
    chain.energy_accounting = plan.energy || ctx.record;
    let y0 = chain.uniform_state(strain);
    contraction::run_contraction_above(
        &chain,
        &y0,
        &plan.solver,
        &plan.stop,
        plan.muscle.fibre.epsdot0,
        ctx,
        length_floor,
    )
}

/// Runs `plan`. With `record`, the outcome carries the trajectory
/// ([`simulate_in`] with a [`RunContext`] that only records).
pub fn simulate(plan: &SimulationPlan, record: bool) -> Result<Outcome, SimulationError> {
    simulate_in(plan, &RunContext::recording(record))
}

/// Runs `plan` under `ctx`: its cancel flag, whether to record the
/// trajectory, and the requested sample times.
pub fn simulate_in(plan: &SimulationPlan, ctx: &RunContext) -> Result<Outcome, SimulationError> {
    if let Some(settings) = &plan.continuum {
        return continuum::run_continuum(plan, settings, ctx);
    }
    behaviour(plan.protocol).run(plan, ctx)
}

/// Resolves `config` for `protocol` and runs it: the way in for a protocol
/// outside the registry. The plan's `protocol` field keeps the value
/// `config` gives (the registered protocol its `config.toml` would name),
/// so the writers of registered protocols' files do not apply to it.
pub fn simulate_protocol(
    protocol: &dyn Protocol,
    config: &SimulationConfig,
    ctx: &RunContext,
) -> Result<Outcome, Error> {
    let plan = resolve_for(config, protocol)?;
    Ok(protocol.run(&plan, ctx)?)
}
