//! The one list of simulation keys. Each key is written once, in
//! [`simulation_keys!`]: its TOML name, type, unit, default, allowed range,
//! group and doc. From that one definition come the [`SimulationConfig`]
//! struct, the table of [`KEYS`] (from which the CLI builds its flags and
//! `--help`, `massmuscle keys` prints the reference, and the Python package
//! checks its signature and stubs), the conversion of a TOML value into
//! each field ([`SimulationConfig::set`], shared by TOML files, CLI flags,
//! sweep specs and Python keyword arguments) and the merge of two
//! configurations.

use super::{PrestretchSetting, Profile, ProtocolKind};
use crate::error::ConfigError;
use serde::{Deserialize, Serialize};
use toml::{Table, Value};

/// The type of a key's value, as a user writes it.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KeyKind {
    /// A real number.
    Float,
    /// A whole number.
    Integer,
    /// `true` or `false`.
    Bool,
    /// One word of a fixed list.
    Choice(&'static [&'static str]),
    /// A file path.
    Path,
    /// A number or a word (the prestretch: a strain or `auto`).
    FloatOrWord(&'static str),
    /// A per-segment or per-mass profile: a number, a list, or a linear
    /// gradient `{ from = X, to = Y }`.
    Profile,
}

impl KeyKind {
    /// The Python type annotation of a value of this kind.
    pub fn python_type(&self) -> String {
        match self {
            KeyKind::Float => "float".into(),
            KeyKind::Integer => "int".into(),
            KeyKind::Bool => "bool".into(),
            KeyKind::Choice(words) => format!(
                "Literal[{}]",
                words.iter().map(|w| format!("{w:?}")).collect::<Vec<_>>().join(", ")
            ),
            KeyKind::Path => "Union[str, os.PathLike]".into(),
            KeyKind::FloatOrWord(word) => format!("Union[float, Literal[{word:?}]]"),
            KeyKind::Profile => "Union[float, Sequence[float], Mapping[str, float]]".into(),
        }
    }
}

/// One simulation key.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct KeySpec {
    /// The TOML key and CLI flag (kebab-case); Python uses it with `_`.
    pub name: &'static str,
    /// The type of its value.
    pub kind: KeyKind,
    /// SI unit (`1` for dimensionless).
    pub unit: &'static str,
    /// The default, in words.
    pub default: &'static str,
    /// The allowed values, in words (error messages quote it).
    pub range: &'static str,
    /// The group it is listed under in `--help`.
    pub group: &'static str,
    /// What it does.
    pub doc: &'static str,
}

impl KeySpec {
    /// The Python keyword (`t_end` for `t-end`).
    pub fn python_name(&self) -> String {
        self.name.replace('-', "_")
    }
}

/// The key called `name` (kebab- or snake-case).
pub fn key(name: &str) -> Option<&'static KeySpec> {
    let name = name.replace('_', "-");
    KEYS.iter().find(|k| k.name == name)
}

/// An error for key `name` holding `value`, quoting the key's range.
pub fn range_error(name: &str, value: impl std::fmt::Display) -> ConfigError {
    let range = key(name).map_or("see `massmuscle keys`", |k| k.range);
    ConfigError::new(name, value, range)
}

/// The closest key names to a mistyped one (for "did you mean").
fn suggestions(name: &str) -> Vec<&'static str> {
    let distance = |a: &str, b: &str| -> usize {
        let (a, b): (Vec<char>, Vec<char>) = (a.chars().collect(), b.chars().collect());
        let mut row: Vec<usize> = (0..=b.len()).collect();
        for i in 1..=a.len() {
            let mut prev = row[0];
            row[0] = i;
            for j in 1..=b.len() {
                let cur = row[j];
                row[j] = (row[j] + 1)
                    .min(row[j - 1] + 1)
                    .min(prev + usize::from(a[i - 1] != b[j - 1]));
                prev = cur;
            }
        }
        row[b.len()]
    };
    let mut near: Vec<(usize, &'static str)> = KEYS
        .iter()
        .map(|k| (distance(name, k.name), k.name))
        .filter(|(d, n)| *d <= 2 || n.contains(name) && name.len() >= 3)
        .collect();
    near.sort();
    near.into_iter().take(3).map(|(_, n)| n).collect()
}

