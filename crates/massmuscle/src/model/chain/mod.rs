//! The chain of point masses (docs/model.md section 4) as an [`OdeSystem`],
//! built from values: the per-segment laws ([`SegmentLaw`]), the shared
//! force-length curves, what activates it (a constant, or
//! [`ActivationDynamics`] driven by an excitation) and what holds its free
//! end ([`EndCondition`]).
//!
//! Mass 1 is fixed at x = 0; masses 2..N move. The state interleaves the
//! position and velocity of each moving mass, `[x2, v2, x3, v3, ..., xN,
//! vN]`, so the Jacobian is banded with 3 sub- and 2 super-diagonals and a
//! linear solve costs O(N). With activation dynamics the activation `a`
//! follows as one trailing *driver* state ([`OdeSystem::driver_dim`]): it
//! does not depend on the chain, so the Newton systems stay banded (and
//! half-size) with a one-column border.
//!
//! Sign convention: x grows from the fixed mass towards the free end;
//! shortening is a negative strain rate; segment forces are tensile
//! (positive pulls neighbouring masses together); the external force `Fe`
//! pulls the free end away from the fixed one.
//!
//! Where each part lives: this file holds the [`Chain`] type, its
//! kinematics, segment forces and right-hand side (the hot path) and the
//! [`OdeSystem`] implementation; `build.rs` constructs a chain from a
//! [`MuscleSpec`](super::muscle::MuscleSpec); `jacobian.rs` holds the
//! banded Jacobian, the kink band's slopes and the slopes kept from the
//! right-hand side; `energy.rs` the work quadratures and energies;
//! `end_condition.rs` the chain's side of its [`EndCondition`].

mod build;
mod end_condition;
mod energy;
mod jacobian;

pub use jacobian::{
    KINK_BAND_RELATIVE, NEWTON_ITERATIONS_AT_KINK, NEWTON_ITERATIONS_UNDER_LENGTH_CONTROL,
};

use super::drive::{ActivationDynamics, Piece};
use super::ends::{EndCondition, MotionPiece};
use super::laws::{ForceLengthLaw, PassiveLaw, SegmentLaw};
use crate::solve::{BandMatrix, Bandwidth, DomainError, OdeSystem};
use std::cell::{Cell, RefCell};

/// Force of one segment and its partial derivatives.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SegmentForce {
    /// Tensile force, N.
    pub force: f64,
    /// Active (contractile element) part, N.
    pub active: f64,
    /// Passive (parallel elastic) part, N.
    pub passive: f64,
    /// Parallel damping part, N.
    pub damping: f64,
    /// dF / d(strain), N.
    pub d_strain: f64,
    /// dF / d(strain rate), N s.
    pub d_strain_rate: f64,
}

/// Index of the quadrature outputs of [`Chain`].
pub mod work {
    /// Work done on the masses by the contractile elements, J.
    pub const ACTIVE: usize = 0;
    /// Work done on the masses by the parallel elastic elements, J.
    pub const PASSIVE: usize = 1;
    /// Work done on the free end by the external force, J.
    pub const LOAD: usize = 2;
    /// Work done on the masses by the parallel dampers, J (never positive).
    pub const DAMPING: usize = 3;
    /// Number of work quadratures.
    pub const COUNT: usize = 4;
    /// Work done by the muscle on the driven point (the free end under a
    /// load, the prescribed point, or the tendon's far end), J:
    /// `W = - integral F_end v_point dt` (docs/model.md 11).
    pub const ON_DRIVEN_POINT: usize = 4;
    /// Metabolic energy (docs/model.md 12), J.
    pub const METABOLIC: usize = 5;
    /// Number of quadratures when the chain integrates its energy.
    pub const TOTAL: usize = 6;
}

/// What sets the activation of the segments.
#[derive(Debug, Clone, PartialEq)]
pub enum ActivationSource {
    /// A constant activation `q` (the study); no extra state.
    Constant(f64),
    /// Activation dynamics: `a` is the last state variable.
    Dynamic(ActivationDynamics),
}

