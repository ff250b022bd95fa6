//! User input: the keys shared by the TOML configuration, the CLI flags and
//! the Python keyword arguments, and their validation into a
//! [`SimulationPlan`]. Every error names the key, the value and what is
//! allowed.

use crate::error::ConfigError;
use crate::model::muscle::{BaseMuscle, Fibre, MuscleSpec, BASE_MUSCLE};
use serde::{Deserialize, Serialize};

/// Default relative tolerance: the peak strain rate is then accurate to
/// better than 1e-6 relative across the study grid (see the README's
/// convergence table).
pub const DEFAULT_RTOL: f64 = 1e-8;
/// Default absolute tolerance, dimensionless: multiplied by `L0` for
/// positions and by `L0 |epsdot0|` for velocities.
pub const DEFAULT_ATOL: f64 = 1e-10;
/// Default strain at which a contraction stops (MODEL.md 6, simulation I).
pub const DEFAULT_STRAIN_LIMIT: f64 = -0.5;
/// Default time limit in units of `1 / |epsdot0|`.
pub const DEFAULT_TIME_LIMIT_UNITS: f64 = 100.0;

/// Which experiment to run.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum ProtocolKind {
    /// Simulation I: isotonic contraction from optimal length.
    Isotonic,
    /// Simulation II: from a uniform prestretch, at rest.
    Prestretch,
}

impl std::str::FromStr for ProtocolKind {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        match s {
            "isotonic" | "I" => Ok(Self::Isotonic),
            "prestretch" | "II" => Ok(Self::Prestretch),
            other => Err(ConfigError::new(
                "protocol",
                format!("{other:?}"),
                "\"isotonic\" or \"prestretch\"",
            )),
        }
    }
}

impl std::fmt::Display for ProtocolKind {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Self::Isotonic => "isotonic",
            Self::Prestretch => "prestretch",
        })
    }
}

/// The initial strain of simulation II.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(untagged)]
pub enum PrestretchSetting {
    /// A fixed strain.
    Fixed(f64),
    /// `"auto"`: root-found so the velocity peak is at `L = L0`.
    Word(PrestretchWord),
}

/// The word form of [`PrestretchSetting`].
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum PrestretchWord {
    /// Find the prestretch automatically.
    Auto,
}

impl std::str::FromStr for PrestretchSetting {
    type Err = ConfigError;
    fn from_str(s: &str) -> Result<Self, ConfigError> {
        if s == "auto" {
            return Ok(Self::Word(PrestretchWord::Auto));
        }
        s.parse::<f64>().map(Self::Fixed).map_err(|_| {
            ConfigError::new(
                "prestretch",
                format!("{s:?}"),
                "\"auto\" or a strain in (0, 0.5], e.g. 0.1",
            )
        })
    }
}

/// Every setting of one simulation, all optional so that a file and flags
/// can be merged (flags win). Keys are the CLI flag names.
#[derive(Debug, Clone, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, rename_all = "kebab-case")]
pub struct SimulationConfig {
    /// `slow` or `fast` (default `fast`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub fibre: Option<String>,
    /// Custom maximum unloaded strain rate, s^-1 (< 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub epsdot0: Option<f64>,
    /// Custom force-velocity curvature (> 0).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub curvature: Option<f64>,
    /// Activation in (0, 1] (default 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub activation: Option<f64>,
    /// Linear scale factor of the base muscle (default 1).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub scale: Option<f64>,
    /// Target muscle mass, kg (instead of `scale`).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub mass: Option<f64>,
    /// Base optimal length, m (default 0.034).
    #[serde(skip_serializing_if = "Option::is_none", alias = "optimal_length")]
    pub optimal_length: Option<f64>,
    /// Base cross-sectional area, m^2 (default 29e-6).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub area: Option<f64>,
    /// Density, kg m^-3 (default 1060).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub density: Option<f64>,
    /// Maximum isometric stress, Pa (default 200e3).
    #[serde(skip_serializing_if = "Option::is_none", alias = "max_stress")]
    pub max_stress: Option<f64>,
    /// Number of point masses N >= 2 (default 16).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub masses: Option<usize>,
    /// External force as a fraction of F0 (default 0.01).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub load: Option<f64>,
    /// Relative tolerance.
    #[serde(skip_serializing_if = "Option::is_none")]
    pub rtol: Option<f64>,
    /// Absolute tolerance (dimensionless; see [`DEFAULT_ATOL`]).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub atol: Option<f64>,
    /// Integrate to exactly this time, s, instead of the stop rules.
    #[serde(skip_serializing_if = "Option::is_none", alias = "t_end")]
    pub t_end: Option<f64>,
    /// Give up after this time, s (default 100 / |epsdot0|).
    #[serde(skip_serializing_if = "Option::is_none", alias = "time_limit")]
    pub time_limit: Option<f64>,
    /// Stop when a segment strain falls to this value (default -0.5).
    #[serde(skip_serializing_if = "Option::is_none", alias = "strain_limit")]
    pub strain_limit: Option<f64>,
    /// `isotonic` (simulation I, default) or `prestretch` (simulation II).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub protocol: Option<ProtocolKind>,
    /// `"auto"` or a strain in (0, 0.5] (simulation II only).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub prestretch: Option<PrestretchSetting>,
    /// Maximum number of solver steps (default 1000000).
    #[serde(skip_serializing_if = "Option::is_none", alias = "max_steps")]
    pub max_steps: Option<usize>,
    /// Integrate the work of the segments and the load (default true; the
    /// time series always do).
    #[serde(skip_serializing_if = "Option::is_none")]
    pub energy: Option<bool>,
}

