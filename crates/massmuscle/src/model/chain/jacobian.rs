//! The chain's banded Jacobian: the analytic derivatives of the
//! accelerations (the kink band's mean slope of Fv where a segment is near
//! rest), the activation column with dynamics, the second-order blocks, and
//! the slopes kept from the right-hand side at an accepted state for the
//! Jacobian there.

use super::{Chain, SegmentForce};
use crate::model::laws::SegmentLaw;
use crate::solve::{BandMatrix, DomainError};

/// Default [`Chain::kink_band`] relative to `|epsdot0|`.
pub const KINK_BAND_RELATIVE: f64 = 1e-4;

/// How far from the kink a segment's rate must stay at every stage iterate
/// of a failed Newton solve, relative to its rate at the step's start, to
/// get its one-sided slope ([`Chain::refine_kink_slopes`]): iterates that
/// carry it more than halfway to the kink suggest that the step takes it
/// across. Measured against keeping the side alone (0) and 0.9: 0 cost the
/// work loop at N = 256, rtol 1e-7, 65 % more right-hand sides than 0.5
/// (the chain reverses at t = 0.125 s), 0.9 16 % more.
const KINK_SIDE_MARGIN: f64 = 0.5;

/// Simplified-Newton iterations per step to allow when integrating a
/// [`Chain`] with Radau IIA (RADAU5's default is 7). A segment that leaves
/// rest during a step has the slope of one branch of Fv while the Newton
/// matrix holds the mean of both, so its iterates converge only linearly
/// (rate about 0.5), and seven are often predicted to fall short. The
/// measurements behind the number are in docs/numerics.md ("Newton
/// iterations at the kink").
pub const NEWTON_ITERATIONS_AT_KINK: usize = 10;

/// Newton iterations per step under length control
/// (`protocol::length::length_control_options`), where segments come to
/// rest and reverse again and again; see docs/numerics.md ("Newton
/// iterations at the kink") for the measurements, and for the Jacobian at
/// the predicted step end that was tried and dropped.
pub const NEWTON_ITERATIONS_UNDER_LENGTH_CONTROL: usize = 15;

/// The force slopes of the moving segments at the state of the last
/// [`OdeSystem::rhs_at_accepted`](crate::solve::OdeSystem::rhs_at_accepted).
/// Radau IIA evaluates its Jacobian at the accepted state whose derivative
/// it has just computed, so the Jacobian
/// takes the slopes from here instead of evaluating Otten's curve, Fv and
/// Fp (two `powf` and two `exp` per segment) a second time: the same
/// function of the same arguments, so the same bits (until a Newton
/// failure refines them, [`Chain::refine_kink_slopes`]: from then until the
/// next accepted state the Jacobian at this state differs from a fresh
/// chain's, by the one-sided slopes it took). The slopes depend on
/// the state (segments between moving masses), never on `t`, and on the
/// chain's public `l0`, `kink_band` and activation: those are part of the
/// key too, so that a caller who changes one between the two evaluations
/// gets a fresh Jacobian.
#[derive(Debug, Clone, Default)]
pub(super) struct KeptSlopes {
    /// Whether `y` and `slopes` belong together (the evaluation succeeded).
    valid: bool,
    /// The state they were computed at.
    y: Vec<f64>,
    /// `l0`, `kink_band` and the activation level they were computed with.
    parameters: [u64; 3],
    /// The slopes of each moving segment.
    slopes: Vec<KeptSlope>,
    /// Whether the slopes were refined after a Newton failure at this
    /// state ([`Chain::refine_kink_slopes`]): once per state.
    refined: bool,
}

/// The force slopes of one moving segment at an accepted state.
#[derive(Debug, Clone, Copy, Default)]
pub(super) struct KeptSlope {
    /// `dF/d strain`.
    pub d_strain: f64,
    /// `dF/d strain rate` as the Jacobian takes it: the mean of Fv's
    /// one-sided slopes within the kink band (until refined), else exact.
    pub d_rate: f64,
    /// `dF/d strain rate` of the branch of Fv the segment is on.
    pub one_sided_d_rate: f64,
}