/// The ODE system of one muscle.
#[derive(Debug, Clone)]
pub struct Chain {
    /// Number of point masses `N`.
    pub masses: usize,
    /// Optimal segment length, m.
    pub l0: f64,
    /// Maximum isometric force of the muscle `sigma0 A`, N.
    pub f0: f64,
    /// What activates the segments.
    pub activation: ActivationSource,
    /// What holds the free end.
    pub end: EndCondition,
    /// Half-width of the band around the Fv kink, in s^-1, inside which the
    /// Jacobian uses the mean of the two one-sided slopes (see
    /// [`Chain::jacobian`](OdeSystem::jacobian); after a Newton failure,
    /// the one-sided slope where the iterates stayed on their side).
    pub kink_band: f64,
    /// Integrate the work terms as quadratures (see [`work`]).
    pub energy_accounting: bool,
    /// Number of moving masses: `N - 1`, or `N - 2` when the last mass is
    /// driven.
    moving: usize,
    segments: Vec<SegmentLaw>,
    /// The law every segment shares, if they all do.
    uniform_law: Option<SegmentLaw>,
    /// The inverse mass every moving mass shares, if they all do.
    uniform_inv_mass: Option<f64>,
    /// Mass of each point, the fixed one first, kg.
    point_masses: Vec<f64>,
    /// `1 / m` of each moving mass (index p - 1 for point p).
    inv_mass: Vec<f64>,
    active_curve: ForceLengthLaw,
    passive_curve: PassiveLaw,
    /// The excitation on the current interval between breakpoints, set by
    /// the protocol's event loop ([`Chain::enter_piece`]).
    piece: Cell<Piece>,
    /// The prescribed strain path on the current interval (length control).
    motion: Cell<MotionPiece>,
    /// The segments' force slopes at the last accepted state, for the
    /// Jacobian there (see `jacobian.rs`).
    kept: RefCell<jacobian::KeptSlopes>,
}

impl Chain {
    /// Number of segments, `N - 1` (also the number of moving masses).
    pub fn segments(&self) -> usize {
        self.masses - 1
    }

    /// The law of segment `i` (0-based).
    pub fn segment_law(&self, i: usize) -> &SegmentLaw {
        &self.segments[i]
    }

    /// Mass of point `p` (0 = the fixed mass), kg.
    pub fn point_mass(&self, p: usize) -> f64 {
        self.point_masses[p]
    }

    /// Number of moving masses (masses 2..N, or 2..N-1 when the last is
    /// driven).
    #[inline]
    pub fn moving(&self) -> usize {
        self.moving
    }

    /// Length of the mechanical part of the state, `2 * moving()`:
    /// positions and velocities; the activation (if a state) follows.
    #[inline]
    pub fn mechanical_dim(&self) -> usize {
        2 * self.moving
    }

    /// Activation dynamics, if the activation is a state.
    pub fn dynamics(&self) -> Option<&ActivationDynamics> {
        match &self.activation {
            ActivationSource::Constant(_) => None,
            ActivationSource::Dynamic(d) => Some(d),
        }
    }

    /// Selects the excitation and motion pieces that start at `t` (a
    /// breakpoint or the initial time): until the next call, `u` and the
    /// prescribed strain follow those pieces.
    pub fn enter_piece(&self, t: f64) {
        if let Some(d) = self.dynamics() {
            self.piece.set(d.excitation.piece(t));
        }
        if let Some(p) = self.end.path() {
            self.motion.set(p.piece(t));
        }
    }

    /// Puts the excitation alone on `piece` (the motion keeps its piece):
    /// the right-hand side on either side of one excitation edge, for the
    /// sensitivities' jump conditions. The next [`Chain::enter_piece`]
    /// undoes it.
    pub fn set_excitation_piece(&self, piece: Piece) {
        self.piece.set(piece);
    }

    /// The first breakpoint of the excitation or the prescribed motion
    /// strictly after `t`.
    pub fn next_breakpoint(&self, t: f64) -> Option<f64> {
        let u = self
            .dynamics()
            .and_then(|d| d.excitation.next_breakpoint(t));
        let e = self.end.path().and_then(|p| p.next_breakpoint(t));
        match (u, e) {
            (Some(a), Some(b)) => Some(a.min(b)),
            (a, b) => a.or(b),
        }
    }

    /// Position, velocity and acceleration of the driven point at `t`
    /// (length control only; NaN otherwise).
    #[inline]
    pub fn driven_point(&self, t: f64) -> (f64, f64, f64) {
        self.end.driven_point(&self.motion.get(), t)
    }

    /// The excitation at `t` on the current piece (the constant activation
    /// when there are no dynamics).
    #[inline]
    pub fn excitation(&self, t: f64) -> f64 {
        self.piece.get().at(t)
    }

    /// The activation in state `y`.
    #[inline]
    pub fn activation_level(&self, y: &[f64]) -> f64 {
        match &self.activation {
            ActivationSource::Constant(q) => *q,
            ActivationSource::Dynamic(_) => y[self.mechanical_dim()],
        }
    }