/// Solver settings after validation.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct SolverSettings {
    /// Relative tolerance.
    pub rtol: f64,
    /// Dimensionless absolute tolerance.
    pub atol: f64,
    /// Step limit.
    pub max_steps: usize,
}

/// When a contraction ends.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct StopRules {
    /// Integrate to exactly this time (the peak is then the extremum over
    /// `[0, t_end]`).
    pub t_end: Option<f64>,
    /// Time limit, s.
    pub time_limit: f64,
    /// Strain at which to stop.
    pub strain_limit: f64,
}

/// A fully validated simulation request.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SimulationPlan {
    /// The muscle.
    pub muscle: MuscleSpec,
    /// The solver.
    pub solver: SolverSettings,
    /// Stop rules.
    pub stop: StopRules,
    /// Which simulation.
    pub protocol: ProtocolKind,
    /// Prestretch for simulation II (`None` = auto).
    pub prestretch: Option<f64>,
    /// Integrate the energy terms (work of segments and load).
    pub energy: bool,
}

impl SimulationConfig {
    /// Parses TOML text; errors carry line and column.
    pub fn from_toml_str(text: &str) -> Result<Self, ConfigError> {
        toml::from_str(text).map_err(|e| {
            let detail = e.to_string();
            ConfigError::new(
                "config",
                detail.trim().replace('\n', " | "),
                "the keys listed by `massmuscle simulate --help`, with values of the right type",
            )
        })
    }

    /// Reads a TOML file.
    pub fn from_toml_file(path: &std::path::Path) -> Result<Self, crate::Error> {
        let text = std::fs::read_to_string(path).map_err(|e| crate::Error::io(path, e))?;
        Self::from_toml_str(&text).map_err(|mut e| {
            e.value = format!("{}: {}", path.display(), e.value);
            e.into()
        })
    }

    /// `self` with every key that `over` sets replaced by `over`'s value.
    pub fn merged_with(self, over: &SimulationConfig) -> SimulationConfig {
        macro_rules! pick {
            ($($f:ident),*) => { SimulationConfig { $($f: over.$f.clone().or(self.$f),)* } };
        }
        pick!(
            fibre,
            epsdot0,
            curvature,
            activation,
            scale,
            mass,
            optimal_length,
            area,
            density,
            max_stress,
            masses,
            load,
            rtol,
            atol,
            t_end,
            time_limit,
            strain_limit,
            protocol,
            prestretch,
            max_steps,
            energy
        )
    }

