//! The laws of the segments (docs/model.md sections 3, 8 and 10), each a
//! [`Curve`]: the active force-length law and the passive law every
//! segment shares, and per segment the force-velocity law (one fibre type,
//! a fast/slow mix of two contractile elements in parallel, or any other
//! curve), its maximum isometric force, activation weight and parallel
//! damping. Each law is an enum over the built-in curves (statically
//! dispatched) and a [`SharedCurve`] for laws added through the public API;
//! the chain only calls the [`Curve`] interface.

use super::curve::{Curve, SharedCurve};
use super::curves::{ActiveForceLength, ForceVelocity, PassiveForceLength};
use serde::Serialize;

/// The active force-length law shared by every segment (of strain).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum ForceLengthLaw {
    /// Otten's curve (the study's).
    Otten(ActiveForceLength),
    /// Any other curve.
    Custom(SharedCurve),
}

impl Default for ForceLengthLaw {
    fn default() -> Self {
        Self::Otten(ActiveForceLength::default())
    }
}

impl ForceLengthLaw {
    /// Otten's parameters, if this is Otten's curve.
    pub fn otten(&self) -> Option<&ActiveForceLength> {
        match self {
            Self::Otten(c) => Some(c),
            Self::Custom(_) => None,
        }
    }
}

impl ForceLengthLaw {
    /// Value and slope at strain `eps` (see [`Curve::eval`]).
    #[inline(always)]
    pub fn eval(&self, eps: f64) -> (f64, f64) {
        match self {
            Self::Otten(c) => c.eval(eps),
            Self::Custom(c) => c.eval(eps),
        }
    }

    /// Value at strain `eps`.
    #[inline(always)]
    pub fn value(&self, eps: f64) -> f64 {
        match self {
            Self::Otten(c) => c.value(eps),
            Self::Custom(c) => c.value(eps),
        }
    }
}

impl Curve for ForceLengthLaw {
    fn name(&self) -> &str {
        match self {
            Self::Otten(c) => Curve::name(c),
            Self::Custom(c) => c.name(),
        }
    }
    #[inline(always)]
    fn eval(&self, eps: f64) -> (f64, f64) {
        ForceLengthLaw::eval(self, eps)
    }
    #[inline(always)]
    fn value(&self, eps: f64) -> f64 {
        ForceLengthLaw::value(self, eps)
    }
    fn domain(&self) -> (f64, f64) {
        match self {
            Self::Otten(c) => Curve::domain(c),
            Self::Custom(c) => c.domain(),
        }
    }
}

/// The passive (parallel elastic) law shared by every segment (of strain);
/// its integral is the stored elastic energy per `F0 l0`.
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(untagged)]
pub enum PassiveLaw {
    /// The study's exponential curve.
    Exponential(PassiveForceLength),
    /// Any other curve (it must provide [`Curve::integral`] for the energy
    /// terms).
    Custom(SharedCurve),
}

impl Default for PassiveLaw {
    fn default() -> Self {
        Self::Exponential(PassiveForceLength::default())
    }
}

impl PassiveLaw {
    /// The exponential curve's constants, if this is it.
    pub fn exponential(&self) -> Option<&PassiveForceLength> {
        match self {
            Self::Exponential(c) => Some(c),
            Self::Custom(_) => None,
        }
    }

    /// The stored elastic energy per `F0 l0` at strain `eps`, up to a
    /// constant (NaN if a custom curve has no integral).
    #[inline]
    pub fn energy(&self, eps: f64) -> f64 {
        self.integral(eps).unwrap_or(f64::NAN)
    }
}

impl PassiveLaw {
    /// Value and slope at strain `eps` (see [`Curve::eval`]).
    #[inline(always)]
    pub fn eval(&self, eps: f64) -> (f64, f64) {
        match self {
            Self::Exponential(c) => c.eval(eps),
            Self::Custom(c) => c.eval(eps),
        }
    }

    /// Value at strain `eps`.
    #[inline(always)]
    pub fn value(&self, eps: f64) -> f64 {
        match self {
            Self::Exponential(c) => c.value(eps),
            Self::Custom(c) => c.value(eps),
        }
    }
}

impl Curve for PassiveLaw {
    fn name(&self) -> &str {
        match self {
            Self::Exponential(c) => Curve::name(c),
            Self::Custom(c) => c.name(),
        }
    }
    #[inline(always)]
    fn eval(&self, eps: f64) -> (f64, f64) {
        PassiveLaw::eval(self, eps)
    }
    #[inline(always)]
    fn value(&self, eps: f64) -> f64 {
        PassiveLaw::value(self, eps)
    }
    fn integral(&self, eps: f64) -> Option<f64> {
        match self {
            Self::Exponential(c) => Some(c.energy(eps)),
            Self::Custom(c) => c.integral(eps),
        }
    }
    fn domain(&self) -> (f64, f64) {
        match self {
            Self::Exponential(c) => Curve::domain(c),
            Self::Custom(c) => c.domain(),
        }
    }
}