    /// Position and velocity of point `p` (0 = the fixed mass) at `t`:
    /// from the state, or the prescribed motion for a driven last mass.
    #[inline]
    fn point_at(&self, t: f64, y: &[f64], p: usize) -> (f64, f64) {
        if p > self.moving {
            let (x, v, _) = self.driven_point(t);
            (x, v)
        } else {
            Self::point(y, p)
        }
    }

    /// Position and velocity of a point in the state (0 = the fixed mass).
    #[inline]
    fn point(y: &[f64], p: usize) -> (f64, f64) {
        if p == 0 {
            (0.0, 0.0)
        } else {
            (y[2 * (p - 1)], y[2 * (p - 1) + 1])
        }
    }

    /// Strain and strain rate of a segment from its length `dx` and the
    /// rate `dv` at which it grows: the one formula every caller uses (so
    /// that the energy, the Jacobian and the right-hand side see the same
    /// bits).
    #[inline(always)]
    pub(crate) fn strain_and_rate(dx: f64, dv: f64, l0: f64) -> (f64, f64) {
        ((dx - l0) / l0, dv / l0)
    }

    /// Strain and strain rate of any segment `i` (0-based: between points
    /// i and i + 1) at time `t`.
    #[inline]
    pub fn segment_state(&self, t: f64, y: &[f64], i: usize) -> (f64, f64) {
        let (xa, va) = self.point_at(t, y, i);
        let (xb, vb) = self.point_at(t, y, i + 1);
        Self::strain_and_rate(xb - xa, vb - va, self.l0)
    }

    /// Strain and strain rate of segment `i` whose both ends are in the
    /// state (`i < moving()`; every segment unless the last mass is driven).
    #[inline]
    pub fn segment_kinematics(&self, y: &[f64], i: usize) -> (f64, f64) {
        let (xa, va) = Self::point(y, i);
        let (xb, vb) = Self::point(y, i + 1);
        Self::strain_and_rate(xb - xa, vb - va, self.l0)
    }

    /// Force of segment `i` at a strain (> -1), strain rate and activation.
    /// Always inlined: it is the inner loop of the right-hand side, and a
    /// call per segment cost 14 % more instructions (callgrind, N = 1024).
    #[inline(always)]
    pub fn segment_force(
        &self,
        i: usize,
        strain: f64,
        strain_rate: f64,
        activation: f64,
    ) -> SegmentForce {
        self.force_of(&self.segments[i], strain, strain_rate, activation)
    }

    /// Force of a segment with law `law` (see [`Chain::segment_force`]).
    #[inline(always)]
    fn force_of(
        &self,
        law: &SegmentLaw,
        strain: f64,
        strain_rate: f64,
        activation: f64,
    ) -> SegmentForce {
        self.force_and_length_factor(law, strain, strain_rate, activation)
            .0
    }

    /// [`Chain::force_of`] and the value of Otten's curve it used (0 for an
    /// unactivated segment, which skips it), for the kink band's slope.
    #[inline(always)]
    fn force_and_length_factor(
        &self,
        law: &SegmentLaw,
        strain: f64,
        strain_rate: f64,
        activation: f64,
    ) -> (SegmentForce, f64) {
        let q = law.weight * activation;
        // An unactivated segment (a passive phase before the first burst,
        // a zero activation weight) skips Otten's curve and Fv: two powf and
        // an exp per segment, about a third of the right-hand side. The
        // result is the same bits, every active term being a product by
        // q = 0.
        let ((fa, dfa), (fv, dfv)) = if q == 0.0 {
            ((0.0, 0.0), (0.0, 0.0))
        } else {
            (
                self.active_curve.eval(strain),
                law.force_velocity.eval(strain_rate),
            )
        };
        let (fp, dfp) = self.passive_curve.eval(strain);
        let f0 = law.f0;
        let mut sf = SegmentForce {
            force: f0 * (q * fa * fv + fp),
            active: f0 * q * fa * fv,
            passive: f0 * fp,
            damping: 0.0,
            d_strain: f0 * (q * dfa * fv + dfp),
            d_strain_rate: f0 * q * fa * dfv,
        };
        if law.damping != 0.0 {
            sf.damping = law.damping * strain_rate;
            sf.force += sf.damping;
            sf.d_strain_rate += law.damping;
        }
        (sf, fa)
    }

    /// Forces of every segment in state `y` at `t`.
    pub fn segment_forces(&self, t: f64, y: &[f64]) -> Vec<SegmentForce> {
        let a = self.activation_level(y);
        (0..self.segments())
            .map(|i| {
                let (e, r) = self.segment_state(t, y, i);
                self.segment_force(i, e, r, a)
            })
            .collect()
    }

