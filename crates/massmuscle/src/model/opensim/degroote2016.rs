//! De Groote, Kinney, Rao and Fregly 2016 (Ann. Biomed. Eng. 44:2922,
//! supplementary material), with the constants of OpenSim 4.6's
//! `DeGrooteFregly2016Muscle` (which refit `b11`, `d1` and `d4` so the
//! active curve peaks at exactly 1 and the force-velocity curve passes
//! through (-1, 0) and (0, 1)).
//!
//! Lengths are over the optimal fibre length (fibre) or the tendon slack
//! length (tendon); velocities over `max_contraction_velocity *
//! optimal_fiber_length`, negative when shortening.

use super::{check_open, OpenSimCurve, Params};
use crate::error::ConfigError;

/// The three Gaussian-like terms `(b1, b2, b3, b4)` of the active curve.
const ACTIVE_TERMS: [[f64; 4]; 3] = [
    [
        0.815_067_113_424_354_2,
        1.055_033_428_970_575,
        0.162_384_573_599_574,
        0.063_303_448_465_465,
    ],
    [
        0.433_004_984_392_647,
        0.716_775_413_397_760,
        -0.029_947_116_970_696,
        0.200_356_847_296_188,
    ],
    [0.1, 1.0, 0.353_553_390_593_274, 0.0],
];

/// Force-velocity constants `d1..d4`.
const D1: f64 = -0.321_134_612_798_980_8;
const D2: f64 = -8.149;
const D3: f64 = -0.374;
const D4: f64 = 0.882_532_773_324_991_2;

/// Passive curve's exponential shape `kPE`.
const K_PE: f64 = 4.0;
/// Tendon curve constants `c1, c2, c3`.
const C1: f64 = 0.2;
const C2: f64 = 1.0;
const C3: f64 = 0.2;

/// The normalised fibre lengths OpenSim allows the muscle (its curve domain).
pub const FIBRE_LENGTH_RANGE: (f64, f64) = (0.2, 1.8);
/// The normalised tendon forces OpenSim allows (the tendon curve's range).
pub const TENDON_FORCE_RANGE: (f64, f64) = (0.0, 5.0);

/// Active force-length: `sum_i b1 exp(-(x - b2)^2 / (2 (b3 + b4 x)^2))`
/// at `x = (l - 1) / scale + 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ActiveForceLength {
    /// `active_force_width_scale`, >= 1 (1 in OpenSim's default).
    pub width_scale: f64,
}

impl ActiveForceLength {
    /// From OpenSim's property `active_force_width_scale` (default 1).
    pub fn from_params(p: &mut Params) -> Result<Self, ConfigError> {
        let s = p.get("active_force_width_scale", 1.0)?;
        if !(s >= 1.0 && s.is_finite()) {
            return Err(ConfigError::new("active_force_width_scale", s, "[1, inf)"));
        }
        Ok(Self { width_scale: s })
    }
}

impl OpenSimCurve for ActiveForceLength {
    fn eval(&self, l: f64) -> (f64, f64) {
        let x = (l - 1.0) / self.width_scale + 1.0;
        let mut value = 0.0;
        let mut slope = 0.0;
        for [b1, b2, b3, b4] in ACTIVE_TERMS {
            let w = b3 + b4 * x;
            let g = b1 * (-0.5 * (x - b2) * (x - b2) / (w * w)).exp();
            value += g;
            // d/dx of the exponent: (x - b2)(b4 (x - b2) - w) / w^3, and
            // b4 (x - b2) - w = -(b3 + b2 b4).
            slope += g * (b2 - x) * (b3 + b2 * b4) / (w * w * w);
        }
        (value, slope / self.width_scale)
    }

    fn integral(&self, _: f64) -> Option<f64> {
        None
    }

    fn domain(&self) -> (f64, f64) {
        FIBRE_LENGTH_RANGE
    }
}

/// Force-velocity `fv(v) = d1 asinh(d2 v + d3) + d4` (the paper's
/// logarithm form), for `v` in [-1, 1]; `fv(-1) = 0`, `fv(0) = 1`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceVelocity;

impl ForceVelocity {
    /// The velocity at which `fv = f` (the exact inverse).
    pub fn inverse(f: f64) -> f64 {
        (((f - D4) / D1).sinh() - D3) / D2
    }
}

impl OpenSimCurve for ForceVelocity {
    fn eval(&self, v: f64) -> (f64, f64) {
        let t = D2 * v + D3;
        (D1 * t.asinh() + D4, D1 * D2 / t.mul_add(t, 1.0).sqrt())
    }

    fn integral(&self, _: f64) -> Option<f64> {
        None
    }

    fn domain(&self) -> (f64, f64) {
        (-1.0, 1.0)
    }
}

/// The inverse force-velocity curve `v(fv) = (sinh((fv - d4) / d1) - d3) /
/// d2` (the published supplement omits the `- d3`; OpenSim notes it).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct ForceVelocityInverse;

impl OpenSimCurve for ForceVelocityInverse {
    fn eval(&self, f: f64) -> (f64, f64) {
        let z = (f - D4) / D1;
        (ForceVelocity::inverse(f), z.cosh() / (D1 * D2))
    }

