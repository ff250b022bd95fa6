//! The numeric bounds of the model's parameters, with the words that state
//! them. They keep the model and the solver where they are meaningful
//! (e.g. a curvature of 1e-9 made every step fail for two minutes, an
//! epsdot0 of -1e308 overflowed the inertia number). The key list
//! (`config::keys`) takes each key's allowed-range text from here, so the
//! numbers and the words are written once; a test checks that every text
//! states its numbers.

use crate::error::ConfigError;

/// An inclusive range `[lo, hi]` of key `key`, and how error messages
/// state it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Bound<T> {
    /// The key (TOML name) the bound belongs to.
    pub key: &'static str,
    /// Smallest allowed value.
    pub lo: T,
    /// Largest allowed value.
    pub hi: T,
    /// The allowed values in words (quoted by error messages and docs).
    pub range: &'static str,
}

impl Bound<f64> {
    /// `value` if it is finite and within the bound, else the key's error.
    pub fn check(&self, value: f64) -> Result<f64, ConfigError> {
        self.check_as(self.key, value)
    }

    /// [`check`](Self::check), with the error naming key `name` (a key
    /// that shares this bound).
    pub fn check_as(&self, name: &str, value: f64) -> Result<f64, ConfigError> {
        if self.contains(value) {
            Ok(value)
        } else {
            Err(ConfigError::new(name, value, self.range))
        }
    }

    /// Whether `value` is finite and within the bound.
    pub fn contains(&self, value: f64) -> bool {
        value.is_finite() && (self.lo..=self.hi).contains(&value)
    }
}

impl Bound<usize> {
    /// `value` if it is within the bound, else the key's error.
    pub fn check(&self, value: usize) -> Result<usize, ConfigError> {
        if (self.lo..=self.hi).contains(&value) {
            Ok(value)
        } else {
            Err(ConfigError::new(self.key, value, self.range))
        }
    }
}

/// `epsdot0`, 1/s.
pub const EPSDOT0: Bound<f64> = Bound {
    key: "epsdot0",
    lo: -1000.0,
    hi: -0.01,
    range: "-1000 <= epsdot0 <= -0.01 s^-1 (a shortening rate), e.g. -10",
};
/// `curvature`.
pub const CURVATURE: Bound<f64> = Bound {
    key: "curvature",
    lo: 0.01,
    hi: 10.0,
    range: "0.01 <= curvature <= 10, e.g. 0.29",
};
/// `scale` (and the scale factor that `mass` gives).
pub const SCALE: Bound<f64> = Bound {
    key: "scale",
    lo: 1e-3,
    hi: 1e3,
    range: "0.001 <= scale <= 1000 (not with mass)",
};
/// `mass`: the allowed masses are those whose scale factor is in [`SCALE`].
pub const MASS_RANGE: &str = "a mass in kg whose scale factor (mass / base mass)^(1/3) is in \
     [0.001, 1000] (1.05e-12 to 1.05e6 kg for the default base muscle; not with scale)";
/// `optimal-length`, m.
pub const OPTIMAL_LENGTH: Bound<f64> = Bound {
    key: "optimal-length",
    lo: 1e-4,
    hi: 10.0,
    range: "1e-4 <= optimal-length <= 10 m",
};
/// `area`, m^2.
pub const AREA: Bound<f64> = Bound {
    key: "area",
    lo: 1e-9,
    hi: 1.0,
    range: "1e-9 <= area <= 1 m^2",
};
/// `density`, kg/m^3.
pub const DENSITY: Bound<f64> = Bound {
    key: "density",
    lo: 1e-3,
    hi: 1e5,
    range: "1e-3 <= density <= 1e5 kg/m^3 (the low end for the massless limit)",
};
/// `max-stress`, Pa.
pub const MAX_STRESS: Bound<f64> = Bound {
    key: "max-stress",
    lo: 1.0,
    hi: 1e8,
    range: "1 <= max-stress <= 1e8 Pa",
};
/// `masses`.
pub const MASSES: Bound<usize> = Bound {
    key: "masses",
    lo: 2,
    hi: 100_000,
    range: "an integer from 2 to 100000 (the fixed mass counts)",
};
/// `load`, F0.
pub const LOAD: Bound<f64> = Bound {
    key: "load",
    lo: 0.0,
    hi: 100.0,
    range: "0 <= load <= 100 (a fraction of F0), e.g. 0.01",
};
/// `activation` (open at 0).
pub const ACTIVATION_RANGE: &str = "0 < activation <= 1";

#[cfg(test)]
mod tests {
    use super::*;

    fn states(range: &str, x: f64) -> bool {
        range.contains(&format!("{x}")) || range.contains(&format!("{x:e}"))
    }

    #[test]
    fn every_range_text_states_its_numbers() {
        for b in [
            EPSDOT0,
            CURVATURE,
            SCALE,
            OPTIMAL_LENGTH,
            AREA,
            DENSITY,
            MAX_STRESS,
            LOAD,
        ] {
            assert!(b.range.contains(b.key), "{}: {}", b.key, b.range);
            for x in [b.lo, b.hi] {
                assert!(states(b.range, x), "{}: {} lacks {x}", b.key, b.range);
            }
        }
        assert!(MASSES
            .range
            .contains(&format!("from {} to {}", MASSES.lo, MASSES.hi)));
    }

    #[test]
    fn a_value_outside_names_the_key_and_the_range() {
        let e = CURVATURE.check(1e-9).unwrap_err();
        assert_eq!(e.field, "curvature");
        assert!(e.to_string().contains("0.01 <= curvature <= 10"), "{e}");
        assert!(LOAD.check(f64::NAN).is_err());
        assert_eq!(LOAD.check(100.0).unwrap(), 100.0);
        assert!(MASSES.check(1).is_err());
    }
}
