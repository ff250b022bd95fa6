//! The three normalised characteristic curves of a contractile segment
//! (docs/model.md section 3), each with its analytic first derivative.
//!
//! All curves are dimensionless: strains `eps` are `(l - l0) / l0`, strain
//! rates `epsdot` are in s^-1 and negative when shortening. Each implements
//! the one [`Curve`] interface.
//!
//! Their powers and exponentials are [`fastmath`]'s (issue 26): `exp` and
//! `ln` within an ulp of libm's, a third fewer instructions, and the same
//! bits on every platform.

use super::curve::Curve;
use super::fastmath;

/// Otten's active force-strain curve
/// `Fa(eps) = exp(-|((eps + 1)^w - 1) / s|^r)`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ActiveForceLength {
    /// Skewness `w` (0.6 in the study).
    pub skewness: f64,
    /// Roundness `r` (2.3 in the study).
    pub roundness: f64,
    /// Width `s` (0.3 in the study).
    pub width: f64,
}

impl Default for ActiveForceLength {
    fn default() -> Self {
        Self {
            skewness: 0.6,
            roundness: 2.3,
            width: 0.3,
        }
    }
}

impl ActiveForceLength {
    /// Value and derivative `(Fa, dFa/deps)`. Requires `eps > -1`
    /// (a positive segment length); the caller checks that.
    #[inline(always)]
    pub fn eval(&self, eps: f64) -> (f64, f64) {
        let stretch = eps + 1.0;
        let pow_w = fastmath::powf(stretch, self.skewness);
        let u = (pow_w - 1.0) / self.width;
        let abs_u = u.abs();
        if abs_u == 0.0 {
            // r > 1, so the derivative of |u|^r vanishes at u = 0.
            return (1.0, 0.0);
        }
        // |u|^r and |u|^(r-1) from one power.
        let abs_u_rm1 = fastmath::powf(abs_u, self.roundness - 1.0);
        let value = fastmath::exp(-(abs_u_rm1 * abs_u));
        let du = self.skewness * pow_w / stretch / self.width;
        let slope = -value * self.roundness * abs_u_rm1.copysign(u) * du;
        (value, slope)
    }

    /// Value only.
    #[inline]
    pub fn value(&self, eps: f64) -> f64 {
        self.eval(eps).0
    }
}

/// Force-strain-rate curve (docs/model.md section 3, after Hodson-Tole and
/// Wakeling 2010): a Hill hyperbola when shortening, a saturating
/// eccentric branch when lengthening.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct ForceVelocity {
    /// Maximum unloaded strain rate `epsdot0`, s^-1, negative.
    pub epsdot0: f64,
    /// Curvature `k` of the hyperbola, positive.
    pub curvature: f64,
    /// Slope factor `c` of the lengthening branch (7.56 in the source).
    pub eccentric_slope: f64,
    /// Plateau constant `p` of the lengthening branch (1.5 in the source).
    pub eccentric_plateau: f64,
    /// Gain `g` of the lengthening branch (0.5 in the source); continuity
    /// at zero rate needs `p - g = 1`.
    pub eccentric_gain: f64,
}

/// The source's constants of the lengthening branch of Fv:
/// `Fv = 1.5 - 0.5 (1 + x) / (1 - 7.56 x / k)`.
pub const ECCENTRIC_PLATEAU: f64 = 1.5;
/// See [`ECCENTRIC_PLATEAU`].
pub const ECCENTRIC_GAIN: f64 = 0.5;
/// See [`ECCENTRIC_PLATEAU`].
pub const ECCENTRIC_SLOPE: f64 = 7.56;

impl ForceVelocity {
    /// A curve with the source's eccentric constants (1.5, 0.5, 7.56).
    pub fn new(epsdot0: f64, curvature: f64) -> Self {
        Self {
            epsdot0,
            curvature,
            eccentric_slope: ECCENTRIC_SLOPE,
            eccentric_plateau: ECCENTRIC_PLATEAU,
            eccentric_gain: ECCENTRIC_GAIN,
        }
    }

    /// Value and derivative `(Fv, dFv/depsdot)`; the derivative is in s.
    ///
    /// At `epsdot = 0` the lengthening branch is used (its slope is about
    /// three times the shortening one: the curve has a kink there).
    /// **[decision]** Beyond `epsdot0` the shortening branch is used as
    /// written, giving `Fv < 0`; it is not clipped.
    #[inline]
    pub fn eval(&self, epsdot: f64) -> (f64, f64) {
        let x = epsdot / self.epsdot0; // > 0 when shortening
        let k = self.curvature;
        if epsdot < 0.0 {
            let den = 1.0 + x / k;
            let value = (1.0 - x) / den;
            let dvalue_dx = -(1.0 + 1.0 / k) / (den * den);
            (value, dvalue_dx / self.epsdot0)
        } else {
            let c = self.eccentric_slope / k;
            let den = 1.0 - c * x;
            let value = self.eccentric_plateau - self.eccentric_gain * (1.0 + x) / den;
            let dvalue_dx = -self.eccentric_gain * (1.0 + c) / (den * den);
            (value, dvalue_dx / self.epsdot0)
        }
    }