    fn check_segment(&self, t: f64, i: usize, strain: f64) -> Result<(), DomainError> {
        if strain > -1.0 {
            Ok(())
        } else {
            Err(DomainError {
                message: format!(
                    "segment {} (between masses {} and {}) has collapsed: strain {strain:.6} <= -1 at t = {t:.9e} s",
                    i + 1,
                    i + 1,
                    i + 2
                ),
            })
        }
    }

    /// Muscle length `L = x_N - x_1` (the last moving mass's position;
    /// use [`Chain::muscle_length`] when the last mass may be driven), m.
    pub fn length(&self, y: &[f64]) -> f64 {
        y[self.mechanical_dim() - 2]
    }

    /// Velocity of the last moving mass, m/s.
    pub fn end_velocity(&self, y: &[f64]) -> f64 {
        y[self.mechanical_dim() - 1]
    }

    /// Muscle length `x_N - x_1` at `t`, m.
    pub fn muscle_length(&self, t: f64, y: &[f64]) -> f64 {
        self.point_at(t, y, self.masses - 1).0
    }

    /// Velocity of mass N at `t`, m/s.
    pub fn muscle_end_velocity(&self, t: f64, y: &[f64]) -> f64 {
        self.point_at(t, y, self.masses - 1).1
    }

    /// The force at the fixed end, `Fs(1)`, N.
    pub fn fixed_end_force(&self, t: f64, y: &[f64]) -> f64 {
        let (e, r) = self.segment_state(t, y, 0);
        self.segment_force(0, e, r, self.activation_level(y)).force
    }

    /// Most negative segment strain and its segment (0-based) at `t`.
    pub fn min_strain(&self, t: f64, y: &[f64]) -> (f64, usize) {
        (0..self.segments())
            .map(|i| (self.segment_state(t, y, i).0, i))
            .fold((f64::INFINITY, 0), |a, b| if b.0 < a.0 { b } else { a })
    }
}

impl Chain {
    /// The right-hand side with the segment laws and inverse masses given
    /// by index (see [`OdeSystem::rhs`]).
    #[inline(always)]
    fn rhs_with<'a>(
        &'a self,
        t: f64,
        y: &[f64],
        dy: &mut [f64],
        law: impl Fn(usize) -> &'a SegmentLaw,
        inv_mass: impl Fn(usize) -> f64,
        mut keep: Option<&mut [jacobian::KeptSlope]>,
    ) -> Result<(), DomainError> {
        let act = self.activation_level(y);
        let moving = 2 * self.moving;
        let (ym, dym) = (&y[..moving], &mut dy[..moving]);
        for (d, s) in dym.chunks_exact_mut(2).zip(ym.chunks_exact(2)) {
            d[0] = s[1];
            d[1] = 0.0;
        }
        // Walk the segments carrying the point shared with the previous
        // one (point 0 is fixed); the same arithmetic as
        // `segment_kinematics`, each point read once.
        let (l0, mut a) = (self.l0, (0.0, 0.0));
        for (i, b) in ym.chunks_exact(2).enumerate() {
            let ((xa, va), (xb, vb)) = (a, (b[0], b[1]));
            a = (xb, vb);
            let (strain, rate) = Self::strain_and_rate(xb - xa, vb - va, l0);
            self.check_segment(t, i, strain)?;
            let (sf, fa) = self.force_and_length_factor(law(i), strain, rate, act);
            if let Some(slopes) = keep.as_deref_mut() {
                slopes[i] = jacobian::KeptSlope {
                    d_strain: sf.d_strain,
                    d_rate: self.rate_slope(i, &sf, fa, rate, act),
                    one_sided_d_rate: sf.d_strain_rate,
                };
            }
            let force = sf.force;
            // Tension pulls point i towards +x and point i + 1 towards -x.
            if i > 0 {
                dym[2 * (i - 1) + 1] += force * inv_mass(i - 1);
            }
            dym[2 * i + 1] -= force * inv_mass(i);
        }
        let last = self.mechanical_dim() - 1;
        if self.end.drives_last_mass() {
            let (strain, _) = self.segment_state(t, y, self.moving);
            self.check_segment(t, self.moving, strain)?;
        }
        self.end.check_domain(self, t, y)?;
        let end_force = self.end_force_on_last(t, y, act, false)[0];
        dy[last] += end_force * inv_mass(self.moving - 1);
        if let Some(d) = self.dynamics() {
            dy[last + 1] = d.rate(self.excitation(t), act);
        }
        Ok(())
    }
}

impl crate::solve::Piecewise for Chain {
    fn next_breakpoint(&self, t: f64) -> Option<f64> {
        Chain::next_breakpoint(self, t)
    }
    fn enter_piece(&self, t: f64) {
        Chain::enter_piece(self, t)
    }
    fn input(&self, t: f64) -> f64 {
        self.excitation(t)
    }
}