    /// Validates everything and resolves the scaling.
    pub fn resolve(&self) -> Result<SimulationPlan, ConfigError> {
        let mut fibre = Fibre::by_name(self.fibre.as_deref().unwrap_or("fast"))?;
        if self.epsdot0.is_some() || self.curvature.is_some() {
            fibre = Fibre::custom(
                self.epsdot0.unwrap_or(fibre.epsdot0),
                self.curvature.unwrap_or(fibre.curvature),
            )?;
        }
        let base = BaseMuscle {
            optimal_length: self.optimal_length.unwrap_or(BASE_MUSCLE.optimal_length),
            area: self.area.unwrap_or(BASE_MUSCLE.area),
            density: self.density.unwrap_or(BASE_MUSCLE.density),
            max_stress: self.max_stress.unwrap_or(BASE_MUSCLE.max_stress),
        };
        let scale = match (self.scale, self.mass) {
            (Some(_), Some(m)) => {
                return Err(ConfigError::new(
                    "mass",
                    m,
                    "either `scale` or `mass`, not both",
                ));
            }
            (_, Some(m)) => MuscleSpec::scale_for_mass(&base, m)?,
            (s, None) => s.unwrap_or(1.0),
        };
        let muscle = MuscleSpec::new(
            base,
            scale,
            self.masses.unwrap_or(16),
            self.activation.unwrap_or(1.0),
            fibre,
            self.load.unwrap_or(0.01),
        )?;
        let rtol = self.rtol.unwrap_or(DEFAULT_RTOL);
        if !(rtol.is_finite() && (1e-13..=1e-2).contains(&rtol)) {
            return Err(ConfigError::new("rtol", rtol, "1e-13 <= rtol <= 1e-2"));
        }
        let atol = self.atol.unwrap_or(DEFAULT_ATOL);
        if !(atol.is_finite() && (1e-16..=1e-2).contains(&atol)) {
            return Err(ConfigError::new(
                "atol",
                atol,
                "1e-16 <= atol <= 1e-2 (dimensionless: scaled by L0 and L0 |epsdot0|)",
            ));
        }
        let max_steps = self.max_steps.unwrap_or(1_000_000);
        if max_steps == 0 {
            return Err(ConfigError::new("max-steps", max_steps, "an integer >= 1"));
        }
        if let Some(t) = self.t_end {
            if !(t.is_finite() && t > 0.0) {
                return Err(ConfigError::new("t-end", t, "a finite time > 0 in seconds"));
            }
        }
        let time_limit = self
            .time_limit
            .unwrap_or(DEFAULT_TIME_LIMIT_UNITS / muscle.fibre.epsdot0.abs());
        if !(time_limit.is_finite() && time_limit > 0.0) {
            return Err(ConfigError::new(
                "time-limit",
                time_limit,
                "a finite time > 0 in seconds",
            ));
        }
        let strain_limit = self.strain_limit.unwrap_or(DEFAULT_STRAIN_LIMIT);
        if !(strain_limit.is_finite() && strain_limit > -1.0 && strain_limit < 0.0) {
            return Err(ConfigError::new(
                "strain-limit",
                strain_limit,
                "-1 < strain-limit < 0",
            ));
        }
        let protocol = self.protocol.unwrap_or(ProtocolKind::Isotonic);
        let prestretch = match (protocol, self.prestretch) {
            (ProtocolKind::Isotonic, None) => None,
            (ProtocolKind::Isotonic, Some(p)) => {
                return Err(ConfigError::new(
                    "prestretch",
                    format_prestretch(p),
                    "only with protocol = \"prestretch\"",
                ));
            }
            (
                ProtocolKind::Prestretch,
                None | Some(PrestretchSetting::Word(PrestretchWord::Auto)),
            ) => None,
            (ProtocolKind::Prestretch, Some(PrestretchSetting::Fixed(e))) => {
                if !(e.is_finite() && e > 0.0 && e <= 0.5) {
                    return Err(ConfigError::new(
                        "prestretch",
                        e,
                        "\"auto\" or a strain in (0, 0.5]",
                    ));
                }
                Some(e)
            }
        };
        Ok(SimulationPlan {
            muscle,
            solver: SolverSettings {
                rtol,
                atol,
                max_steps,
            },
            stop: StopRules {
                t_end: self.t_end,
                time_limit,
                strain_limit,
            },
            protocol,
            prestretch,
            energy: self.energy.unwrap_or(true),
        })
    }
}

fn format_prestretch(p: PrestretchSetting) -> String {
    match p {
        PrestretchSetting::Fixed(e) => e.to_string(),
        PrestretchSetting::Word(_) => "\"auto\"".into(),
    }
}