    /// Value only.
    #[inline]
    pub fn value(&self, epsdot: f64) -> f64 {
        self.eval(epsdot).0
    }

    /// Mean of the shortening and lengthening slopes at the kink
    /// (`epsdot = 0`), in s: the generalised derivative used in the Newton
    /// matrix for segments at or near rest.
    pub fn kink_mean_slope(&self) -> f64 {
        let k = self.curvature;
        let shortening = -(1.0 + 1.0 / k);
        let lengthening = -self.eccentric_gain * (1.0 + self.eccentric_slope / k);
        0.5 * (shortening + lengthening) / self.epsdot0
    }

    /// The strain rate at which `Fv` takes the value `target`, for
    /// `target` in `(-inf, 1]` (the shortening branch; it is monotone).
    /// Used for the massless reference solution.
    pub fn inverse_shortening(&self, target: f64) -> f64 {
        // (1 - x) / (1 + x/k) = F  =>  x = (1 - F) / (1 + F/k)
        let k = self.curvature;
        let x = (1.0 - target) / (1.0 + target / k);
        x * self.epsdot0
    }
}

/// Passive force-strain curve `Fp(eps) = exp(c1 + c2 (eps + 1))`.
#[derive(Debug, Clone, Copy, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct PassiveForceLength {
    /// Constant `c1` (-13.816 in the study).
    pub c1: f64,
    /// Constant `c2` (9.210 in the study).
    pub c2: f64,
}

impl Default for PassiveForceLength {
    fn default() -> Self {
        Self {
            c1: -13.816,
            c2: 9.210,
        }
    }
}

impl PassiveForceLength {
    /// Value and derivative `(Fp, dFp/deps)`.
    #[inline]
    pub fn eval(&self, eps: f64) -> (f64, f64) {
        let value = fastmath::exp(self.c1 + self.c2 * (eps + 1.0));
        (value, self.c2 * value)
    }

    /// Value only.
    #[inline]
    pub fn value(&self, eps: f64) -> f64 {
        fastmath::exp(self.c1 + self.c2 * (eps + 1.0))
    }

    /// Elastic energy stored per unit `F0 l0` at strain `eps`, up to a
    /// constant: the antiderivative of `Fp`, `Fp(eps) / c2`.
    #[inline]
    pub fn energy(&self, eps: f64) -> f64 {
        self.value(eps) / self.c2
    }
}

impl Curve for ActiveForceLength {
    fn name(&self) -> &str {
        "otten-force-length"
    }
    #[inline]
    fn eval(&self, eps: f64) -> (f64, f64) {
        ActiveForceLength::eval(self, eps)
    }
    /// A positive segment length: `eps > -1`.
    fn domain(&self) -> (f64, f64) {
        (-1.0, f64::INFINITY)
    }
}

impl Curve for ForceVelocity {
    fn name(&self) -> &str {
        "hill-force-velocity"
    }
    #[inline]
    fn eval(&self, epsdot: f64) -> (f64, f64) {
        ForceVelocity::eval(self, epsdot)
    }
    fn kink_mean_slope(&self) -> Option<f64> {
        Some(ForceVelocity::kink_mean_slope(self))
    }
}