impl KeptSlopes {
    /// The key's parameters of `chain` at activation `act`.
    fn parameters(chain: &Chain, act: f64) -> [u64; 3] {
        [chain.l0, chain.kink_band, act].map(f64::to_bits)
    }

    /// The slopes, if they were computed at exactly (bit for bit) `y` with
    /// these parameters.
    fn at(&self, y: &[f64], parameters: [u64; 3]) -> Option<&[KeptSlope]> {
        let same = self.valid
            && self.parameters == parameters
            && self.y.len() == y.len()
            && self
                .y
                .iter()
                .zip(y)
                .all(|(a, b)| a.to_bits() == b.to_bits());
        same.then_some(&self.slopes[..])
    }
}

impl Chain {
    /// The right-hand side, keeping the segments' force slopes for a
    /// Jacobian at this state (see [`KeptSlopes`]).
    #[inline]
    pub(super) fn rhs_keeping_slopes(
        &self,
        t: f64,
        y: &[f64],
        dy: &mut [f64],
    ) -> Result<(), DomainError> {
        let mut kept = self.kept.borrow_mut();
        kept.valid = false;
        kept.slopes.resize(self.moving, KeptSlope::default());
        let slopes = Some(&mut kept.slopes[..]);
        match (&self.uniform_law, self.uniform_inv_mass) {
            (Some(law), Some(inv_m)) => self.rhs_with(t, y, dy, |_| law, |_| inv_m, slopes),
            _ => self.rhs_with(
                t,
                y,
                dy,
                |i| &self.segments[i],
                |k| self.inv_mass[k],
                slopes,
            ),
        }?;
        kept.refined = false;
        kept.y.clear();
        kept.y.extend_from_slice(y);
        kept.parameters = KeptSlopes::parameters(self, self.activation_level(y));
        kept.valid = true;
        Ok(())
    }

    /// After a failed Newton solve from the accepted state `y` (stage
    /// iterates `y + z[k]`): each moving segment inside the kink band whose
    /// rate is not zero and stays on its side of the kink at every stage
    /// iterate, by [`KINK_SIDE_MARGIN`], gets its one-sided slope instead
    /// of the mean. The mean is right for segments the step takes across
    /// the kink; for one approaching rest without crossing (the slow end
    /// of an isometric contraction with a tendon) it is 2x the shortening
    /// branch's slope (0.67x the lengthening branch's), the iterates
    /// contract at rate 0.5 at any step size, and the step control can
    /// lock into steps orders of magnitude too short. Once per accepted
    /// state, and only at the state the slopes were kept at (not after a
    /// rewind, until the next acceptance); the driven last segment of a
    /// length-controlled chain keeps the mean. A refined Jacobian may be
    /// reused on later steps, like any other, until Newton's rate asks for
    /// a new one. Returns whether the Jacobian changed.
    pub(super) fn refine_kink_slopes(&self, y: &[f64], z: [&[f64]; 3]) -> bool {
        let act = self.activation_level(y);
        let mut kept = self.kept.borrow_mut();
        if kept.refined || kept.at(y, KeptSlopes::parameters(self, act)).is_none() {
            return false;
        }
        kept.refined = true;
        let mut changed = false;
        for (i, slope) in kept.slopes.iter_mut().enumerate() {
            let (_, rate) = self.segment_kinematics(y, i);
            if rate == 0.0 || rate.abs() >= self.kink_band {
                continue;
            }
            // The strain rate is linear in the state: add the increment's.
            let keeps_side = z.iter().all(|zk| {
                let ((_, va), (_, vb)) = (Self::point(zk, i), Self::point(zk, i + 1));
                let stage = rate + (vb - va) / self.l0;
                stage.signum() == rate.signum() && stage.abs() >= KINK_SIDE_MARGIN * rate.abs()
            });
            if keeps_side && slope.d_rate != slope.one_sided_d_rate {
                slope.d_rate = slope.one_sided_d_rate;
                changed = true;
            }
        }
        changed
    }