/// The force-velocity law of one segment (of strain rate, 1/s).
#[derive(Debug, Clone, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum ForceVelocityLaw {
    /// A homogeneous segment.
    Single(ForceVelocity),
    /// Two contractile elements in parallel:
    /// `fast_fraction Fv_fast + (1 - fast_fraction) Fv_slow`.
    Mix {
        /// The fast fibres' curve.
        fast: ForceVelocity,
        /// The slow fibres' curve.
        slow: ForceVelocity,
        /// Fraction of fast fibres, in [0, 1].
        fast_fraction: f64,
    },
    /// Any other curve of the strain rate, with the maximum unloaded
    /// strain rate it is normalised by (s^-1, negative; it scales the
    /// tolerances, the kink band and the metabolic rate).
    Custom {
        /// The curve.
        curve: SharedCurve,
        /// Its maximum unloaded strain rate, s^-1.
        epsdot0: f64,
    },
}

impl ForceVelocityLaw {
    /// Value and derivative `(Fv, dFv/depsdot)` (see [`ForceVelocity::eval`]).
    #[inline(always)]
    pub fn eval(&self, rate: f64) -> (f64, f64) {
        match self {
            Self::Single(fv) => fv.eval(rate),
            Self::Mix {
                fast,
                slow,
                fast_fraction: phi,
            } => {
                let (vf, df) = fast.eval(rate);
                let (vs, ds) = slow.eval(rate);
                (phi * vf + (1.0 - phi) * vs, phi * df + (1.0 - phi) * ds)
            }
            Self::Custom { curve, .. } => curve.eval(rate),
        }
    }

    /// Mean of the one-sided slopes at the kink (both kinks sit at zero
    /// rate), s.
    #[inline]
    pub fn kink_mean_slope(&self) -> f64 {
        match self {
            Self::Single(fv) => fv.kink_mean_slope(),
            Self::Mix {
                fast,
                slow,
                fast_fraction: phi,
            } => phi * fast.kink_mean_slope() + (1.0 - phi) * slow.kink_mean_slope(),
            // A smooth curve's slope at rest is its own mean.
            Self::Custom { curve, .. } => {
                curve.kink_mean_slope().unwrap_or_else(|| curve.eval(0.0).1)
            }
        }
    }

    /// The segment's own maximum unloaded strain rate: `epsdot0` of a
    /// single fibre, the fraction-weighted mean of a mix (s^-1).
    pub fn epsdot0(&self) -> f64 {
        match self {
            Self::Single(fv) => fv.epsdot0,
            Self::Mix {
                fast,
                slow,
                fast_fraction: phi,
            } => phi * fast.epsdot0 + (1.0 - phi) * slow.epsdot0,
            Self::Custom { epsdot0, .. } => *epsdot0,
        }
    }

    /// The strain rate at which `Fv = target` on the shortening branch
    /// (monotone there), for `target < 1`.
    pub fn inverse_shortening(&self, target: f64) -> f64 {
        match self {
            Self::Single(fv) => fv.inverse_shortening(target),
            Self::Mix { .. } | Self::Custom { .. } => {
                // No closed form (a sum of hyperbolas, or any curve
                // decreasing on the shortening branch): bracket and refine.
                let g = |r: f64| self.eval(r).0 - target;
                let mut lo = self.epsdot0();
                // A curve that never falls to `target` has no such rate.
                for _ in 0..64 {
                    if g(lo) <= 0.0 {
                        break;
                    }
                    lo *= 2.0;
                }
                if !(g(lo) <= 0.0 && g(0.0) >= 0.0) {
                    return f64::NAN;
                }
                crate::solve::events::brent_root(g, lo, 0.0, g(lo), g(0.0), 1e-15 * lo.abs(), 200)
            }
        }
    }
}

/// Minetti and Alexander's (1997) metabolic cost of a contractile element
/// shortening at fraction `v` of its maximum rate (docs/model.md 12):
/// `phi(v) = (0.054 + 0.506 v + 2.46 v^2) / (1 - 1.13 v + 12.8 v^2 - 1.64 v^3)`.
#[inline]
pub fn metabolic_cost(v: f64) -> f64 {
    (0.054 + 0.506 * v + 2.46 * v * v) / (1.0 - 1.13 * v + 12.8 * v * v - 1.64 * v * v * v)
}

/// `|epsdot0| phi(v)` of one fibre type at strain rate `rate`, with
/// `v = min(1, max(0, rate / epsdot0))` (lengthening costs as isometric).
#[inline]
fn metabolic_rate_of(fv: &ForceVelocity, rate: f64) -> f64 {
    let v = (rate / fv.epsdot0).clamp(0.0, 1.0);
    fv.epsdot0.abs() * metabolic_cost(v)
}