impl OdeSystem for Chain {
    fn dim(&self) -> usize {
        self.mechanical_dim() + self.driver_dim()
    }

    fn bandwidth(&self) -> Bandwidth {
        Bandwidth { lower: 3, upper: 2 }
    }

    fn driver_dim(&self) -> usize {
        match self.activation {
            ActivationSource::Constant(_) => 0,
            ActivationSource::Dynamic(_) => 1,
        }
    }

    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        match (&self.uniform_law, self.uniform_inv_mass) {
            // A homogeneous chain: one law and one mass for all, held in
            // registers through the loop (per-segment lookups cost 6 %
            // more instructions at N = 1024, callgrind).
            (Some(law), Some(inv_m)) => self.rhs_with(t, y, dy, |_| law, |_| inv_m, None),
            _ => self.rhs_with(t, y, dy, |i| &self.segments[i], |k| self.inv_mass[k], None),
        }
    }

    /// [`OdeSystem::rhs`], keeping the segments' force slopes for a
    /// Jacobian at this state (`jacobian.rs`).
    fn rhs_at_accepted(&self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        self.rhs_keeping_slopes(t, y, dy)
    }

    /// The one-sided slope of Fv for the segments near the kink whose
    /// rates the failed iterates kept on their side of it (`jacobian.rs`).
    fn newton_failed(&self, _t: f64, y: &[f64], z: [&[f64]; 3]) -> bool {
        self.refine_kink_slopes(y, z)
    }

    /// The analytic Jacobian (`jacobian.rs`), with the mean slope of Fv at
    /// and near its kink (refined after a Newton failure).
    fn jacobian(&self, t: f64, y: &[f64], jac: &mut BandMatrix<f64>) -> Result<(), DomainError> {
        self.banded_jacobian(t, y, jac)
    }

    /// The activation column and `d(da/dt)/da` (`jacobian.rs`).
    fn driver_jacobian(
        &self,
        t: f64,
        y: &[f64],
        coupling: &mut [f64],
        block: &mut [f64],
    ) -> Result<(), DomainError> {
        self.activation_column(t, y, coupling, block)
    }

    fn second_order_bandwidth(&self) -> Option<Bandwidth> {
        Some(Bandwidth { lower: 1, upper: 1 })
    }

    /// `da/dx` and `da/dv`, tridiagonal (`jacobian.rs`).
    fn acceleration_jacobian(
        &self,
        t: f64,
        y: &[f64],
        da_dx: &mut BandMatrix<f64>,
        da_dv: &mut BandMatrix<f64>,
    ) -> Result<(), DomainError> {
        self.acceleration_blocks(t, y, da_dx, da_dv)
    }

    fn quadrature_dim(&self) -> usize {
        if self.energy_accounting {
            work::TOTAL
        } else {
            0
        }
    }

    /// The integrands of the work terms of [`work`] (`energy.rs`).
    fn quadrature(&self, t: f64, y: &[f64], g: &mut [f64]) {
        self.work_rates(t, y, g)
    }
}

/// Shared by the tests of the chain's parts.
#[cfg(test)]
mod testing {
    use super::Chain;

    fn lcg(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        ((*seed >> 11) as f64) / ((1u64 << 53) as f64)
    }

    pub(super) fn random_state(chain: &Chain, seed: &mut u64, rate_scale: f64) -> Vec<f64> {
        let mut y = chain.uniform_state(0.0);
        let mut x = 0.0;
        for p in 1..chain.masses {
            x += chain.l0 * (1.0 + 0.6 * (lcg(seed) - 0.5));
            y[2 * (p - 1)] = x;
            y[2 * (p - 1) + 1] = rate_scale * chain.l0 * (lcg(seed) - 0.6) * p as f64;
        }
        y
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::model::muscle::{Fibre, MuscleSpec, BASE_MUSCLE};

    #[test]
    fn collapsed_segment_is_a_domain_error_naming_it() {
        let spec = MuscleSpec::new(BASE_MUSCLE, 1.0, 4, 1.0, Fibre::fast(), 0.01).unwrap();
        let chain = Chain::new(&spec);
        let mut y = chain.uniform_state(0.0);
        y[2] = y[0] - 1e-6; // point 2 behind point 1: segment 2 collapsed
        let mut dy = vec![0.0; 6];
        let err = chain.rhs(0.5, &y, &mut dy).unwrap_err();
        assert!(err.message.contains("segment 2"), "{}", err.message);
        assert!(err.message.contains("t = 5.0"), "{}", err.message);
    }
}