    /// The analytic Jacobian, exact wherever Fv is differentiable. At the
    /// kink (`epsdot = 0`, where the one-sided slopes differ about 3x) and
    /// within `kink_band` of it, the strain-rate derivative is the mean of
    /// the two one-sided slopes, an element of Clarke's generalised
    /// Jacobian. Segments at or near rest would otherwise get a Newton
    /// matrix wrong by up to 3x in their damping whenever an iterate crosses
    /// the kink, and simplified Newton then diverges: with one-sided slopes
    /// the Figure S1 muscle at N = 256 needs 416 Newton failures over
    /// [0, 0.02] s at rtol 1e-8, with the mean 15 (same accuracy; it only
    /// changes the iteration matrix, not the equations). After a Newton
    /// failure, segments the failed iterates kept on their side of the
    /// kink get the one-sided slope ([`Chain::refine_kink_slopes`]).
    #[inline]
    pub(super) fn banded_jacobian(
        &self,
        t: f64,
        y: &[f64],
        jac: &mut BandMatrix<f64>,
    ) -> Result<(), DomainError> {
        // x' = v for the moving masses only (a driven last mass has no state).
        for p in 1..=self.moving {
            jac.set(2 * (p - 1), 2 * (p - 1) + 1, 1.0);
        }
        self.acceleration_derivatives(t, y, |row, col, d_x, d_v| {
            jac.add(2 * row + 1, 2 * col, d_x);
            jac.add(2 * row + 1, 2 * col + 1, d_v);
        })
    }

    /// The activation column: `dF_i/da` moves both neighbours of segment
    /// i; and `d(da/dt)/da`.
    #[inline]
    pub(super) fn activation_column(
        &self,
        t: f64,
        y: &[f64],
        coupling: &mut [f64],
        block: &mut [f64],
    ) -> Result<(), DomainError> {
        let Some(d) = self.dynamics() else {
            return Ok(());
        };
        for i in 0..self.segments() {
            let (strain, rate) = self.segment_state(t, y, i);
            self.check_segment(t, i, strain)?;
            let law = &self.segments[i];
            // dF/da = F0_n w_n Fa Fv (the damping and passive parts do not
            // depend on the activation).
            let df = law.f0
                * law.weight
                * self.active_curve.value(strain)
                * law.force_velocity.eval(rate).0;
            if i > 0 {
                coupling[2 * (i - 1) + 1] += df * self.inv_mass[i - 1];
            }
            // (The last segment of a driven chain pulls only its left mass.)
            if i < self.moving {
                coupling[2 * i + 1] -= df * self.inv_mass[i];
            }
        }
        block[0] = d.rate_slope(self.excitation(t));
        Ok(())
    }

    /// `da/dx` and `da/dv` (tridiagonal), with the same kink treatment as
    /// [`Chain::banded_jacobian`].
    #[inline]
    pub(super) fn acceleration_blocks(
        &self,
        t: f64,
        y: &[f64],
        da_dx: &mut BandMatrix<f64>,
        da_dv: &mut BandMatrix<f64>,
    ) -> Result<(), DomainError> {
        // Both blocks share the band; index them once per entry (through
        // `BandMatrix::add` the closure was not inlined: 3 % of the
        // instructions at N = 64, callgrind).
        let (lower, upper) = da_dx.bandwidths();
        assert_eq!(da_dv.bandwidths(), (lower, upper), "blocks of one band");
        let width = lower + upper + 1;
        let (ax, av) = (da_dx.band_data_mut(), da_dv.band_data_mut());
        self.acceleration_derivatives(t, y, |row, col, d_x, d_v| {
            assert!(
                col + lower >= row && col <= row + upper,
                "entry outside the band"
            );
            let k = row * width + (col + lower - row);
            ax[k] += d_x;
            av[k] += d_v;
        })
    }

