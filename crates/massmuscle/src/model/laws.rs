//! Per-segment laws (docs/model.md sections 3, 8 and 10): the force-velocity
//! law of a segment (one fibre type, or a fast/slow mix of two contractile
//! elements in parallel), its maximum isometric force, activation weight
//! and parallel damping. The force-length curves are shared by every
//! segment and live in the chain.

use super::curves::ForceVelocity;
use serde::Serialize;

/// The force-velocity law of one segment.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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
        }
    }

    /// The strain rate at which `Fv = target` on the shortening branch
    /// (monotone there), for `target < 1`.
    pub fn inverse_shortening(&self, target: f64) -> f64 {
        match self {
            Self::Single(fv) => fv.inverse_shortening(target),
            Self::Mix { .. } => {
                // No closed form for a sum of hyperbolas: bracket and refine.
                let g = |r: f64| self.eval(r).0 - target;
                let mut lo = self.epsdot0();
                while g(lo) > 0.0 {
                    lo *= 2.0;
                }
                crate::solve::events::brent_root(g, lo, 0.0, g(lo), g(0.0), 1e-15 * lo.abs(), 200)
            }
        }
    }
}

/// Everything that differs between segments.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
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