impl ForceVelocityLaw {
    /// `sum_k share_k |epsdot0_k| phi(v_k)` over the law's contractile
    /// elements (one, or the fast and slow of a mix weighted `phi` and
    /// `1 - phi`): the metabolic rate per unit of `a F0 l0`, 1/s.
    pub fn metabolic_rate(&self, rate: f64) -> f64 {
        match self {
            Self::Single(fv) => metabolic_rate_of(fv, rate),
            Self::Mix {
                fast,
                slow,
                fast_fraction: phi,
            } => phi * metabolic_rate_of(fast, rate) + (1.0 - phi) * metabolic_rate_of(slow, rate),
            Self::Custom { epsdot0, .. } => {
                let v = (rate / epsdot0).clamp(0.0, 1.0);
                epsdot0.abs() * metabolic_cost(v)
            }
        }
    }
}

impl Curve for ForceVelocityLaw {
    fn name(&self) -> &str {
        match self {
            Self::Single(fv) => Curve::name(fv),
            Self::Mix { .. } => "fast-slow-mix",
            Self::Custom { curve, .. } => curve.name(),
        }
    }
    #[inline(always)]
    fn eval(&self, rate: f64) -> (f64, f64) {
        ForceVelocityLaw::eval(self, rate)
    }
    fn kink_mean_slope(&self) -> Option<f64> {
        Some(ForceVelocityLaw::kink_mean_slope(self))
    }
}

/// Everything that differs between segments.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct SegmentLaw {
    /// Maximum isometric force `F0_n = sigma0 A alpha_n`, N.
    pub f0: f64,
    /// Activation weight `w_n` in [0, 1]: the segment is activated by
    /// `w_n q` (or `w_n a(t)`).
    pub weight: f64,
    /// Force-velocity law.
    pub force_velocity: ForceVelocityLaw,
    /// Parallel damping coefficient `F0_n d / |epsdot0_n|`, N s: the
    /// damping force is this times the strain rate.
    pub damping: f64,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn metabolic_rate_follows_minetti_and_alexander() {
        let fast = ForceVelocity::new(-10.0, 0.29);
        let law = ForceVelocityLaw::Single(fast);
        // Isometric and lengthening cost phi(0) = 0.054 of |epsdot0|.
        assert!((law.metabolic_rate(0.0) - 0.54).abs() < 1e-15);
        assert_eq!(law.metabolic_rate(3.0), law.metabolic_rate(0.0));
        // At half the maximum rate, and clipped beyond the maximum.
        let half = (0.054 + 0.253 + 0.615) / (1.0 - 0.565 + 3.2 - 0.205);
        assert!((law.metabolic_rate(-5.0) - 10.0 * half).abs() < 1e-12);
        assert_eq!(law.metabolic_rate(-20.0), law.metabolic_rate(-10.0));
        let slow = ForceVelocity::new(-5.0, 0.18);
        let mix = ForceVelocityLaw::Mix {
            fast,
            slow,
            fast_fraction: 0.25,
        };
        let expect = 0.25 * law.metabolic_rate(-4.0)
            + 0.75 * ForceVelocityLaw::Single(slow).metabolic_rate(-4.0);
        assert!((mix.metabolic_rate(-4.0) - expect).abs() < 1e-14);
    }

    #[test]
    fn a_mix_is_the_weighted_sum_and_its_derivative_matches_differences() {
        let fast = ForceVelocity::new(-10.0, 0.29);
        let slow = ForceVelocity::new(-5.0, 0.18);
        let mix = ForceVelocityLaw::Mix {
            fast,
            slow,
            fast_fraction: 0.3,
        };
        for rate in [-12.0, -7.0, -2.0, -0.3, 0.2, 1.0, 6.0] {
            let (v, d) = mix.eval(rate);
            assert!((v - (0.3 * fast.value(rate) + 0.7 * slow.value(rate))).abs() < 1e-15);
            let h = 1e-6;
            let fd = (mix.eval(rate + h).0 - mix.eval(rate - h).0) / (2.0 * h);
            assert!((fd - d).abs() < 1e-7 * d.abs(), "{rate}: {fd} vs {d}");
        }
        // The pure mixes are the presets, bit for bit.
        for rate in [-3.0, 0.0, 2.0] {
            let all_fast = ForceVelocityLaw::Mix {
                fast,
                slow,
                fast_fraction: 1.0,
            };
            assert_eq!(all_fast.eval(rate), fast.eval(rate));
            let all_slow = ForceVelocityLaw::Mix {
                fast,
                slow,
                fast_fraction: 0.0,
            };
            assert_eq!(all_slow.eval(rate), slow.eval(rate));
        }
        for target in [0.0, 0.3, 0.9, -0.1] {
            let r = mix.inverse_shortening(target);
            assert!((mix.eval(r).0 - target).abs() < 1e-12, "{target}: {r}");
        }
        assert_eq!(mix.epsdot0(), 0.3 * -10.0 + 0.7 * -5.0);
    }
}