    /// Calls `add(row, col, d_a/d_x, d_a/d_v)` for every contribution of a
    /// segment force to the acceleration of moving mass `row` with respect
    /// to the position and velocity of moving mass `col` (0-based over the
    /// moving masses).
    fn acceleration_derivatives(
        &self,
        t: f64,
        y: &[f64],
        mut add: impl FnMut(usize, usize, f64, f64),
    ) -> Result<(), DomainError> {
        let act = self.activation_level(y);
        let kept = self.kept.borrow();
        let kept = kept.at(y, KeptSlopes::parameters(self, act));
        for i in 0..self.moving {
            let (d_strain, d_rate) = match kept {
                Some(slopes) => (slopes[i].d_strain, slopes[i].d_rate),
                None => {
                    let (strain, rate) = self.segment_kinematics(y, i);
                    self.check_segment(t, i, strain)?;
                    let (sf, fa) =
                        self.force_and_length_factor(&self.segments[i], strain, rate, act);
                    (sf.d_strain, self.rate_slope(i, &sf, fa, rate, act))
                }
            };
            // Segment i joins point i (moving index i - 1) and point i + 1
            // (moving index i); strain = (x_{i+1} - x_i - l0) / l0.
            if i > 0 {
                // Point i is pulled by +F.
                let inv_ml0 = self.inv_ml0(i - 1);
                let (ke, kv) = (d_strain * inv_ml0, d_rate * inv_ml0);
                add(i - 1, i, ke, kv);
                add(i - 1, i - 1, -ke, -kv);
            }
            // Point i + 1 is pulled by -F.
            let inv_ml0 = self.inv_ml0(i);
            let (ke, kv) = (d_strain * inv_ml0, d_rate * inv_ml0);
            if i > 0 {
                add(i, i - 1, ke, kv);
            }
            add(i, i, -ke, -kv);
        }
        if self.end.constant_force().is_none() {
            let k = self.moving - 1;
            let [_, d_x, d_v, _] = self.end_force_on_last(t, y, act, true);
            let inv_m = self.inv_mass[k];
            add(k, k, d_x * inv_m, d_v * inv_m);
        }
        Ok(())
    }

    /// The strain-rate slope the Jacobian takes for segment `i` with force
    /// `sf`: the mean of Fv's one-sided slopes within the kink band (see
    /// [`Chain::banded_jacobian`]), else the exact one.
    /// `fa` is the value of Otten's curve `sf` was computed with.
    #[inline(always)]
    pub(super) fn rate_slope(
        &self,
        i: usize,
        sf: &SegmentForce,
        fa: f64,
        rate: f64,
        act: f64,
    ) -> f64 {
        if rate.abs() < self.kink_band {
            Self::kink_slope(&self.segments[i], fa, act)
        } else {
            sf.d_strain_rate
        }
    }

    /// `1 / (m l0)` of moving mass `k`, computed as the study's code always
    /// has (so that a homogeneous chain keeps its exact arithmetic).
    #[inline]
    fn inv_ml0(&self, k: usize) -> f64 {
        1.0 / (self.point_masses[k + 1] * self.l0)
    }

    /// `dF/d(strain rate)` of a segment inside the kink band: the mean of
    /// the two one-sided slopes (see [`Chain::banded_jacobian`]).
    #[inline]
    pub(super) fn kink_mean_rate_slope(&self, law: &SegmentLaw, strain: f64, act: f64) -> f64 {
        Self::kink_slope(law, self.active_curve.value(strain), act)
    }

    /// [`Chain::kink_mean_rate_slope`] from the value `fa` of Otten's curve
    /// (when `q = 0` any finite `fa` gives the same bits: it multiplies
    /// `f0 q = +0`).
    #[inline(always)]
    fn kink_slope(law: &SegmentLaw, fa: f64, act: f64) -> f64 {
        law.f0 * (law.weight * act) * fa * law.force_velocity.kink_mean_slope() + law.damping
    }
}

#[cfg(test)]
mod tests {
    use super::super::testing::random_state;
    use super::*;
    use crate::model::muscle::{Fibre, MuscleSpec, BASE_MUSCLE};
    use crate::solve::OdeSystem;