impl Curve for PassiveForceLength {
    fn name(&self) -> &str {
        "exponential-passive"
    }
    #[inline]
    fn eval(&self, eps: f64) -> (f64, f64) {
        PassiveForceLength::eval(self, eps)
    }
    fn integral(&self, eps: f64) -> Option<f64> {
        Some(self.energy(eps))
    }
    fn domain(&self) -> (f64, f64) {
        (-1.0, f64::INFINITY)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn central_difference(f: impl Fn(f64) -> f64, x: f64, h: f64) -> f64 {
        (f(x + h) - f(x - h)) / (2.0 * h)
    }

    fn assert_close(a: f64, b: f64, rel: f64, what: &str) {
        let scale = a.abs().max(b.abs()).max(1e-12);
        assert!(
            (a - b).abs() <= rel * scale,
            "{what}: {a} vs {b} (rel err {})",
            (a - b).abs() / scale
        );
    }

    #[test]
    fn active_curve_anchor_points() {
        let fa = ActiveForceLength::default();
        assert_eq!(fa.value(0.0), 1.0);
        assert_eq!(fa.eval(0.0).1, 0.0);
        // At the strain where ((eps+1)^w - 1)/s = 1 the curve is exp(-1).
        let eps_one = (1.0f64 + 0.3).powf(1.0 / 0.6) - 1.0;
        assert_close(fa.value(eps_one), (-1.0f64).exp(), 1e-14, "Fa(u=1)");
        let eps_minus_one = (1.0f64 - 0.3).powf(1.0 / 0.6) - 1.0;
        assert_close(fa.value(eps_minus_one), (-1.0f64).exp(), 1e-14, "Fa(u=-1)");
        // Peak is at optimal length.
        for eps in [-0.4, -0.1, -0.01, 0.01, 0.1, 0.4] {
            assert!(fa.value(eps) < 1.0);
        }
    }

    #[test]
    fn force_velocity_anchor_points() {
        for (e0, k) in [(-5.0, 0.18), (-10.0, 0.29)] {
            let fv = ForceVelocity::new(e0, k);
            assert_eq!(fv.value(0.0), 1.0);
            assert!(fv.value(e0).abs() < 1e-15, "Fv(epsdot0) = 0");
            // Eccentric asymptote 1.5 + 0.5 k / 7.56.
            let far = fv.value(-1e9 * e0);
            assert_close(far, 1.5 + 0.5 * k / 7.56, 1e-6, "eccentric asymptote");
            // Continuity at the kink, and the slope ratio of about 3.
            let below = fv.eval(-1e-14).0;
            assert_close(below, 1.0, 1e-12, "continuity");
            let slope_short = fv.eval(-1e-300).1;
            let slope_long = fv.eval(0.0).1;
            let ratio = slope_long / slope_short;
            let expected = 0.5 * (1.0 + 7.56 / k) / (1.0 + 1.0 / k);
            assert_close(ratio, expected, 1e-12, "kink ratio");
            assert!(ratio > 2.5 && ratio < 3.6, "kink ratio {ratio}");
            // Not clipped beyond epsdot0.
            assert!(fv.value(1.5 * e0) < 0.0);
        }
    }

    #[test]
    fn force_velocity_inverse() {
        let fv = ForceVelocity::new(-10.0, 0.29);
        for target in [0.0, 0.1, 0.5, 0.99, -0.2] {
            let rate = fv.inverse_shortening(target);
            assert!(
                (fv.value(rate) - target).abs() < 1e-12,
                "inverse at {target}"
            );
        }
        assert_eq!(fv.inverse_shortening(0.0), -10.0);
    }

    #[test]
    fn passive_curve_anchor_points() {
        let fp = PassiveForceLength::default();
        assert_close(fp.value(0.0), (-4.606f64).exp(), 1e-14, "Fp(0)");
        assert_close(fp.value(0.0), 0.01, 1e-3, "Fp(0) ~ 1 %");
        // About F0 at 50 % strain.
        assert_close(fp.value(0.5), 1.0, 2e-3, "Fp(0.5)");
    }

    #[test]
    fn derivatives_match_finite_differences() {
        let fa = ActiveForceLength::default();
        let fp = PassiveForceLength::default();
        for i in 0..200 {
            let eps = -0.8 + 1.6 * (i as f64 + 0.37) / 200.0;
            let h = 1e-6;
            assert_close(
                fa.eval(eps).1,
                central_difference(|e| fa.value(e), eps, h),
                1e-6,
                &format!("dFa at {eps}"),
            );
            assert_close(
                fp.eval(eps).1,
                central_difference(|e| fp.value(e), eps, h),
                1e-7,
                &format!("dFp at {eps}"),
            );
            // Energy is the antiderivative of Fp.
            assert_close(
                central_difference(|e| fp.energy(e), eps, h),
                fp.value(eps),
                1e-7,
                "Fp energy",
            );
        }
        for (e0, k) in [(-5.0, 0.18), (-10.0, 0.29), (-3.0, 0.5)] {
            let fv = ForceVelocity::new(e0, k);
            for i in 0..200 {
                let rate = 3.0 * e0 * (-1.0 + 2.0 * (i as f64 + 0.5) / 200.0);
                let h = 1e-7 * e0.abs();
                if rate.abs() < 2.0 * h {
                    continue; // one-sided at the kink: checked separately
                }
                assert_close(
                    fv.eval(rate).1,
                    central_difference(|r| fv.value(r), rate, h),
                    1e-6,
                    &format!("dFv at {rate}"),
                );
            }
            // One-sided differences at the kink match each branch.
            let h = 1e-8;
            let right = (fv.value(h) - fv.value(0.0)) / h;
            let left = (fv.value(0.0) - fv.value(-h)) / h;
            assert_close(fv.eval(0.0).1, right, 1e-5, "right slope at kink");
            assert_close(fv.eval(-1e-300).1, left, 1e-5, "left slope at kink");
        }
    }
}