    fn integral(&self, _: f64) -> Option<f64> {
        None
    }

    fn domain(&self) -> (f64, f64) {
        (ForceVelocity.eval(-1.0).0, ForceVelocity.eval(1.0).0)
    }
}

/// Passive force-length `(exp(kPE (l - 1) / e0) - o) / (exp(kPE) - o)`
/// with `o = exp(kPE (0.2 - 1) / e0)`: zero at the shortest allowed length
/// 0.2, one at `l = 1 + e0`.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct PassiveForceLength {
    /// `passive_fiber_strain_at_one_norm_force` `e0`, > 0 (0.6 default).
    pub strain_at_one_norm_force: f64,
}

impl PassiveForceLength {
    /// From OpenSim's property `passive_fiber_strain_at_one_norm_force`.
    pub fn from_params(p: &mut Params) -> Result<Self, ConfigError> {
        let e0 = p.get("passive_fiber_strain_at_one_norm_force", 0.6)?;
        Ok(Self {
            strain_at_one_norm_force: check_open(
                "passive_fiber_strain_at_one_norm_force",
                e0,
                0.0,
                f64::INFINITY,
            )?,
        })
    }

    fn offset_denom(&self) -> (f64, f64) {
        let e0 = self.strain_at_one_norm_force;
        let offset = (K_PE * (FIBRE_LENGTH_RANGE.0 - 1.0) / e0).exp();
        (offset, K_PE.exp() - offset)
    }
}

impl OpenSimCurve for PassiveForceLength {
    fn eval(&self, l: f64) -> (f64, f64) {
        let e0 = self.strain_at_one_norm_force;
        let (offset, denom) = self.offset_denom();
        let e = (K_PE * (l - 1.0) / e0).exp();
        ((e - offset) / denom, K_PE * e / (e0 * denom))
    }

    /// From the shortest allowed length 0.2 (as OpenSim's
    /// `calcPassiveForceMultiplierIntegral`).
    fn integral(&self, l: f64) -> Option<f64> {
        let e0 = self.strain_at_one_norm_force;
        let (offset, denom) = self.offset_denom();
        let e = (K_PE * (l - 1.0) / e0).exp();
        Some((e0 / K_PE * (e - offset) - offset * (l - FIBRE_LENGTH_RANGE.0)) / denom)
    }

    fn domain(&self) -> (f64, f64) {
        FIBRE_LENGTH_RANGE
    }
}

/// Tendon force-length `c1 exp(kT (l - c2)) - c3`, with `kT = ln((1 + c3)
/// / c1) / (1 + eT - c2)` so the force is 1 at strain `eT`; zero at slack
/// length (`c1 = c3`, `c2 = 1`), slightly negative below it.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct TendonForceLength {
    /// `tendon_strain_at_one_norm_force` `eT`, > 0 (0.049 default).
    pub strain_at_one_norm_force: f64,
}

impl TendonForceLength {
    /// From OpenSim's property `tendon_strain_at_one_norm_force`.
    pub fn from_params(p: &mut Params) -> Result<Self, ConfigError> {
        let e = p.get("tendon_strain_at_one_norm_force", 0.049)?;
        Ok(Self {
            strain_at_one_norm_force: check_open(
                "tendon_strain_at_one_norm_force",
                e,
                0.0,
                f64::INFINITY,
            )?,
        })
    }

    /// The stiffness exponent `kT`.
    pub fn stiffness(&self) -> f64 {
        ((1.0 + C3) / C1).ln() / (1.0 + self.strain_at_one_norm_force - C2)
    }

    /// The normalised length at which the tendon force is `f` (> -c3).
    pub fn inverse(&self, f: f64) -> f64 {
        ((f + C3) / C1).ln() / self.stiffness() + C2
    }
}

impl OpenSimCurve for TendonForceLength {
    fn eval(&self, l: f64) -> (f64, f64) {
        let k = self.stiffness();
        let e = C1 * (k * (l - C2)).exp();
        (e - C3, k * e)
    }

    /// From the length of zero force (slack length), as OpenSim's
    /// `calcTendonForceMultiplierIntegral`.
    fn integral(&self, l: f64) -> Option<f64> {
        let k = self.stiffness();
        let l0 = self.inverse(TENDON_FORCE_RANGE.0);
        Some(C1 / k * ((k * (l - C2)).exp() - (k * (l0 - C2)).exp()) - C3 * (l - l0))
    }