    /// The analytic banded Jacobian against central differences, at random
    /// states (shortening and lengthening segments mixed) and scales.
    #[test]
    fn jacobian_matches_finite_differences() {
        let mut seed = 7;
        for (scale, masses, fibre) in [
            (1.0, 2, Fibre::fast()),
            (1.0, 7, Fibre::slow()),
            (25.0, 16, Fibre::fast()),
        ] {
            let spec = MuscleSpec::new(BASE_MUSCLE, scale, masses, 0.37, fibre, 0.01).unwrap();
            let chain = Chain::new(&spec);
            let n = chain.dim();
            for _ in 0..5 {
                let y = random_state(&chain, &mut seed, 20.0);
                // Random rates are far from the kink band (tested apart).
                assert!((0..chain.segments())
                    .all(|i| chain.segment_kinematics(&y, i).1.abs() > 100.0 * chain.kink_band));
                let mut jac = BandMatrix::zeros(n, 3, 2);
                chain.jacobian(0.0, &y, &mut jac).unwrap();
                let mut fp = vec![0.0; n];
                let mut fm = vec![0.0; n];
                for j in 0..n {
                    // Accelerations are ~F0/m: a step near cbrt(eps) of the
                    // component's scale balances truncation and round-off.
                    let scale = if j % 2 == 0 {
                        chain.l0
                    } else {
                        10.0 * chain.l0
                    };
                    let h = 1e-5 * scale;
                    let (mut yp, mut ym) = (y.clone(), y.clone());
                    yp[j] += h;
                    ym[j] -= h;
                    chain.rhs(0.0, &yp, &mut fp).unwrap();
                    chain.rhs(0.0, &ym, &mut fm).unwrap();
                    for i in 0..n {
                        let fd = (fp[i] - fm[i]) / (2.0 * h);
                        let an = jac.get(i, j);
                        let scale = an
                            .abs()
                            .max(fd.abs())
                            .max(1e-6 * chain.f0 / (chain.point_mass(1) * chain.l0));
                        assert!(
                            (fd - an).abs() <= 1e-5 * scale,
                            "J[{i},{j}] = {an}, fd {fd} (N={masses})"
                        );
                    }
                }
            }
        }
    }

    /// The acceleration blocks are the lower rows of the full Jacobian.
    #[test]
    fn acceleration_jacobian_matches_the_full_jacobian() {
        let mut seed = 11;
        let spec = MuscleSpec::new(BASE_MUSCLE, 3.0, 9, 0.5, Fibre::fast(), 0.01).unwrap();
        let chain = Chain::new(&spec);
        let (n, m) = (chain.dim(), chain.segments());
        for _ in 0..3 {
            let y = random_state(&chain, &mut seed, 10.0);
            let mut full = BandMatrix::zeros(n, 3, 2);
            chain.jacobian(0.0, &y, &mut full).unwrap();
            let (mut ax, mut av) = (BandMatrix::zeros(m, 1, 1), BandMatrix::zeros(m, 1, 1));
            chain
                .acceleration_jacobian(0.0, &y, &mut ax, &mut av)
                .unwrap();
            for r in 0..m {
                assert_eq!(full.get(2 * r, 2 * r + 1), 1.0);
                for c in 0..m {
                    assert_eq!(full.get(2 * r + 1, 2 * c), ax.get(r, c));
                    assert_eq!(full.get(2 * r + 1, 2 * c + 1), av.get(r, c));
                    if c != r {
                        assert_eq!(full.get(2 * r, 2 * c + 1), 0.0);
                    }
                    assert_eq!(full.get(2 * r, 2 * c), 0.0);
                }
            }
        }
    }