impl SimulationPlan {
    /// The configuration that reproduces this plan, every key explicit.
    pub fn to_config(&self) -> SimulationConfig {
        let m = &self.muscle;
        let custom = m.fibre.name == "custom";
        SimulationConfig {
            fibre: (!custom).then(|| m.fibre.name.clone()),
            epsdot0: custom.then_some(m.fibre.epsdot0),
            curvature: custom.then_some(m.fibre.curvature),
            activation: Some(m.activation),
            scale: Some(m.scale),
            mass: None,
            optimal_length: Some(m.optimal_length / m.scale),
            area: Some(m.area / (m.scale * m.scale)),
            density: Some(m.density),
            max_stress: Some(m.max_stress),
            masses: Some(m.masses),
            load: Some(m.load),
            rtol: Some(self.solver.rtol),
            atol: Some(self.solver.atol),
            t_end: self.stop.t_end,
            time_limit: Some(self.stop.time_limit),
            strain_limit: Some(self.stop.strain_limit),
            protocol: Some(self.protocol),
            prestretch: match self.protocol {
                ProtocolKind::Isotonic => None,
                ProtocolKind::Prestretch => Some(self.prestretch.map_or(
                    PrestretchSetting::Word(PrestretchWord::Auto),
                    PrestretchSetting::Fixed,
                )),
            },
            max_steps: Some(self.solver.max_steps),
            energy: Some(self.energy),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_resolve_to_the_figure_s1_muscle_family() {
        let plan = SimulationConfig::default().resolve().unwrap();
        assert_eq!(plan.muscle.masses, 16);
        assert_eq!(plan.muscle.fibre.name, "fast");
        assert_eq!(plan.muscle.load, 0.01);
        assert_eq!(plan.protocol, ProtocolKind::Isotonic);
        assert!((plan.stop.time_limit - 10.0).abs() < 1e-12);
    }

    #[test]
    fn toml_round_trip_of_a_resolved_plan() {
        let cfg = SimulationConfig::from_toml_str(
            "fibre = \"slow\"\nactivation = 0.2\nmass = 2.0\nprotocol = \"prestretch\"\nprestretch = 0.1\nt-end = 0.5\n",
        )
        .unwrap();
        let plan = cfg.resolve().unwrap();
        assert!((plan.muscle.mass() - 2.0).abs() < 1e-12);
        let text = toml::to_string(&plan.to_config()).unwrap();
        let again = SimulationConfig::from_toml_str(&text)
            .unwrap()
            .resolve()
            .unwrap();
        assert_eq!(plan, again);
    }

    #[test]
    fn unknown_keys_and_syntax_errors_are_reported_with_position() {
        let err = SimulationConfig::from_toml_str("activation = 0.5\nspeed = 3\n").unwrap_err();
        assert!(
            err.value.contains("speed") && err.value.contains("line 2"),
            "{err}"
        );
        let err = SimulationConfig::from_toml_str("activation = = 0.5\n").unwrap_err();
        assert!(err.value.contains("line 1"), "{err}");
        let err = SimulationConfig::from_toml_str("masses = 3.5\n").unwrap_err();
        assert!(err.value.contains("line 1"), "{err}");
    }

    #[test]
    fn every_range_is_checked() {
        let cases: Vec<(SimulationConfig, &str)> = vec![
            (
                SimulationConfig {
                    masses: Some(1),
                    ..Default::default()
                },
                "masses",
            ),
            (
                SimulationConfig {
                    activation: Some(0.0),
                    ..Default::default()
                },
                "activation",
            ),
            (
                SimulationConfig {
                    activation: Some(1.01),
                    ..Default::default()
                },
                "activation",
            ),
            (
                SimulationConfig {
                    scale: Some(0.0),
                    ..Default::default()
                },
                "scale",
            ),
            (
                SimulationConfig {
                    mass: Some(-1.0),
                    ..Default::default()
                },
                "mass",
            ),
            (
                SimulationConfig {
                    scale: Some(2.0),
                    mass: Some(1.0),
                    ..Default::default()
                },
                "mass",
            ),
            (
                SimulationConfig {
                    load: Some(-0.1),
                    ..Default::default()
                },
                "load",
            ),
            (
                SimulationConfig {
                    rtol: Some(0.5),
                    ..Default::default()
                },
                "rtol",
            ),
            (
                SimulationConfig {
                    rtol: Some(0.0),
                    ..Default::default()
                },
                "rtol",
            ),
            (
                SimulationConfig {
                    atol: Some(f64::INFINITY),
                    ..Default::default()
                },
                "atol",
            ),
            (
                SimulationConfig {
                    epsdot0: Some(3.0),
                    ..Default::default()
                },
                "epsdot0",
            ),
            (
                SimulationConfig {
                    epsdot0: Some(f64::NAN),
                    ..Default::default()
                },
                "epsdot0",
            ),
            (
                SimulationConfig {
                    curvature: Some(-0.1),
                    ..Default::default()
                },
                "curvature",
            ),
            (
                SimulationConfig {
                    fibre: Some("medium".into()),
                    ..Default::default()
                },
                "fibre",
            ),
            (
                SimulationConfig {
                    t_end: Some(0.0),
                    ..Default::default()
                },
                "t-end",
            ),
            (
                SimulationConfig {
                    strain_limit: Some(-1.0),
                    ..Default::default()
                },
                "strain-limit",
            ),
            (
                SimulationConfig {
                    protocol: Some(ProtocolKind::Prestretch),
                    prestretch: Some(PrestretchSetting::Fixed(0.7)),
                    ..Default::default()
                },
                "prestretch",
            ),
            (
                SimulationConfig {
                    prestretch: Some(PrestretchSetting::Fixed(0.1)),
                    ..Default::default()
                },
                "prestretch",
            ),
        ];
        for (cfg, field) in cases {
            let err = cfg.resolve().unwrap_err();
            assert_eq!(err.field, field, "{err}");
            assert!(err.to_string().contains("allowed"), "{err}");
        }
    }

    #[test]
    fn flags_override_the_file() {
        let file = SimulationConfig {
            activation: Some(0.3),
            masses: Some(8),
            ..Default::default()
        };
        let flags = SimulationConfig {
            activation: Some(0.9),
            ..Default::default()
        };
        let merged = file.merged_with(&flags);
        assert_eq!(merged.activation, Some(0.9));
        assert_eq!(merged.masses, Some(8));
    }
}