    /// Lengths of normalised force 0 to 5.
    fn domain(&self) -> (f64, f64) {
        (
            self.inverse(TENDON_FORCE_RANGE.0),
            self.inverse(TENDON_FORCE_RANGE.1),
        )
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::{check_integral, check_slope, rel};
    use super::*;

    #[test]
    fn published_anchor_points() {
        // The refit b11 gives 1 at optimal length (the maximum, 1.0011, lies
        // at 1.013), and d1, d4 put the force-velocity curve through (-1, 0)
        // and (0, 1).
        let a = ActiveForceLength { width_scale: 1.0 };
        assert!(rel(a.eval(1.0).0, 1.0, 1.0) < 1e-14, "{}", a.eval(1.0).0);
        let peak = (0..=2000)
            .map(|i| a.eval(0.9 + 0.2 * i as f64 / 2000.0).0)
            .fold(0.0, f64::max);
        assert!(peak > 1.001 && peak < 1.0012, "{peak}");
        let fv = ForceVelocity;
        assert!(fv.eval(-1.0).0.abs() < 1e-12);
        assert!(rel(fv.eval(0.0).0, 1.0, 1.0) < 1e-12);
        // Eccentric maximum ~1.794 (OpenSim's documented range).
        assert!((fv.eval(1.0).0 - 1.794).abs() < 1e-3, "{}", fv.eval(1.0).0);
        let p = PassiveForceLength {
            strain_at_one_norm_force: 0.6,
        };
        assert_eq!(p.eval(0.2).0, 0.0);
        assert!(rel(p.eval(1.6).0, 1.0, 1.0) < 1e-14);
        assert_eq!(p.integral(0.2), Some(0.0));
        let t = TendonForceLength {
            strain_at_one_norm_force: 0.049,
        };
        assert!(t.eval(1.0).0.abs() < 1e-15);
        assert!(rel(t.eval(1.049).0, 1.0, 1.0) < 1e-14);
        assert!(rel(t.eval(t.domain().1).0, 5.0, 1.0) < 1e-13);
        assert!(t.eval(0.9).0 < 0.0 && t.eval(0.9).0 > -C3);
    }

    #[test]
    fn width_scale_stretches_about_the_peak() {
        let a1 = ActiveForceLength { width_scale: 1.0 };
        let a2 = ActiveForceLength { width_scale: 1.5 };
        for l in [0.5, 0.8, 1.2, 1.4] {
            let (v2, s2) = a2.eval(1.0 + 1.5 * (l - 1.0));
            let (v1, s1) = a1.eval(l);
            assert!(rel(v1, v2, 1.0) < 1e-14);
            assert!(rel(s1, 1.5 * s2, 1.0) < 1e-13);
        }
    }

    #[test]
    fn slopes_match_central_differences() {
        let h = 1e-6;
        check_slope(
            &ActiveForceLength { width_scale: 1.0 },
            0.2,
            1.8,
            1000,
            h,
            1e-7,
            &[],
        );
        check_slope(
            &ActiveForceLength { width_scale: 2.0 },
            0.2,
            1.8,
            1000,
            h,
            1e-7,
            &[],
        );
        check_slope(&ForceVelocity, -1.0, 1.0, 1000, h, 1e-7, &[]);
        check_slope(&ForceVelocityInverse, 0.0, 1.79, 1000, h, 1e-7, &[]);
        for e0 in [0.6, 0.3, 1.0] {
            let p = PassiveForceLength {
                strain_at_one_norm_force: e0,
            };
            check_slope(&p, 0.2, 1.8, 1000, h, 1e-7, &[]);
        }
        for e in [0.049, 0.1, 0.033] {
            let t = TendonForceLength {
                strain_at_one_norm_force: e,
            };
            let (lo, hi) = t.domain();
            check_slope(&t, lo - 0.05, hi, 1000, 1e-7, 1e-6, &[]);
        }
    }

    #[test]
    fn integrals_match_quadrature() {
        for e0 in [0.6, 0.3] {
            let p = PassiveForceLength {
                strain_at_one_norm_force: e0,
            };
            check_integral(&p, 0.2, 1.8, 1e-12);
        }
        let t = TendonForceLength {
            strain_at_one_norm_force: 0.049,
        };
        let (lo, hi) = t.domain();
        check_integral(&t, lo, hi, 1e-12);
        check_integral(&t, lo - 0.05, lo, 1e-12);
    }

    #[test]
    fn inverses_invert() {
        for i in 0..=100 {
            let v = -1.0 + 2.0 * i as f64 / 100.0;
            let f = ForceVelocity.eval(v).0;
            assert!((ForceVelocity::inverse(f) - v).abs() < 1e-12, "at {v}");
            let (_, dv_df) = ForceVelocityInverse.eval(f);
            assert!(rel(dv_df * ForceVelocity.eval(v).1, 1.0, 1.0) < 1e-12);
        }
        let t = TendonForceLength {
            strain_at_one_norm_force: 0.06,
        };
        for f in [0.0, 0.5, 1.0, 4.0] {
            assert!((t.eval(t.inverse(f)).0 - f).abs() < 1e-13);
        }
    }

    #[test]
    fn bad_parameters_are_named() {
        let mut p = Params::new([("active_force_width_scale".to_string(), 0.5)].into());
        let e = ActiveForceLength::from_params(&mut p).unwrap_err();
        assert_eq!(e.field, "active_force_width_scale");
        let mut p = Params::new([("tendon_strain_at_one_norm_force".to_string(), 0.0)].into());
        let e = TendonForceLength::from_params(&mut p).unwrap_err();
        assert!(e.to_string().contains("(0, inf)"), "{e}");
    }
}