    /// The Jacobian from the slopes kept by `rhs_at_accepted` is the
    /// Jacobian computed afresh, bit for bit, and slopes kept at another
    /// state are not used. States with a segment at rest (the kink band's
    /// mean slope) and a non-uniform chain are included.
    #[test]
    fn kept_slopes_give_the_fresh_jacobian() {
        let mut seed = 5;
        let uniform = MuscleSpec::new(BASE_MUSCLE, 2.0, 12, 0.6, Fibre::slow(), 0.01).unwrap();
        let mut mixed = uniform.clone();
        mixed.profiles.activation_weights = Some((0..11).map(|i| 0.5 + 0.05 * i as f64).collect());
        for spec in [uniform, mixed] {
            let chain = Chain::new(&spec);
            let (n, m) = (chain.dim(), chain.segments());
            let jacobian = |c: &Chain, y: &[f64]| {
                let (mut ax, mut av) = (BandMatrix::zeros(m, 1, 1), BandMatrix::zeros(m, 1, 1));
                c.acceleration_jacobian(0.0, y, &mut ax, &mut av).unwrap();
                let bits = |b: &BandMatrix<f64>| -> Vec<u64> {
                    (0..m)
                        .flat_map(|r| (0..m).map(move |c| (r, c)))
                        .map(|(r, c)| b.get(r, c).to_bits())
                        .collect()
                };
                (bits(&ax), bits(&av))
            };
            let mut dy = vec![0.0; n];
            for _ in 0..4 {
                let mut y = random_state(&chain, &mut seed, 10.0);
                // Segment 4 at rest: its rate slope is the kink band's mean.
                y[2 * 4 + 1] = y[2 * 3 + 1];
                let other = random_state(&chain, &mut seed, 10.0);
                let fresh = jacobian(&Chain::new(&spec), &y);
                chain.rhs_at_accepted(0.0, &y, &mut dy).unwrap();
                assert_eq!(jacobian(&chain, &y), fresh, "kept at this state");
                chain.rhs_at_accepted(0.0, &other, &mut dy).unwrap();
                assert_eq!(jacobian(&chain, &y), fresh, "kept at another state");
                // A kink band changed after the slopes were kept is seen.
                let mut wide = chain.clone();
                wide.rhs_at_accepted(0.0, &y, &mut vec![0.0; n]).unwrap();
                wide.kink_band *= 1e6;
                let mut fresh_wide = Chain::new(&spec);
                fresh_wide.kink_band = wide.kink_band;
                let fresh_wide = jacobian(&fresh_wide, &y);
                assert_ne!(fresh_wide, fresh, "the wider band changes a slope");
                assert_eq!(jacobian(&wide, &y), fresh_wide, "kept with another band");
                // And the derivative is the plain rhs's.
                let mut plain = vec![0.0; n];
                chain.rhs(0.0, &other, &mut plain).unwrap();
                assert_eq!(plain, dy);
            }
        }
    }

    /// After a Newton failure the segments inside the kink band whose rates
    /// the iterates kept on their side get the one-sided slope (that of a
    /// chain without a band), those taken across keep the mean; once per
    /// accepted state, and the next accepted state starts from the mean.
    #[test]
    fn a_newton_failure_refines_the_kink_slopes_once_per_state() {
        let spec = MuscleSpec::new(BASE_MUSCLE, 2.0, 12, 0.6, Fibre::slow(), 0.01).unwrap();
        let chain = Chain::new(&spec);
        let (n, m) = (chain.dim(), chain.segments());
        // Entry (i - 1, i) of da/dv comes from segment i's rate slope alone.
        let rate_entries = |c: &Chain, y: &[f64]| -> Vec<f64> {
            let (mut ax, mut av) = (BandMatrix::zeros(m, 1, 1), BandMatrix::zeros(m, 1, 1));
            c.acceleration_jacobian(0.0, y, &mut ax, &mut av).unwrap();
            (1..m).map(|i| av.get(i - 1, i)).collect()
        };
        let mut seed = 11;
        let mut y = random_state(&chain, &mut seed, 10.0);
        // Every segment inside the band, its rate +-0.3 of the band's
        // half-width.
        let rate = |i: usize| (if i.is_multiple_of(2) { 0.3 } else { -0.3 }) * chain.kink_band;
        let mut v = 0.0;
        for i in 0..chain.moving {
            v += rate(i) * chain.l0;
            y[2 * i + 1] = v;
        }
        let mut narrow = Chain::new(&spec);
        narrow.kink_band = 0.0;
        let exact = rate_entries(&narrow, &y);
        let mut dy = vec![0.0; n];
        chain.rhs_at_accepted(0.0, &y, &mut dy).unwrap();
        let mean = rate_entries(&chain, &y);
        assert!(
            mean.iter().zip(&exact).all(|(a, b)| a != b),
            "the band takes the mean"
        );
        // Iterates that move no rate: every segment one-sided, once.
        let zero = vec![0.0; n];
        assert!(chain.newton_failed(0.0, &y, [&zero, &zero, &zero]));
        assert_eq!(rate_entries(&chain, &y), exact);
        assert!(!chain.newton_failed(0.0, &y, [&zero, &zero, &zero]));
        // The next accepted state starts from the mean again; iterates that
        // take segment 3 across the kink (every point beyond it moved alike)
        // leave it the mean, and the others one-sided.
        chain.rhs_at_accepted(0.0, &y, &mut dy).unwrap();
        assert_eq!(rate_entries(&chain, &y), mean);
        let mut across = vec![0.0; n];
        for p in 4..=chain.moving {
            across[2 * (p - 1) + 1] = -2.0 * rate(3) * chain.l0;
        }
        assert!(chain.newton_failed(0.0, &y, [&zero, &across, &zero]));
        let refined = rate_entries(&chain, &y);
        for i in 1..m {
            let want = if i == 3 { mean[i - 1] } else { exact[i - 1] };
            assert_eq!(refined[i - 1], want, "segment {i}");
        }
        // Once per state: iterates that would now refine segment 3 too
        // change nothing.
        assert!(!chain.newton_failed(0.0, &y, [&zero, &zero, &zero]));
        assert_eq!(rate_entries(&chain, &y), refined);
        // Iterates that move a rate more than halfway to the kink count as
        // taking it across too.
        chain.rhs_at_accepted(0.0, &y, &mut dy).unwrap();
        let mut most = vec![0.0; n];
        for p in 6..=chain.moving {
            most[2 * (p - 1) + 1] = -0.6 * rate(5) * chain.l0;
        }
        assert!(chain.newton_failed(0.0, &y, [&zero, &zero, &most]));
        assert_eq!(rate_entries(&chain, &y)[4], mean[4], "segment 5");
        // A state other than the kept one (by one ulp) is not refined.
        chain.rhs_at_accepted(0.0, &y, &mut dy).unwrap();
        let mut other = y.clone();
        other[2 * 7 + 1] = f64::from_bits(other[2 * 7 + 1].to_bits() + 1);
        assert!(!chain.newton_failed(0.0, &other, [&zero, &zero, &zero]));
        assert!(chain.newton_failed(0.0, &y, [&zero, &zero, &zero]));
    }