/// The error for a key that is not in the list.
pub fn unknown_key(name: &str) -> ConfigError {
    let near = suggestions(name);
    let hint = if near.is_empty() {
        "a key listed by `massmuscle keys`".to_string()
    } else {
        format!("a key listed by `massmuscle keys` (did you mean {}?)", near.join(", "))
    };
    ConfigError::new("config", format!("unknown key `{name}`"), hint)
}

/// Converts a TOML value into the type of key `name`. Whole numbers are
/// accepted where reals are expected, and reals with no fractional part
/// where whole numbers are (numpy hands those over as floats).
fn convert<T: for<'de> Deserialize<'de>>(name: &str, value: Value) -> Result<T, ConfigError> {
    let kind = key(name).map(|k| k.kind);
    let value = match (kind, value) {
        (Some(KeyKind::Integer), Value::Float(x)) if x.fract() == 0.0 && x.abs() < 9e15 => {
            Value::Integer(x as i64)
        }
        (_, v) => v,
    };
    let shown = match &value {
        Value::String(s) => format!("{s:?}"),
        other => other.to_string(),
    };
    T::deserialize(value).map_err(|_| range_error(name, shown))
}

macro_rules! simulation_keys {
    ($(
        $(#[doc = $doc:literal])+
        $field:ident : $ty:ty {
            name: $name:literal,
            kind: $kind:expr,
            unit: $unit:literal,
            default: $default:literal,
            range: $range:literal,
            group: $group:literal $(,)?
        }
    ),+ $(,)?) => {
        /// Every setting of one simulation, all optional so that a file,
        /// flags and keyword arguments can be merged (flags win). Generated
        /// with [`KEYS`] from one list; see the module docs.
        #[derive(Debug, Clone, Default, PartialEq, Serialize)]
        pub struct SimulationConfig {
            $(
                $(#[doc = $doc])+
                #[serde(rename = $name, skip_serializing_if = "Option::is_none")]
                pub $field: Option<$ty>,
            )+
        }

        /// Every simulation key, in the order of `--help`.
        pub const KEYS: &[KeySpec] = &[
            $(KeySpec {
                name: $name,
                kind: $kind,
                unit: $unit,
                default: $default,
                range: $range,
                group: $group,
                doc: concat!($($doc),+),
            }),+
        ];

        impl SimulationConfig {
            /// Sets key `name` (kebab- or snake-case) from a TOML value;
            /// the error names the key, the value and what is allowed.
            pub fn set(&mut self, name: &str, value: Value) -> Result<(), ConfigError> {
                match name.replace('_', "-").as_str() {
                    $($name => self.$field = Some(convert($name, value)?),)+
                    _ => return Err(unknown_key(name)),
                }
                Ok(())
            }

            /// Unsets key `name`.
            pub fn unset(&mut self, name: &str) {
                match name.replace('_', "-").as_str() {
                    $($name => self.$field = None,)+
                    _ => {}
                }
            }

            /// Whether key `name` is set.
            pub fn is_set(&self, name: &str) -> bool {
                match name.replace('_', "-").as_str() {
                    $($name => self.$field.is_some(),)+
                    _ => false,
                }
            }

            /// `self` with every key that `over` sets replaced by `over`'s
            /// value. Of the exclusive pairs (`scale`/`mass`), the one
            /// `over` sets also clears the other.
            pub fn merged_with(mut self, over: &SimulationConfig) -> SimulationConfig {
                for (a, b) in EXCLUSIVE {
                    if over.is_set(a) {
                        self.unset(b);
                    }
                    if over.is_set(b) {
                        self.unset(a);
                    }
                }
                SimulationConfig { $($field: over.$field.clone().or(self.$field),)+ }
            }
        }
    };
}

/// Pairs of keys of which at most one may be given; a later source (flags
/// over a file) replaces the earlier one's choice.
pub const EXCLUSIVE: &[(&str, &str)] = &[("scale", "mass")];

impl SimulationConfig {
    /// A configuration from a table of keys (TOML, a sweep point, Python
    /// keyword arguments); every key is checked against the list.
    pub fn from_table(table: Table) -> Result<Self, ConfigError> {
        let mut config = SimulationConfig::default();
        for (name, value) in table {
            config.set(&name, value)?;
        }
        Ok(config)
    }

    /// The keys that are set, as a TOML table.
    pub fn to_table(&self) -> Table {
        match Value::try_from(self) {
            Ok(Value::Table(t)) => t,
            _ => Table::new(),
        }
    }
}

simulation_keys! {
    // ---- the muscle
    /// Fibre type preset (slow: epsdot0 -5 1/s, k 0.18; fast: -10 1/s, 0.29).
    fibre: super::FibrePreset {
        name: "fibre", kind: KeyKind::Choice(&["slow", "fast"]), unit: "-",
        default: "fast", range: "\"slow\" or \"fast\" (or give epsdot0 and curvature)", group: "Muscle",
    },
    /// Custom maximum unloaded strain rate; overrides the preset's.
    epsdot0: f64 {
        name: "epsdot0", kind: KeyKind::Float, unit: "1/s",
        default: "the preset's", range: "a finite negative strain rate in s^-1, e.g. -10", group: "Muscle",
    },
    /// Custom force-velocity curvature k; overrides the preset's.
    curvature: f64 {
        name: "curvature", kind: KeyKind::Float, unit: "1",
        default: "the preset's", range: "a finite number > 0, e.g. 0.29", group: "Muscle",
    },
    /// Activation q of every segment (the level of a constant excitation; the default excitation-max otherwise).
    activation: f64 {
        name: "activation", kind: KeyKind::Float, unit: "1",
        default: "1", range: "0 < activation <= 1", group: "Muscle",
    },
    /// Linear scale factor of the base muscle (1 = the rat plantaris, 1.05 g; 25 = 16.33 kg).
    scale: f64 {
        name: "scale", kind: KeyKind::Float, unit: "1",
        default: "1", range: "a finite number > 0 (not with mass)", group: "Muscle",
    },
    /// Muscle mass; solves for the scale factor (instead of scale).
    mass: f64 {
        name: "mass", kind: KeyKind::Float, unit: "kg",
        default: "from scale", range: "a finite mass > 0 in kg (not with scale)", group: "Muscle",
    },
    /// Optimal length L0 of the base muscle (before scaling).
    optimal_length: f64 {
        name: "optimal-length", kind: KeyKind::Float, unit: "m",
        default: "0.034", range: "a finite length > 0 in m", group: "Muscle",
    },
    /// Cross-sectional area of the base muscle (before scaling).
    area: f64 {
        name: "area", kind: KeyKind::Float, unit: "m^2",
        default: "29e-6", range: "a finite area > 0 in m^2", group: "Muscle",
    },
    /// Density of muscle tissue.
    density: f64 {
        name: "density", kind: KeyKind::Float, unit: "kg/m^3",
        default: "1060", range: "a finite density > 0 in kg/m^3", group: "Muscle",
    },
    /// Maximum isometric stress sigma0 (F0 = sigma0 A).
    max_stress: f64 {
        name: "max-stress", kind: KeyKind::Float, unit: "Pa",
        default: "200e3", range: "a finite stress > 0 in Pa", group: "Muscle",
    },
    /// Number of point masses N, the fixed one included.
    masses: usize {
        name: "masses", kind: KeyKind::Integer, unit: "1",
        default: "16", range: "an integer from 2 to 1000000 (the fixed mass counts)", group: "Muscle",
    },
    /// External force on the free end as a fraction of F0.
    load: f64 {
        name: "load", kind: KeyKind::Float, unit: "F0",
        default: "0.01", range: "a finite fraction of F0 >= 0, e.g. 0.01", group: "Muscle",
    },
    // ---- curve constants
    /// Skewness w of Otten's active force-length curve.
    skewness: f64 {
        name: "skewness", kind: KeyKind::Float, unit: "1",
        default: "0.6", range: "0 < skewness <= 10", group: "Curves",
    },
    /// Roundness r of Otten's active force-length curve.
    roundness: f64 {
        name: "roundness", kind: KeyKind::Float, unit: "1",
        default: "2.3", range: "1 < roundness <= 20", group: "Curves",
    },
    /// Width s of Otten's active force-length curve.
    width: f64 {
        name: "width", kind: KeyKind::Float, unit: "1",
        default: "0.3", range: "0 < width <= 10", group: "Curves",
    },
    /// Constant c1 of the passive curve Fp = exp(c1 + c2 (eps + 1)).
    passive_c1: f64 {
        name: "passive-c1", kind: KeyKind::Float, unit: "1",
        default: "-13.816", range: "-100 <= passive-c1 <= 10", group: "Curves",
    },
    /// Constant c2 of the passive curve Fp = exp(c1 + c2 (eps + 1)).
    passive_c2: f64 {
        name: "passive-c2", kind: KeyKind::Float, unit: "1",
        default: "9.210", range: "0 < passive-c2 <= 100", group: "Curves",
    },
    /// Plateau p of the lengthening branch Fv = p - g (1 + x) / (1 - c x / k), x = epsdot/epsdot0.
    eccentric_plateau: f64 {
        name: "eccentric-plateau", kind: KeyKind::Float, unit: "1",
        default: "1.5", range: "1 < eccentric-plateau <= 10, and eccentric-plateau - eccentric-gain = 1 (Fv continuous at rest)", group: "Curves",
    },
    /// Gain g of the lengthening branch of Fv.
    eccentric_gain: f64 {
        name: "eccentric-gain", kind: KeyKind::Float, unit: "1",
        default: "0.5", range: "0 < eccentric-gain <= 9, and eccentric-plateau - eccentric-gain = 1 (Fv continuous at rest)", group: "Curves",
    },
    /// Slope factor c of the lengthening branch of Fv.
    eccentric_slope: f64 {
        name: "eccentric-slope", kind: KeyKind::Float, unit: "1",
        default: "7.56", range: "0 < eccentric-slope <= 1000", group: "Curves",
    },
    /// Parallel damping d: each segment adds F0_n d epsdot / |epsdot0_n| to its force.
    damping: f64 {
        name: "damping", kind: KeyKind::Float, unit: "1",
        default: "0", range: "0 <= damping <= 1000", group: "Curves",
    },
    // ---- excitation and activation dynamics
    /// Excitation u(t): constant (no activation dynamics: q = activation), step, bursts or table.
    excitation: super::ExcitationKind {
        name: "excitation", kind: KeyKind::Choice(&["constant", "step", "bursts", "table"]), unit: "-",
        default: "constant", range: "\"constant\", \"step\", \"bursts\" or \"table\"", group: "Excitation",
    },
    /// Excitation level u_max of a step or a burst.
    excitation_max: f64 {
        name: "excitation-max", kind: KeyKind::Float, unit: "1",
        default: "activation", range: "0 <= excitation-max <= 1 (with excitation = step or bursts)", group: "Excitation",
    },
    /// Onset of the step or of the first burst.
    excitation_on: f64 {
        name: "excitation-on", kind: KeyKind::Float, unit: "s",
        default: "0", range: "a finite time >= 0 in s (with excitation = step or bursts)", group: "Excitation",
    },
    /// End of the step or of the bursts.
    excitation_off: f64 {
        name: "excitation-off", kind: KeyKind::Float, unit: "s",
        default: "never", range: "a finite time > excitation-on in s (with excitation = step or bursts)", group: "Excitation",
    },
    /// Bursts per second.
    burst_frequency: f64 {
        name: "burst-frequency", kind: KeyKind::Float, unit: "Hz",
        default: "none (required with bursts)", range: "0 < burst-frequency <= 1e4 Hz (with excitation = bursts)", group: "Excitation",
    },
    /// Fraction D of each burst period during which the excitation is on.
    duty: f64 {
        name: "duty", kind: KeyKind::Float, unit: "1",
        default: "0.5", range: "0 < duty < 1 (with excitation = bursts)", group: "Excitation",
    },
    /// CSV of the excitation: a header `time_s,excitation`, then rows; linear between rows, constant outside; relative paths are taken from the config file's folder.
    excitation_file: String {
        name: "excitation-file", kind: KeyKind::Path, unit: "-",
        default: "none (required with table)", range: "a readable CSV file of `time_s,excitation` rows, times strictly increasing, excitation in [0, 1] (with excitation = table)", group: "Excitation",
    },
    /// Activation time constant T_act (deactivation: T_act / activation-beta).
    activation_time: f64 {
        name: "activation-time", kind: KeyKind::Float, unit: "s",
        default: "0.02", range: "1e-6 <= activation-time <= 10 s (not with excitation = constant)", group: "Excitation",
    },
    /// Ratio beta of activation to deactivation rate in Zajac's dynamics.
    activation_beta: f64 {
        name: "activation-beta", kind: KeyKind::Float, unit: "1",
        default: "0.8", range: "0 < activation-beta <= 10 (not with excitation = constant)", group: "Excitation",
    },
    /// Activation a at t = 0.
    initial_activation: f64 {
        name: "initial-activation", kind: KeyKind::Float, unit: "1",
        default: "0", range: "0 <= initial-activation <= 1 (not with excitation = constant)", group: "Excitation",
    },
    // ---- heterogeneous muscles
    /// Activation weight w_n per segment (N - 1 values): segment n is activated by w_n q or w_n a(t).
    activation_weights: Profile {
        name: "activation-weights", kind: KeyKind::Profile, unit: "1",
        default: "1 everywhere", range: "a number, a list of N - 1 numbers, or { from = X, to = Y }, each in [0, 1]", group: "Heterogeneity",
    },
    /// Fast-fibre fraction phi_n per segment (N - 1 values): Fv = phi Fv_fast + (1 - phi) Fv_slow with the presets' constants.
    fast_fraction: Profile {
        name: "fast-fraction", kind: KeyKind::Profile, unit: "1",
        default: "none (one fibre type)", range: "a number, a list of N - 1 numbers, or { from = X, to = Y }, each in [0, 1] (not with fibre, epsdot0 or curvature)", group: "Heterogeneity",
    },
    /// Relative cross-section alpha_n per segment (N - 1 values): F0_n = sigma0 A alpha_n.
    area_profile: Profile {
        name: "area-profile", kind: KeyKind::Profile, unit: "1",
        default: "1 everywhere", range: "a number, a list of N - 1 numbers, or { from = X, to = Y }, each > 0 and <= 1e6", group: "Heterogeneity",
    },
    /// Relative mass mu_n per mass (N values, the fixed one first): mass n = M (1 + added-mass) mu_n / sum(mu).
    mass_profile: Profile {
        name: "mass-profile", kind: KeyKind::Profile, unit: "1",
        default: "1 everywhere", range: "a number, a list of N numbers, or { from = X, to = Y }, each > 0 and <= 1e6", group: "Heterogeneity",
    },
    /// Extra mass as a fraction of the muscle's own mass (0.85 = +85 %), spread like mass-profile.
    added_mass: f64 {
        name: "added-mass", kind: KeyKind::Float, unit: "M",
        default: "0", range: "0 <= added-mass <= 1000", group: "Heterogeneity",
    },
    // ---- protocol and stop rules
    /// Protocol: isotonic (simulation I, from optimal length) or prestretch (simulation II).
    protocol: ProtocolKind {
        name: "protocol", kind: KeyKind::Choice(&["isotonic", "prestretch"]), unit: "-",
        default: "isotonic", range: "\"isotonic\" or \"prestretch\"", group: "Protocol",
    },
    /// Initial strain of simulation II: "auto" (the peak falls at L0) or a strain.
    prestretch: PrestretchSetting {
        name: "prestretch", kind: KeyKind::FloatOrWord("auto"), unit: "1",
        default: "auto", range: "\"auto\" or a strain in (0, 0.5] (only with protocol = \"prestretch\")", group: "Protocol",
    },
    /// Integrate to exactly this time instead of the stop rules; the peak is then the extremum over [0, t-end].
    t_end: f64 {
        name: "t-end", kind: KeyKind::Float, unit: "s",
        default: "stop rules", range: "a finite time > 0 in seconds", group: "Protocol",
    },
    /// Give up at this time.
    time_limit: f64 {
        name: "time-limit", kind: KeyKind::Float, unit: "s",
        default: "100 / |epsdot0|", range: "a finite time > 0 in seconds", group: "Protocol",
    },
    /// Stop when any segment strain falls to this value.
    strain_limit: f64 {
        name: "strain-limit", kind: KeyKind::Float, unit: "1",
        default: "-0.5", range: "-1 < strain-limit < 0", group: "Protocol",
    },
    // ---- solver
    /// Relative tolerance of the integrator.
    rtol: f64 {
        name: "rtol", kind: KeyKind::Float, unit: "1",
        default: "1e-8", range: "1e-13 <= rtol <= 1e-2", group: "Solver",
    },
    /// Absolute tolerance, dimensionless: times L0 for positions, L0 |epsdot0| for velocities.
    atol: f64 {
        name: "atol", kind: KeyKind::Float, unit: "1",
        default: "1e-10", range: "1e-16 <= atol <= 1e-2 (dimensionless: scaled by L0 and L0 |epsdot0|)", group: "Solver",
    },
    /// Step limit of the integrator.
    max_steps: usize {
        name: "max-steps", kind: KeyKind::Integer, unit: "1",
        default: "1000000", range: "an integer >= 1", group: "Solver",
    },
    /// Integrate the work of the segments and the load (the summary's energy).
    energy: bool {
        name: "energy", kind: KeyKind::Bool, unit: "-",
        default: "true", range: "true or false", group: "Solver",
    },
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn every_key_is_settable_by_name_and_round_trips_through_a_table() {
        let mut seen = std::collections::HashSet::new();
        for k in KEYS {
            assert!(seen.insert(k.name), "duplicate key {}", k.name);
            assert!(!k.doc.is_empty() && !k.range.is_empty() && !k.unit.is_empty());
            assert!(key(&k.python_name()).is_some());
        }
        let mut c = SimulationConfig::default();
        c.set("t_end", Value::Float(0.5)).unwrap();
        c.set("masses", Value::Float(8.0)).unwrap();
        c.set("activation-weights", "x = { from = 1.0, to = 0.5 }".parse::<Table>().unwrap()["x"].clone())
            .unwrap();
        assert_eq!(c.t_end, Some(0.5));
        assert_eq!(c.masses, Some(8));
        let again = SimulationConfig::from_table(c.to_table()).unwrap();
        assert_eq!(again, c);
    }

    #[test]
    fn wrong_types_and_unknown_keys_name_the_key() {
        let mut c = SimulationConfig::default();
        let e = c.set("masses", Value::Float(3.5)).unwrap_err();
        assert_eq!(e.field, "masses");
        assert!(e.to_string().contains("3.5") && e.to_string().contains("2 to 1000000"), "{e}");
        let e = c.set("fibre", Value::String("medium".into())).unwrap_err();
        assert_eq!(e.field, "fibre");
        let e = c.set("activaton", Value::Float(0.5)).unwrap_err();
        assert!(e.to_string().contains("did you mean activation"), "{e}");
    }
}