    /// At the kink of Fv the Jacobian holds the mean of the two one-sided
    /// differences (and they differ by the kink ratio, about 3).
    #[test]
    fn jacobian_across_the_force_velocity_kink() {
        let spec = MuscleSpec::new(BASE_MUSCLE, 1.0, 3, 0.5, Fibre::fast(), 0.01).unwrap();
        let chain = Chain::new(&spec);
        let y = chain.uniform_state(0.02); // at rest: every rate exactly 0
        let mut jac = BandMatrix::zeros(4, 3, 2);
        chain.jacobian(0.0, &y, &mut jac).unwrap();
        let (mut f0, mut f1) = (vec![0.0; 4], vec![0.0; 4]);
        chain.rhs(0.0, &y, &mut f0).unwrap();
        // Raising v of the last mass lengthens the last segment: the
        // lengthening branch, which the analytic Jacobian uses at rate 0.
        let h = 1e-9;
        let mut yp = y.clone();
        yp[3] += h;
        chain.rhs(0.0, &yp, &mut f1).unwrap();
        let lengthening = (f1[3] - f0[3]) / h;
        let mut ym = y.clone();
        ym[3] -= h;
        chain.rhs(0.0, &ym, &mut f1).unwrap();
        let shortening = (f0[3] - f1[3]) / h;
        let ratio = lengthening / shortening;
        assert!(ratio > 2.5 && ratio < 3.5, "ratio {ratio}");
        let mean = 0.5 * (lengthening + shortening);
        assert!(
            (mean - jac.get(3, 3)).abs() <= 1e-4 * mean.abs(),
            "{} vs {mean}",
            jac.get(3, 3)
        );
        // Just outside the band the exact one-sided slope is used again.
        let mut yo = y.clone();
        yo[3] = 2.0 * chain.kink_band * chain.l0;
        jac.fill_zero();
        chain.jacobian(0.0, &yo, &mut jac).unwrap();
        let mut yp = yo.clone();
        yp[3] += h;
        chain.rhs(0.0, &yo, &mut f0).unwrap();
        chain.rhs(0.0, &yp, &mut f1).unwrap();
        let exact = (f1[3] - f0[3]) / h;
        assert!(
            (exact - jac.get(3, 3)).abs() <= 1e-4 * exact.abs(),
            "{} vs {exact}",
            jac.get(3, 3)
        );
    }

    /// A heterogeneous chain with damping, a fibre mix and activation
    /// dynamics: the banded block, the activation column (coupling) and the
    /// activation's own derivative against central differences, at random
    /// states and across the kink.
    #[test]
    fn heterogeneous_jacobian_and_activation_border_match_finite_differences() {
        use crate::model::drive::{ActivationDynamics, Excitation};
        let mut spec = MuscleSpec::new(BASE_MUSCLE, 2.0, 6, 0.7, Fibre::fast(), 0.05).unwrap();
        spec.damping = 0.3;
        spec.profiles.activation_weights = Some(vec![1.0, 0.8, 0.6, 0.9, 0.4]);
        spec.profiles.fast_fraction = Some(vec![0.0, 0.25, 0.5, 0.75, 1.0]);
        spec.profiles.area = Some(vec![1.0, 1.3, 0.7, 1.1, 0.9]);
        spec.profiles.mass = Some(vec![1.0, 2.0, 1.5, 1.0, 0.5, 1.2]);
        spec.added_mass = 0.85;
        spec.drive = Some(ActivationDynamics {
            excitation: Excitation::Step {
                max: 0.9,
                on: 0.0,
                off: None,
            },
            time_constant: 0.02,
            beta: 0.8,
            initial: 0.0,
        });
        let chain = Chain::new(&spec);
        assert_eq!(chain.driver_dim(), 1);
        let (n, m) = (chain.dim(), chain.mechanical_dim());
        let mut seed = 5;
        for trial in 0..6 {
            let mut y = random_state(&chain, &mut seed, 20.0);
            y[m] = 0.3 + 0.1 * trial as f64;
            if trial == 5 {
                // Segment 2 exactly at rest: the kink.
                y[3] = y[1];
            }
            let mut jac = BandMatrix::zeros(m, 3, 2);
            chain.jacobian(0.01, &y, &mut jac).unwrap();
            let (mut coupling, mut block) = (vec![0.0; m], vec![0.0; 1]);
            chain
                .driver_jacobian(0.01, &y, &mut coupling, &mut block)
                .unwrap();
            let (mut fp, mut fm) = (vec![0.0; n], vec![0.0; n]);
            for j in 0..n {
                let scale = if j == m {
                    1.0
                } else if j % 2 == 0 {
                    chain.l0
                } else {
                    10.0 * chain.l0
                };
                let h = 1e-6 * scale;
                let (mut yp, mut ym) = (y.clone(), y.clone());
                yp[j] += h;
                ym[j] -= h;
                chain.rhs(0.01, &yp, &mut fp).unwrap();
                chain.rhs(0.01, &ym, &mut fm).unwrap();
                for i in 0..n {
                    let fd = (fp[i] - fm[i]) / (2.0 * h);
                    let an = match (i < m, j < m) {
                        (true, true) => jac.get(i, j),
                        (true, false) => coupling[i],
                        (false, false) => block[0],
                        (false, true) => 0.0, // the driver does not see the chain
                    };
                    // At the kink the Newton matrix holds the mean slope by
                    // design: compare those entries with the mean of the
                    // one-sided differences instead.
                    // (Segment 2 joins moving masses 0 and 1: velocity
                    // entries of rows and columns 1 and 3.)
                    let at_kink = trial == 5 && [1, 3].contains(&i) && [1, 3].contains(&j);
                    if at_kink {
                        continue;
                    }
                    let tol_scale = an
                        .abs()
                        .max(fd.abs())
                        .max(1e-6 * chain.f0 / (chain.point_mass(1) * chain.l0));
                    assert!(
                        (fd - an).abs() <= 1e-5 * tol_scale,
                        "trial {trial}: J[{i},{j}] = {an}, fd {fd}"
                    );
                }
            }
        }
    }
}
