//! Radau IIA of order 5 (three-stage collocation at the Radau points), after
//! Hairer and Wanner, *Solving Ordinary Differential Equations II*, section
//! IV.8, and their RADAU5 code: simplified Newton iterations on the stage
//! increments, transformed so that each iteration solves one real and one
//! complex banded system of the size of the ODE; an embedded order-3 error
//! estimate filtered through `(gamma/h I - J)^-1` (stiffly accurate);
//! Gustafsson's predictive step-size controller; Jacobian and LU reuse; a
//! continuous (dense) output of order 3 from the collocation polynomial.
//!
//! The control decisions RADAU5 lets its user tune have named options in
//! [`RadauOptions`], with the values Hairer and Wanner recommend as their
//! defaults: the tolerances, the first and the largest step, the Newton
//! iterations allowed (`NIT`) and their stopping tolerance (`FNEWT`), the
//! safety factor, the Jacobian reuse (`THET`), the step ratios that keep
//! the LU factors (`QUOT1`, `QUOT2`) and that bound a change of step
//! (`FACL`, `FACR`), and the predictive controller. What RADAU5 fixes
//! stays fixed here (the constants in `fixed`): a Newton contraction rate
//! of 0.99 counts as divergence, a failed Newton solve halves the step (or
//! cuts it as its rate predicts), so does a singular iteration matrix, a
//! rejected first step is cut tenfold, the predictive controller's error
//! is floored at 0.01, and the starting step (when `h_initial` is `None`)
//! comes from Hairer, Norsett and Wanner's heuristic. Two departures from
//! RADAU5's Newton handling: a first step whose Newton solve fails is cut
//! tenfold too (see `StepController::newton_failure_cut`), and a Newton
//! failure with a Jacobian at the current state lets the system revise
//! that Jacobian ([`OdeSystem::newton_failed`]) before the retry.
//!
//! The integrator's state is kept in parts, each with the decisions about
//! it: the validated options (`Settings`), the Jacobian and LU reuse
//! (`JacobianPolicy`, with the Newton rate it is decided on, and
//! `NewtonMonitor` for one solve), the step-size controller
//! (`StepController`), the start of the last step for a rewind
//! (`PreviousStep`), the dense output (`DenseOutput`), the quadratures'
//! error control (`QuadratureControl`) and the work arrays of an attempt
//! (`StageWork`).

use super::newton::{LinearAlgebra, NewtonMatrices};
use super::{Cancel, DomainError, OdeSystem, SolverError};
use num_complex::Complex64;
use serde::{Deserialize, Serialize};

const UROUND: f64 = f64::EPSILON;

/// Options of the Radau IIA integrator. Tolerances are the user's: they are
/// mapped internally as in RADAU5 (`rtol' = 0.1 rtol^(2/3)`, `atol'` in the
/// same proportion), because the error estimate is of lower order than the
/// method.
#[derive(Debug, Clone)]
pub struct RadauOptions {
    /// Relative tolerance.
    pub rtol: f64,
    /// Absolute tolerance per component (length 1: the same for all).
    pub atol: Vec<f64>,
    /// First step to try; estimated from the initial derivatives if `None`.
    pub h_initial: Option<f64>,
    /// Largest step allowed.
    pub h_max: f64,
    /// Accepted steps allowed before giving up.
    pub max_steps: usize,
    /// Newton iterations allowed per step (RADAU5's `NIT`, 7).
    pub max_newton_iterations: usize,
    /// Safety factor of the step-size controller (0.9).
    pub safety: f64,
    /// Keep the Jacobian when the Newton contraction rate is below this
    /// (RADAU5's `THET`, 0.001).
    pub jacobian_reuse_theta: f64,
    /// Keep the LU factors (and the step) when the proposed step ratio lies
    /// in `[lo, hi]` (RADAU5's `QUOT1`, `QUOT2`: 1 and 1.2).
    pub keep_step_ratio: (f64, f64),
    /// Bounds on `h_new / h` (RADAU5's `1/FACL`, `1/FACR`: 0.2 and 8).
    pub step_ratio_bounds: (f64, f64),
    /// Use Gustafsson's predictive controller (RADAU5's default).
    pub predictive_controller: bool,
    /// Absolute tolerances of the quadratures (length 1: the same for all;
    /// an infinite entry leaves that quadrature out) to put them under
    /// error control, as CVODES's `CVodeSetQuadErrCon` does; `None` (the
    /// default): they ride along. Under control, a step is accepted only
    /// when the quadratures' own error estimate (the RADAU5 estimate of a
    /// component the state does not feed back on) passes as well, so a
    /// metric that is a quadrature follows `rtol`. Mind kinks: each step
    /// across a kink of a controlled integrand tends to fail the test, so
    /// an integrand with kinks everywhere (a rate clipped at zero in every
    /// segment, met all the time near rest) makes the steps crawl, while a
    /// few kinks (one segment's) cost a few rejections.
    pub quadrature_atol: Option<Vec<f64>>,
    /// Hold the error estimate to a tighter tolerance where it lives in
    /// moderately stiff components, in which Radau IIA's order drops to its
    /// stage order and RADAU5's tolerance mapping would let the error
    /// through (default: on; see `Radau5::order_reduction_factor`). The
    /// length-controlled protocols turn it off: their metrics are
    /// quadratures under their own control, and it costs them a quarter
    /// more right-hand sides for no gain in accuracy per cost.
    pub order_reduction_control: bool,
    /// Layout of the Newton systems: the second-order reduction when the
    /// system declares it (default), the plain band, or dense.
    pub linear_algebra: LinearAlgebra,
    /// Polled before every step attempt: once set, [`Radau5::step`] fails
    /// with [`SolverError::Cancelled`].
    pub cancel: Option<Cancel>,
    /// Stopping tolerance of the Newton iterations relative to the error
    /// test (RADAU5's `FNEWT`): an iteration has converged when its
    /// predicted error, scaled by the error weights, is below it. `None`
    /// (the default): RADAU5's `max(10 uround / rtol', min(0.03,
    /// sqrt(rtol')))` of the mapped `rtol'`. A value must be finite and
    /// above `uround / rtol'` (RADAU5's range check; [`Radau5::new`]
    /// panics otherwise).
    pub newton_tolerance: Option<f64>,
}

impl Default for RadauOptions {
    fn default() -> Self {
        Self {
            rtol: 1e-6,
            atol: vec![1e-6],
            h_initial: None,
            h_max: f64::INFINITY,
            max_steps: 1_000_000,
            max_newton_iterations: 7,
            safety: 0.9,
            jacobian_reuse_theta: 0.001,
            keep_step_ratio: (1.0, 1.2),
            step_ratio_bounds: (0.2, 8.0),
            predictive_controller: true,
            quadrature_atol: None,
            order_reduction_control: true,
            linear_algebra: LinearAlgebra::Auto,
            newton_tolerance: None,
            cancel: None,
        }
    }
}

/// Counters a numerical analyst asks for.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
pub struct SolverStats {
    /// Accepted steps.
    pub steps: usize,
    /// Rejected steps (error test failed, or Newton did not converge).
    pub rejected_steps: usize,
    /// Of the rejections, those caused by Newton failures.
    pub newton_failures: usize,
    /// Right-hand-side evaluations.
    pub rhs_evals: usize,
    /// Jacobian evaluations.
    pub jacobian_evals: usize,
    /// LU factorisations (each is one real plus one complex banded LU).
    pub lu_decompositions: usize,
    /// Newton iterations (each solves one real and one complex system).
    pub newton_iterations: usize,
}

impl SolverStats {
    /// Adds another run's counters (for protocols that run many integrations).
    pub fn accumulate(&mut self, other: &SolverStats) {
        self.steps += other.steps;
        self.rejected_steps += other.rejected_steps;
        self.newton_failures += other.newton_failures;
        self.rhs_evals += other.rhs_evals;
        self.jacobian_evals += other.jacobian_evals;
        self.lu_decompositions += other.lu_decompositions;
        self.newton_iterations += other.newton_iterations;
    }
}

/// The Radau IIA (s = 3) coefficients, the transformation that block-
/// diagonalises `A^-1`, and the error-estimate weights, all derived from
/// the nodes at construction (and checked against the closed forms in the
/// tests).
#[derive(Debug, Clone)]
pub(crate) struct Tableau {
    pub c: [f64; 3],
    pub a: [[f64; 3]; 3],
    /// Real eigenvalue of `A^-1`.
    pub gamma: f64,
    /// Complex eigenvalues of `A^-1`: `alpha +- i beta`.
    pub alpha: f64,
    pub beta: f64,
    /// `T^-1 A^-1 T = [[gamma,0,0],[0,alpha,-beta],[0,beta,alpha]]`.
    pub t: [[f64; 3]; 3],
    pub ti: [[f64; 3]; 3],
    /// Error estimate: `err = (gamma/h - J)^-1 (f0 + sum_j dd_j z_j / h)`.
    pub dd: [f64; 3],
}

fn inverse3(m: &[[f64; 3]; 3]) -> [[f64; 3]; 3] {
    let det = m[0][0] * (m[1][1] * m[2][2] - m[1][2] * m[2][1])
        - m[0][1] * (m[1][0] * m[2][2] - m[1][2] * m[2][0])
        + m[0][2] * (m[1][0] * m[2][1] - m[1][1] * m[2][0]);
    let mut inv = [[0.0; 3]; 3];
    for (i, row) in inv.iter_mut().enumerate() {
        for (j, entry) in row.iter_mut().enumerate() {
            // Cofactor C_ji / det.
            let (r0, r1) = ((j + 1) % 3, (j + 2) % 3);
            let (c0, c1) = ((i + 1) % 3, (i + 2) % 3);
            *entry = (m[r0][c0] * m[r1][c1] - m[r0][c1] * m[r1][c0]) / det;
        }
    }
    inv
}

fn cross<T>(a: [T; 3], b: [T; 3]) -> [T; 3]
where
    T: Copy + std::ops::Mul<Output = T> + std::ops::Sub<Output = T>,
{
    [
        a[1] * b[2] - a[2] * b[1],
        a[2] * b[0] - a[0] * b[2],
        a[0] * b[1] - a[1] * b[0],
    ]
}

impl Tableau {
    pub fn new() -> Self {
        let s6 = 6.0f64.sqrt();
        let c = [(4.0 - s6) / 10.0, (4.0 + s6) / 10.0, 1.0];
        let a = [
            [
                (88.0 - 7.0 * s6) / 360.0,
                (296.0 - 169.0 * s6) / 1800.0,
                (-2.0 + 3.0 * s6) / 225.0,
            ],
            [
                (296.0 + 169.0 * s6) / 1800.0,
                (88.0 + 7.0 * s6) / 360.0,
                (-2.0 - 3.0 * s6) / 225.0,
            ],
            [(16.0 - s6) / 36.0, (16.0 + s6) / 36.0, 1.0 / 9.0],
        ];
        let ainv = inverse3(&a);
        // Eigenvalues of A (closed forms of the cubic's roots), inverted.
        let (c81, c9) = (81.0f64.cbrt(), 9.0f64.cbrt());
        let gamma = 30.0 / (6.0 + c81 - c9);
        let (ar, ai) = ((12.0 - c81 + c9) / 60.0, (c81 + c9) * 3.0f64.sqrt() / 60.0);
        let norm = ar * ar + ai * ai;
        let (alpha, beta) = (ar / norm, ai / norm);

        // Real eigenvector: null vector of A^-1 - gamma I from two rows.
        let shifted = |row: usize, lambda: f64| {
            let mut r = ainv[row];
            r[row] -= lambda;
            r
        };
        let v = cross(shifted(0, gamma), shifted(1, gamma));
        // Complex eigenvector for alpha + i beta.
        let lambda = Complex64::new(alpha, beta);
        let crow = |row: usize| {
            let mut r = ainv[row].map(|x| Complex64::new(x, 0.0));
            r[row] -= lambda;
            r
        };
        let w = cross(crow(0), crow(1));
        // Columns: v, Re w, -Im w (see the module tests for the identity).
        let t = [
            [v[0], w[0].re, -w[0].im],
            [v[1], w[1].re, -w[1].im],
            [v[2], w[2].re, -w[2].im],
        ];
        let ti = inverse3(&t);

        // Embedded order-3 formula: yhat - y = h (gamma0 f0 + sum e_i f(Y_i))
        // with gamma0 = 1/gamma, sum e_i = -gamma0, sum e_i c_i = 0,
        // sum e_i c_i^2 = 0 (so that yhat has order 3). Solve that Vandermonde
        // system, then express h f(Y_i) = (A^-1 z)_i and divide by gamma0.
        let gamma0 = 1.0 / gamma;
        let vand = [
            [1.0, 1.0, 1.0],
            [c[0], c[1], c[2]],
            [c[0] * c[0], c[1] * c[1], c[2] * c[2]],
        ];
        let vinv = inverse3(&vand);
        let rhs = [-gamma0, 0.0, 0.0];
        let e: [f64; 3] = std::array::from_fn(|i| (0..3).map(|k| vinv[i][k] * rhs[k]).sum());
        let dd: [f64; 3] =
            std::array::from_fn(|j| (0..3).map(|i| e[i] / gamma0 * ainv[i][j]).sum());
        Self {
            c,
            a,
            gamma,
            alpha,
            beta,
            t,
            ti,
            dd,
        }
    }
}

/// `out = a + b` element by element (a stage's state `y + z_k`).
#[inline]
fn sum_into(out: &mut [f64], a: &[f64], b: &[f64]) {
    for ((o, x), y) in out.iter_mut().zip(a).zip(b) {
        *o = x + y;
    }
}

/// The first `n` entries of three stage vectors, as slices of one length
/// (so that indexing them in a loop to `n` needs no bounds checks).
#[inline]
fn stages(v: &[Vec<f64>; 3], n: usize) -> [&[f64]; 3] {
    let [a, b, c] = v;
    [&a[..n], &b[..n], &c[..n]]
}

/// [`stages`], mutable.
#[inline]
fn stages_mut(v: &mut [Vec<f64>; 3], n: usize) -> [&mut [f64]; 3] {
    let [a, b, c] = v;
    [&mut a[..n], &mut b[..n], &mut c[..n]]
}

/// Rms norm of `v / scale`.
#[inline]
fn scaled_rms(v: &[f64], scale: &[f64]) -> f64 {
    let sum: f64 = v.iter().zip(scale).map(|(x, s)| (x / s) * (x / s)).sum();
    (sum / v.len().max(1) as f64).sqrt()
}

/// RADAU5's fixed constants: the control decisions that have no option
/// (RADAU5 has none for them either; see the module docs).
mod fixed {
    /// A Newton contraction rate at or above this is divergence: the
    /// attempt gives up and halves the step.
    pub const DIVERGENT_RATE: f64 = 0.99;
    /// The cut of `h` when Newton diverges or fails without a prediction.
    pub const NEWTON_FAILURE_CUT: f64 = 0.5;
    /// The cut of `h` when the iteration matrix is singular.
    pub const SINGULAR_CUT: f64 = 0.5;
    /// The cut of `h` when the very first step (a guessed size) is
    /// rejected by the error test or its Newton iteration fails.
    pub const FIRST_REJECTION_CUT: f64 = 0.1;
    /// The floor of the error kept for the predictive controller.
    pub const ERR_ACC_FLOOR: f64 = 1e-2;
}

/// [`RadauOptions`] validated once, in the form the integrator reads them:
/// the tolerances mapped as in RADAU5 and the Newton stopping tolerance
/// resolved. (The step-size controller's, the Jacobian policy's and the
/// quadratures' options go to those parts.)
struct Settings {
    /// The user's relative tolerance.
    rtol_user: f64,
    /// RADAU5's mapped relative tolerance `rtol' = 0.1 rtol^(2/3)`.
    rtol: f64,
    /// The mapped absolute tolerances, one per component.
    atol: Vec<f64>,
    /// The Newton stopping tolerance (RADAU5's `FNEWT`).
    fnewt: f64,
    /// See [`RadauOptions::h_initial`].
    h_initial: Option<f64>,
    /// See [`RadauOptions::h_max`].
    h_max: f64,
    /// See [`RadauOptions::max_steps`].
    max_steps: usize,
    /// See [`RadauOptions::max_newton_iterations`].
    max_newton_iterations: usize,
    /// See [`RadauOptions::order_reduction_control`].
    order_reduction_control: bool,
    /// See [`RadauOptions::cancel`].
    cancel: Option<Cancel>,
}

impl Settings {
    /// Checks `opts` for a system of `n` unknowns and maps the tolerances.
    /// Panics on options no run can use (an `atol` of the wrong length, a
    /// Newton tolerance out of range), as these are the caller's mistakes.
    fn validate(opts: &RadauOptions, n: usize) -> Self {
        assert!(
            opts.atol.len() == 1 || opts.atol.len() == n,
            "atol must have length 1 or dim"
        );
        // RADAU5's tolerance mapping.
        let rtol = 0.1 * opts.rtol.powf(2.0 / 3.0);
        let atol: Vec<f64> = (0..n)
            .map(|i| {
                let a = if opts.atol.len() == 1 {
                    opts.atol[0]
                } else {
                    opts.atol[i]
                };
                rtol * a / opts.rtol
            })
            .collect();
        let fnewt = match opts.newton_tolerance {
            Some(fnewt) => {
                assert!(
                    fnewt.is_finite() && fnewt > UROUND / rtol,
                    "newton_tolerance must be finite and above uround / rtol' = {:e}, got {fnewt}",
                    UROUND / rtol
                );
                fnewt
            }
            None => default_newton_tolerance(rtol),
        };
        Self {
            rtol_user: opts.rtol,
            rtol,
            atol,
            fnewt,
            h_initial: opts.h_initial,
            h_max: opts.h_max,
            max_steps: opts.max_steps,
            max_newton_iterations: opts.max_newton_iterations,
            order_reduction_control: opts.order_reduction_control,
            cancel: opts.cancel.clone(),
        }
    }
}

/// RADAU5's default `FNEWT` for the mapped relative tolerance `rtol'`:
/// `max(10 uround / rtol', min(0.03, sqrt(rtol')))`.
fn default_newton_tolerance(rtol: f64) -> f64 {
    (10.0 * UROUND / rtol).max(0.03f64.min(rtol.sqrt()))
}

/// When to evaluate a new Jacobian and when to refactorise the iteration
/// matrices: RADAU5's `CALJAC` / `CALHES` decisions, in the spirit of
/// diffsol's Jacobian-update policy. A Jacobian is kept across steps
/// while Newton contracts fast (rate `theta` at most
/// [`RadauOptions::jacobian_reuse_theta`]); the LU factors are kept with
/// the step size while the proposed step ratio stays in
/// [`RadauOptions::keep_step_ratio`]. The Newton rate estimates live
/// here too, since they decide the reuse.
struct JacobianPolicy {
    /// RADAU5's `THET`.
    reuse_theta: f64,
    /// RADAU5's `QUOT1`, `QUOT2`.
    keep_step_ratio: (f64, f64),
    /// The Jacobian in hand was evaluated at the current state.
    current: bool,
    /// A new Jacobian is asked for before the next attempt.
    wanted: bool,
    /// The step size the LU factors are for (NaN: none usable).
    lu_h: f64,
    /// The Newton contraction rate of the last solve.
    theta: f64,
    /// RADAU5's `FACCON`: the rate factor `theta / (1 - theta)` carried
    /// from one Newton solve to the next.
    faccon: f64,
}

impl JacobianPolicy {
    fn new(opts: &RadauOptions) -> Self {
        Self {
            reuse_theta: opts.jacobian_reuse_theta,
            keep_step_ratio: opts.keep_step_ratio,
            current: false,
            wanted: true,
            lu_h: f64::NAN,
            theta: 0.0,
            faccon: 1.0,
        }
    }

    /// Whether the next attempt evaluates a new Jacobian.
    fn needs_jacobian(&self) -> bool {
        self.wanted && !self.current
    }

    /// A Jacobian was evaluated at the current state; the factors of the
    /// old one are of no use.
    fn jacobian_evaluated(&mut self) {
        self.current = true;
        self.wanted = false;
        self.lu_h = f64::NAN;
    }

    /// Whether the iteration matrices must be factorised for step `h`.
    fn needs_factorisation(&self, h: f64) -> bool {
        self.lu_h != h
    }

    /// A factorisation for `h` was tried; usable if it `succeeded`.
    fn factorised(&mut self, h: f64, succeeded: bool) {
        self.lu_h = if succeeded { h } else { f64::NAN };
    }

    /// The state moved (a step accepted, or undone): the Jacobian in hand
    /// is no longer at it.
    fn state_moved(&mut self) {
        self.current = false;
    }

    /// An attempt failed (Newton, or the error test): a fresh Jacobian,
    /// unless the one in hand is already at this state.
    fn attempt_failed(&mut self) {
        if !self.current {
            self.wanted = true;
        }
    }

    /// The system revised its Jacobian at this state (after a Newton
    /// failure, [`OdeSystem::newton_failed`]): evaluate it again.
    fn revised(&mut self) {
        self.current = false;
        self.wanted = true;
    }

    /// A restart across a discontinuity: a fresh Jacobian before the next
    /// step.
    fn restarted(&mut self) {
        self.current = false;
        self.wanted = true;
    }

    /// After a step `h` was accepted and `h_new` proposed: whether the next
    /// step keeps `h` and with it the factorised matrices. A slow Newton
    /// asks for a new Jacobian, and then the step changes anyway.
    fn keeps_step(&mut self, h: f64, h_new: f64) -> bool {
        if self.theta <= self.reuse_theta {
            let qt = h_new / h;
            let (lo, hi) = self.keep_step_ratio;
            (lo..=hi).contains(&qt)
        } else {
            self.wanted = true;
            false
        }
    }

    /// Before a Newton solve: RADAU5's starting rate estimates.
    fn newton_started(&mut self) {
        self.faccon = self.faccon.max(UROUND).powf(0.8);
        self.theta = self.theta.abs();
    }
}

/// What one iteration of the simplified Newton solve tells.
enum NewtonProgress {
    /// Iterate on.
    Continue,
    /// Converged (the predicted error is below `FNEWT`).
    Converged,
    /// Give up: convergence is predicted too slow or the iteration
    /// diverges; cut `h` by this factor.
    GiveUp(f64),
}

/// RADAU5's convergence monitor of one simplified Newton solve: from the
/// norms of successive increments it estimates the contraction rate
/// (into the [`JacobianPolicy`]), predicts whether the iteration will
/// converge within the iterations left, and says when it has converged.
struct NewtonMonitor {
    /// RADAU5's `NIT`.
    max_iterations: usize,
    /// RADAU5's `FNEWT`.
    fnewt: f64,
    /// Iterations done.
    iterations: usize,
    /// The norm of the previous increment (floored at `uround`).
    dyno_old: f64,
    /// The previous ratio of successive increment norms.
    thq_old: f64,
}

impl NewtonMonitor {
    fn new(max_iterations: usize, fnewt: f64) -> Self {
        Self {
            max_iterations,
            fnewt,
            iterations: 0,
            dyno_old: 0.0,
            thq_old: 0.0,
        }
    }

    /// Whether another iteration is allowed.
    fn may_iterate(&self) -> bool {
        self.iterations < self.max_iterations
    }

    /// Takes note of an iteration whose increment has the scaled norm
    /// `dyno`.
    fn iterated(&mut self, dyno: f64, policy: &mut JacobianPolicy) -> NewtonProgress {
        self.iterations += 1;
        let (newt, nit) = (self.iterations, self.max_iterations);
        if newt > 1 && newt < nit {
            let thq = dyno / self.dyno_old;
            policy.theta = if newt == 2 {
                thq
            } else {
                (thq * self.thq_old).sqrt()
            };
            self.thq_old = thq;
            if policy.theta < fixed::DIVERGENT_RATE {
                policy.faccon = policy.theta / (1.0 - policy.theta);
                let remaining = (nit - 1 - newt) as i32;
                let dyth = policy.faccon * dyno * policy.theta.powi(remaining) / self.fnewt;
                if dyth >= 1.0 {
                    // Predicted not to converge in time: cut the step now.
                    let qnewt = dyth.clamp(1e-4, 20.0);
                    return NewtonProgress::GiveUp(
                        0.8 * qnewt.powf(-1.0 / (4.0 + remaining as f64)),
                    );
                }
            } else {
                return NewtonProgress::GiveUp(fixed::NEWTON_FAILURE_CUT);
            }
        }
        if !dyno.is_finite() {
            return NewtonProgress::GiveUp(fixed::NEWTON_FAILURE_CUT);
        }
        self.dyno_old = dyno.max(UROUND);
        if policy.faccon * dyno <= self.fnewt {
            NewtonProgress::Converged
        } else {
            NewtonProgress::Continue
        }
    }
}

/// Gustafsson's predictive step-size controller, as in RADAU5: the next
/// step from the error of this one (order-4 estimate), with the safety
/// factor lowered when Newton needed many iterations, and after an
/// acceptance the prediction from the last two accepted steps.
struct StepController {
    /// See [`RadauOptions::safety`].
    safety: f64,
    /// RADAU5's `CFAC = safety (1 + 2 NIT)`.
    cfac: f64,
    /// See [`RadauOptions::max_newton_iterations`].
    max_newton_iterations: usize,
    /// Bounds on `h / h_new` (RADAU5's `FACR`, `FACL`).
    quot_bounds: (f64, f64),
    /// See [`RadauOptions::predictive_controller`].
    predictive: bool,
    /// The last accepted step (RADAU5's `HACC`).
    h_acc: f64,
    /// Its error, floored (RADAU5's `ERRACC`).
    err_acc: f64,
    /// No step accepted since the start (or the last restart).
    first: bool,
    /// The last attempt failed.
    rejected_last: bool,
}

impl StepController {
    fn new(opts: &RadauOptions) -> Self {
        let (ratio_min, ratio_max) = opts.step_ratio_bounds;
        let nit = opts.max_newton_iterations;
        Self {
            safety: opts.safety,
            cfac: opts.safety * (1 + 2 * nit) as f64,
            max_newton_iterations: nit,
            quot_bounds: (1.0 / ratio_max, 1.0 / ratio_min),
            predictive: opts.predictive_controller,
            h_acc: 0.0,
            err_acc: fixed::ERR_ACC_FLOOR,
            first: true,
            rejected_last: false,
        }
    }

    /// The next step after step `h` with the scaled error `err`, solved in
    /// `newton_iterations`, with `steps_taken` accepted before it.
    fn propose(&self, h: f64, err: f64, newton_iterations: usize, steps_taken: usize) -> f64 {
        let safe = self.safety;
        let (quot_min, quot_max) = self.quot_bounds;
        let fac = safe.min(self.cfac / (newton_iterations + 2 * self.max_newton_iterations) as f64);
        let mut quot = (err.powf(0.25) / fac).clamp(quot_min, quot_max);
        if err < 1.0 && self.predictive && steps_taken >= 1 {
            let facgus = (self.h_acc / h) * (err * err / self.err_acc).powf(0.25) / safe;
            quot = quot.max(facgus.clamp(quot_min, quot_max));
        }
        h / quot
    }

    /// Step `h` with error `err` was accepted: the predictive history.
    fn accepted(&mut self, h: f64, err: f64) {
        self.first = false;
        self.h_acc = h;
        self.err_acc = err.max(fixed::ERR_ACC_FLOOR);
    }

    /// The step after an accepted `h`: the proposed `h_new` within
    /// `h_max`, and no longer than `h` right after a failed attempt.
    fn next_after_acceptance(&mut self, h: f64, h_new: f64, h_max: f64) -> f64 {
        let mut h_new = h_new.min(h_max);
        if self.rejected_last {
            h_new = h_new.min(h);
        }
        self.rejected_last = false;
        h_new
    }

    /// The step after `h` failed the error test: the proposed `h_new`, or
    /// a tenth of `h` on the very first step, whose size was a guess.
    fn rejected(&mut self, h: f64, h_new: f64) -> f64 {
        self.rejected_last = true;
        if self.first {
            fixed::FIRST_REJECTION_CUT * h
        } else {
            h_new
        }
    }

    /// The factor on `h` after Newton failed with the proposed `cut`: on
    /// the very first step of a run or of a restart, whose size was a
    /// guess, at least tenfold (as RADAU5 cuts a first step that fails the
    /// error test). A first step too long for Newton is usually too long
    /// by orders of magnitude (the chain at rest sits on Fv's kink, and
    /// Newton converges only for `h` near the stiffest segment's time
    /// scale), and the mild cuts the rate predicts (0.6-0.8) took 6
    /// attempts at N = 16 and 20 at N = 1024 to get there; a step cut too
    /// far costs little (the step after the one accepted next may grow
    /// eightfold).
    fn newton_failure_cut(&self, cut: f64) -> f64 {
        if self.first {
            cut.min(fixed::FIRST_REJECTION_CUT)
        } else {
            cut
        }
    }

    /// An attempt failed before its error test (a singular matrix, Newton).
    fn attempt_failed(&mut self) {
        self.rejected_last = true;
    }

    /// Whether a failing error estimate is refiltered once (on the first
    /// step and after a failed attempt, as Hairer and Wanner do).
    fn refilters_failing_estimate(&self) -> bool {
        self.first || self.rejected_last
    }

    /// A restart: the first step's rules again, no predictive history.
    fn restarted(&mut self) {
        self.first = true;
        self.err_acc = fixed::ERR_ACC_FLOOR;
    }
}

/// The start of the last accepted step, kept so that the step can be
/// undone once ([`Radau5::rewind`]).
struct PreviousStep {
    t: f64,
    y: Vec<f64>,
    f: Vec<f64>,
    quad: Vec<f64>,
    /// Whether the step can be undone (once, and not across a restart).
    can_rewind: bool,
}

impl PreviousStep {
    fn new(t0: f64, y0: &[f64], f0: Vec<f64>, nq: usize) -> Self {
        Self {
            t: t0,
            y: y0.to_vec(),
            f: f0,
            quad: vec![0.0; nq],
            can_rewind: false,
        }
    }

    /// Keeps the start `(t, y, f, quad)` of the step about to be accepted.
    fn save(&mut self, t: f64, y: &[f64], f: &[f64], quad: &[f64]) {
        self.t = t;
        self.y.copy_from_slice(y);
        self.f.copy_from_slice(f);
        self.quad.copy_from_slice(quad);
        self.can_rewind = true;
    }
}

/// The dense output: the collocation polynomial of the last accepted
/// step, of order 3, in Newton form through `s = 0, c2 - 1, c1 - 1, -1`
/// (`s` in units of the step from its end).
struct DenseOutput {
    coefficients: [Vec<f64>; 4],
    /// Whether there is a polynomial (not before the first step, nor
    /// after a restart).
    valid: bool,
    /// The end of the step it is for.
    t: f64,
    /// The step's size.
    h: f64,
}

impl DenseOutput {
    fn new(n: usize, t0: f64) -> Self {
        Self {
            coefficients: std::array::from_fn(|_| vec![0.0; n]),
            valid: false,
            t: t0,
            h: 1.0,
        }
    }

    /// Moves `y` to the end of the step, `y + z_3`, and fits the
    /// polynomial through the stages `y + z_k` (one pass over the
    /// vectors); `c` are the nodes.
    fn advance_and_fit(&mut self, y: &mut [f64], z: &[Vec<f64>; 3], c: &[f64; 3], n: usize) {
        let (c1, c2) = (c[0], c[1]);
        let [zs1, zs2, zs3] = stages(z, n);
        let [k0, k1, k2, k3] = &mut self.coefficients;
        let (k0, k1, k2, k3) = (&mut k0[..n], &mut k1[..n], &mut k2[..n], &mut k3[..n]);
        let y = &mut y[..n];
        for i in 0..n {
            let (z1, z2, z3) = (zs1[i], zs2[i], zs3[i]);
            y[i] += z3;
            // Newton divided differences through s = 0, c2-1, c1-1, -1.
            let ak1 = (z2 - z3) / (c2 - 1.0);
            let ak = (z1 - z2) / (c1 - c2);
            let acont3 = (ak - z1 / c1) / c2;
            let ak2 = (ak - ak1) / (c1 - 1.0);
            k0[i] = y[i];
            k1[i] = ak1;
            k2[i] = ak2;
            k3[i] = ak2 - acont3;
        }
    }

    /// The polynomial now stands for the step of size `h` ending at `t`.
    fn fitted(&mut self, t: f64, h: f64) {
        self.t = t;
        self.h = h;
        self.valid = true;
    }

    /// The polynomial at `t` into `out` (`y`, the current state, when
    /// there is none).
    fn evaluate(&self, c: &[f64; 3], y: &[f64], t: f64, out: &mut [f64]) {
        if !self.valid {
            out.copy_from_slice(y);
            return;
        }
        let s = (t - self.t) / self.h;
        let (c1m1, c2m1) = (c[0] - 1.0, c[1] - 1.0);
        let n = out.len();
        let [c0, c1, c2, c3] = &self.coefficients;
        let (c0, c1, c2, c3) = (&c0[..n], &c1[..n], &c2[..n], &c3[..n]);
        for (i, o) in out.iter_mut().enumerate() {
            *o = c0[i] + s * (c1[i] + (s - c2m1) * (c2[i] + (s - c1m1) * c3[i]));
        }
    }
}

/// The quadratures under error control ([`RadauOptions::quadrature_atol`]):
/// their integrands at the stages of the current attempt and at the start
/// of the step, and their mapped tolerances. Not under control (`atol`
/// empty), only `riding` is used.
struct QuadratureControl {
    /// One stage's integrands when the quadratures ride along.
    riding: Vec<f64>,
    /// The integrands at the three stages of the current attempt.
    stage: [Vec<f64>; 3],
    /// The integrands at the start of the step, when `g0_valid`.
    g0: Vec<f64>,
    g0_valid: bool,
    /// The mapped absolute tolerances (an infinite one leaves that
    /// quadrature out); empty when not controlled.
    atol: Vec<f64>,
}

impl QuadratureControl {
    /// The internal tolerances of `nq` quadratures from the user's
    /// `quadrature_atol`, mapped like the state's (`rtol' atol / rtol`).
    fn mapped_tolerances(
        quadrature_atol: Option<&[f64]>,
        nq: usize,
        settings: &Settings,
    ) -> Vec<f64> {
        if let Some(a) = quadrature_atol {
            assert!(
                a.len() == 1 || a.len() == nq,
                "quadrature_atol must have length 1 or quadrature_dim"
            );
        }
        let (rtol, rtol_user) = (settings.rtol, settings.rtol_user);
        match quadrature_atol {
            Some(a) if nq > 0 => (0..nq)
                .map(|j| rtol * if a.len() == 1 { a[0] } else { a[j] } / rtol_user)
                .collect(),
            _ => Vec::new(),
        }
    }

    /// For `nq` quadratures, under control where `atol` (from
    /// [`Self::mapped_tolerances`]) is not empty.
    fn new(atol: Vec<f64>, nq: usize) -> Self {
        let controlled = atol.len();
        Self {
            riding: vec![0.0; nq],
            stage: std::array::from_fn(|_| vec![0.0; controlled]),
            g0: vec![0.0; controlled],
            g0_valid: false,
            atol,
        }
    }

    fn is_controlled(&self) -> bool {
        !self.atol.is_empty()
    }

    /// The RMS of the scaled error estimates `(h / gamma) (g0 + dd.zq / h)`
    /// of the controlled quadratures `quad`, from the stage integrands.
    fn scaled_error(&self, tab: &Tableau, h: f64, rtol: f64, quad: &[f64]) -> f64 {
        let (mut sum, mut controlled) = (0.0, 0usize);
        for j in 0..self.atol.len() {
            if self.atol[j].is_infinite() {
                continue;
            }
            controlled += 1;
            let g = [self.stage[0][j], self.stage[1][j], self.stage[2][j]];
            let dd_zq: f64 = (0..3)
                .map(|k| {
                    tab.dd[k] * h * (tab.a[k][0] * g[0] + tab.a[k][1] * g[1] + tab.a[k][2] * g[2])
                })
                .sum();
            let e = (h / tab.gamma) * (self.g0[j] + dd_zq / h);
            let scal = self.atol[j] + rtol * quad[j].abs();
            sum += (e / scal).powi(2);
        }
        (sum / controlled.max(1) as f64).sqrt()
    }

    /// Adds the accepted step `h` to `quad` from the stage integrands
    /// already known from the error test, and keeps the last stage (the
    /// end of the step) as the next step's `g0`.
    fn integrate_controlled(&mut self, tab: &Tableau, h: f64, quad: &mut [f64]) {
        for k in 0..3 {
            for (q, g) in quad.iter_mut().zip(&self.stage[k]) {
                *q += h * tab.a[2][k] * g;
            }
        }
        let [_, _, end] = &self.stage;
        self.g0.copy_from_slice(end);
        self.g0_valid = true;
    }
}

/// The work arrays of one step attempt.
struct StageWork {
    /// The stage increments `z_k` (stage states `y + z_k`).
    z: [Vec<f64>; 3],
    /// `z` transformed by `T^-1`.
    w: [Vec<f64>; 3],
    /// `f` at the stages.
    fz: [Vec<f64>; 3],
    /// The real and complex Newton increments (the error estimate also
    /// goes through `dw_real`).
    dw_real: Vec<f64>,
    dw_complex: Vec<Complex64>,
    scratch: Vec<f64>,
    scratch2: Vec<f64>,
}

impl StageWork {
    fn new(n: usize) -> Self {
        Self {
            z: std::array::from_fn(|_| vec![0.0; n]),
            w: std::array::from_fn(|_| vec![0.0; n]),
            fz: std::array::from_fn(|_| vec![0.0; n]),
            dw_real: vec![0.0; n],
            dw_complex: vec![Complex64::new(0.0, 0.0); n],
            scratch: vec![0.0; n],
            scratch2: vec![0.0; n],
        }
    }
}

/// A Radau IIA integrator bound to one system, advanced one accepted step at
/// a time (so that callers can look for events between steps).
pub struct Radau5<'s, S: OdeSystem + ?Sized> {
    sys: &'s S,
    tab: Tableau,
    settings: Settings,
    n: usize,

    t: f64,
    y: Vec<f64>,
    f0: Vec<f64>,
    quad: Vec<f64>,
    previous: PreviousStep,
    t_bound: f64,
    /// The size of the next attempt.
    h: f64,

    newton: NewtonMatrices,
    jacobian: JacobianPolicy,
    work: StageWork,
    quadrature: QuadratureControl,
    dense: DenseOutput,
    /// The error weights `atol' + rtol' |y|` at the current state.
    scal: Vec<f64>,
    controller: StepController,

    last_domain_error: Option<DomainError>,
    stats: SolverStats,
}

/// How the simplified Newton iteration of one attempt ended.
struct NewtonOutcome {
    /// Whether it converged.
    converged: bool,
    /// Iterations taken.
    iterations: usize,
    /// If not: the factor to cut `h` by.
    h_factor: f64,
}

impl<'s, S: OdeSystem + ?Sized> Radau5<'s, S> {
    /// Starts an integration of `sys` from `(t0, y0)` towards `t_bound`.
    ///
    /// # Panics
    ///
    /// If `y0`, `opts.atol` or `opts.quadrature_atol` has the wrong length,
    /// or `opts.newton_tolerance` is out of its range.
    pub fn new(
        sys: &'s S,
        t0: f64,
        y0: &[f64],
        t_bound: f64,
        opts: RadauOptions,
    ) -> Result<Self, SolverError> {
        let n = sys.dim();
        assert_eq!(y0.len(), n, "initial state has the wrong length");
        let settings = Settings::validate(&opts, n);
        let mut f0 = vec![0.0; n];
        sys.rhs_at_accepted(t0, y0, &mut f0)
            .map_err(SolverError::InitialState)?;
        let nq = sys.quadrature_dim();
        let quad_atol =
            QuadratureControl::mapped_tolerances(opts.quadrature_atol.as_deref(), nq, &settings);
        let scal: Vec<f64> = (0..n)
            .map(|i| settings.atol[i] + settings.rtol * y0[i].abs())
            .collect();
        // The parts in the order of their fields before the split, so that
        // the heap is left as it was for what runs after (callgrind counts
        // malloc's work too).
        let mut me = Self {
            sys,
            tab: Tableau::new(),
            n,
            t: t0,
            y: y0.to_vec(),
            f0: f0.clone(),
            quad: vec![0.0; nq],
            previous: PreviousStep::new(t0, y0, f0, nq),
            t_bound,
            h: 0.0,
            newton: NewtonMatrices::new(sys, opts.linear_algebra),
            jacobian: JacobianPolicy::new(&opts),
            work: StageWork::new(n),
            quadrature: QuadratureControl::new(quad_atol, nq),
            dense: DenseOutput::new(n, t0),
            scal,
            controller: StepController::new(&opts),
            last_domain_error: None,
            stats: SolverStats {
                rhs_evals: 1,
                ..Default::default()
            },
            settings,
        };
        me.h = match me.settings.h_initial {
            Some(h) => h,
            None => me.initial_step(),
        }
        .min(me.settings.h_max);
        Ok(me)
    }

    /// Hairer, Norsett and Wanner's starting-step heuristic (vol. I, II.4)
    /// for an order-3 error estimate.
    fn initial_step(&mut self) -> f64 {
        let span = (self.t_bound - self.t).abs();
        let d0 = scaled_rms(&self.y, &self.scal);
        let d1 = scaled_rms(&self.f0, &self.scal);
        let h0 = if d0 < 1e-5 || d1 < 1e-5 {
            1e-6
        } else {
            0.01 * d0 / d1
        };
        let mut h0 = h0.min(span);
        let mut d2 = f64::INFINITY;
        let (probe_y, probe_f) = (&mut self.work.scratch, &mut self.work.scratch2);
        // An explicit Euler probe far out can overflow (a long chain whose
        // first piece is long: f(y + h0 f0) is infinite, and h1 would be 0):
        // probe nearer until the difference is finite.
        for _ in 0..10 {
            for i in 0..self.n {
                probe_y[i] = self.y[i] + h0 * self.f0[i];
            }
            let probe = self.sys.rhs(self.t + h0, probe_y, probe_f);
            self.stats.rhs_evals += 1;
            if probe.is_err() {
                return h0 * 1e-3;
            }
            for i in 0..self.n {
                probe_f[i] -= self.f0[i];
            }
            d2 = scaled_rms(probe_f, &self.scal) / h0;
            if d2.is_finite() {
                break;
            }
            h0 *= 1e-3;
        }
        let h1 = if d1.max(d2) <= 1e-15 {
            (h0 * 1e-3).max(1e-6)
        } else {
            (0.01 / d1.max(d2)).powf(0.25)
        };
        (100.0 * h0).min(h1).min(span)
    }

    /// Current time.
    pub fn t(&self) -> f64 {
        self.t
    }
    /// Current state.
    pub fn y(&self) -> &[f64] {
        &self.y
    }
    /// `f(t, y)` at the current state.
    pub fn dydt(&self) -> &[f64] {
        &self.f0
    }
    /// Start of the last accepted step.
    pub fn t_prev(&self) -> f64 {
        self.previous.t
    }
    /// State at the start of the last accepted step.
    pub fn y_prev(&self) -> &[f64] {
        &self.previous.y
    }
    /// `f` at the start of the last accepted step.
    pub fn dydt_prev(&self) -> &[f64] {
        &self.previous.f
    }
    /// Quadrature outputs integrated from `t0` to `t`.
    pub fn quadratures(&self) -> &[f64] {
        &self.quad
    }
    /// Counters so far.
    pub fn stats(&self) -> SolverStats {
        self.stats
    }
    /// The end of the integration interval.
    pub fn t_bound(&self) -> f64 {
        self.t_bound
    }
    /// Moves the end of the interval (no step will cross it).
    pub fn set_t_bound(&mut self, t_bound: f64) {
        self.t_bound = t_bound;
    }
    /// Whether the integration has reached `t_bound`.
    pub fn finished(&self) -> bool {
        self.t >= self.t_bound
    }

    /// Evaluates the collocation polynomial of the last accepted step at
    /// `t` (accurate to order 3 on `[t_prev, t]`; extrapolates outside).
    pub fn dense_output(&self, t: f64, out: &mut [f64]) {
        self.dense.evaluate(&self.tab.c, &self.y, t, out);
    }

    /// The last accepted step for a corrector that rides along with it
    /// (the forward sensitivities, `solve::sensitivity`): its size `h`
    /// and stage increments `z_k` (stage states `y_prev + z_k` at
    /// `t_prev + c_k h`), valid until the next step or rewind.
    pub(crate) fn accepted_stages(&self) -> (f64, &[Vec<f64>; 3]) {
        (self.dense.h, &self.work.z)
    }

    /// The Radau IIA coefficients.
    pub(crate) fn tableau(&self) -> &Tableau {
        &self.tab
    }

    /// Solves `(gamma/h - J) x = real` and `((alpha + i beta)/h - J) x =
    /// complex` in place with the factorised Newton matrices of the last
    /// accepted step (no new Jacobian, no new LU).
    pub(crate) fn solve_newton(&mut self, real: &mut [f64], complex: &mut [Complex64]) {
        self.newton.solve_real(real);
        self.newton.solve_complex(complex);
    }

    /// Returns to the start of the last accepted step (once), so that a
    /// caller who located an event inside it can land on the event time
    /// exactly with [`Radau5::set_t_bound`] and further steps.
    pub fn rewind(&mut self) -> bool {
        let previous = &mut self.previous;
        if !previous.can_rewind {
            return false;
        }
        self.t = previous.t;
        self.y.copy_from_slice(&previous.y);
        self.f0.copy_from_slice(&previous.f);
        self.quad.copy_from_slice(&previous.quad);
        self.quadrature.g0_valid = false;
        self.jacobian.state_moved();
        previous.can_rewind = false;
        self.update_scal();
        true
    }

    /// Restarts at the current time after a discontinuity of the system (a
    /// breakpoint: the caller has switched the right-hand side to its next
    /// piece). `f` is evaluated afresh, the collocation polynomial of the
    /// step before is not used to predict across the discontinuity, the
    /// Jacobian is re-evaluated before the next step, and the step size is
    /// chosen anew as at the start.
    pub fn restart(&mut self) -> Result<(), SolverError> {
        self.stats.rhs_evals += 1;
        self.sys
            .rhs_at_accepted(self.t, &self.y, &mut self.f0)
            .map_err(|e| SolverError::StepSizeTooSmall {
                t: self.t,
                h: self.h,
                cause: Some(e),
            })?;
        self.dense.valid = false;
        self.previous.can_rewind = false;
        self.quadrature.g0_valid = false;
        self.jacobian.restarted();
        // A new initial-value problem: its own starting step (the step
        // before the breakpoint suits the old piece: at an excitation
        // switch it was rejected 3 times in a row, 2.4e-3 s, err 266) and
        // the first step's rules (a rejection cuts h tenfold, the estimate
        // is refiltered, no predictive history). Measured: 2 % fewer
        // instructions on the bursts example and the work loop, callgrind.
        self.h = self.initial_step();
        self.controller.restarted();
        Ok(())
    }

    fn update_scal(&mut self) {
        let rtol = self.settings.rtol;
        for ((s, a), y) in self.scal.iter_mut().zip(&self.settings.atol).zip(&self.y) {
            *s = a + rtol * y.abs();
        }
    }

    /// Takes one accepted step (retrying rejected ones internally). Returns
    /// `Ok(false)` if `t_bound` had already been reached.
    ///
    /// Each attempt runs the phases of RADAU5 in turn: choose the step
    /// size, bring the Newton matrices up to date, extrapolate starting
    /// values, solve the collocation system by simplified Newton, estimate
    /// the error, and accept (moving the state) or reject (shrinking `h`).
    pub fn step(&mut self) -> Result<bool, SolverError> {
        if self.finished() {
            return Ok(false);
        }
        loop {
            self.check_limits()?;
            let (h, last) = self.choose_step_size()?;
            if !self.prepare_newton_matrices(h)? {
                // Singular iteration matrix: a smaller step and retry.
                self.h *= fixed::SINGULAR_CUT;
                self.controller.attempt_failed();
                continue;
            }
            self.starting_values(h);
            let newton = self.solve_collocation(h);
            if !newton.converged {
                self.stats.rejected_steps += 1;
                self.stats.newton_failures += 1;
                self.h *= self.controller.newton_failure_cut(newton.h_factor);
                self.controller.attempt_failed();
                self.jacobian.attempt_failed();
                if self.jacobian.current
                    && self
                        .sys
                        .newton_failed(self.t, &self.y, stages(&self.work.z, self.n))
                {
                    self.jacobian.revised();
                }
                continue;
            }
            let err = self.error_norm(h);
            let h_new = self
                .controller
                .propose(h, err, newton.iterations, self.stats.steps);
            if err < 1.0 {
                self.accept_step(h, err, h_new, last)?;
                return Ok(true);
            }
            self.reject_step(h, h_new);
        }
    }

    /// Phase 0: the run was cancelled, or has used its steps.
    fn check_limits(&self) -> Result<(), SolverError> {
        let cancel = self.settings.cancel.as_ref();
        if cancel.is_some_and(Cancel::is_cancelled) {
            return Err(SolverError::Cancelled { t: self.t });
        }
        if self.stats.steps >= self.settings.max_steps {
            return Err(SolverError::TooManySteps {
                t: self.t,
                max_steps: self.settings.max_steps,
            });
        }
        Ok(())
    }

    /// Phase 1: the size of this attempt, clipped to `h_max` and stretched
    /// or shrunk to land exactly on `t_bound` (then `last` is true).
    fn choose_step_size(&mut self) -> Result<(f64, bool), SolverError> {
        let mut last = false;
        self.h = self.h.min(self.settings.h_max);
        if self.t + 1.0001 * self.h >= self.t_bound {
            self.h = self.t_bound - self.t;
            last = true;
        }
        let h = self.h;
        if h.is_nan() || h <= 10.0 * UROUND * self.t.abs() || h < 1e-300 {
            return Err(SolverError::StepSizeTooSmall {
                t: self.t,
                h,
                cause: self.last_domain_error.take(),
            });
        }
        Ok((h, last))
    }

    /// Phase 2: re-evaluates the Jacobian when the policy asks for it and
    /// refactors the real and complex iteration matrices when `h` changed.
    /// `Ok(false)` when a matrix is singular.
    fn prepare_newton_matrices(&mut self, h: f64) -> Result<bool, SolverError> {
        if self.jacobian.needs_jacobian() {
            if let Err(e) = self.newton.evaluate(self.sys, self.t, &self.y) {
                return Err(SolverError::StepSizeTooSmall {
                    t: self.t,
                    h,
                    cause: Some(e),
                });
            }
            self.stats.jacobian_evals += 1;
            self.jacobian.jacobian_evaluated();
        }
        if self.jacobian.needs_factorisation(h) {
            let tab = &self.tab;
            let shift = Complex64::new(tab.alpha / h, tab.beta / h);
            let factored = self.newton.factor(tab.gamma / h, shift).is_ok();
            self.stats.lu_decompositions += 1;
            self.jacobian.factorised(h, factored);
            if !factored {
                return Ok(false);
            }
        }
        Ok(true)
    }

    /// Phase 3: starting values of the stage increments `z` (and their
    /// transformed `w`), extrapolated from the last collocation polynomial.
    fn starting_values(&mut self, h: f64) {
        let tab = &self.tab;
        let work = &mut self.work;
        if self.dense.valid {
            for k in 0..3 {
                let tk = self.t + tab.c[k] * h;
                let zk = &mut work.z[k];
                self.dense.evaluate(&tab.c, &self.y, tk, zk);
                for (zi, yi) in zk.iter_mut().zip(&self.y) {
                    *zi -= yi;
                }
            }
        } else {
            work.z
                .iter_mut()
                .for_each(|z| z.iter_mut().for_each(|x| *x = 0.0));
        }
        let n = self.n;
        let [z0, z1, z2] = stages(&work.z, n);
        let [w0, w1, w2] = stages_mut(&mut work.w, n);
        for i in 0..n {
            let zi = [z0[i], z1[i], z2[i]];
            let ti = &tab.ti;
            w0[i] = ti[0][0] * zi[0] + ti[0][1] * zi[1] + ti[0][2] * zi[2];
            w1[i] = ti[1][0] * zi[0] + ti[1][1] * zi[1] + ti[1][2] * zi[2];
            w2[i] = ti[2][0] * zi[0] + ti[2][1] * zi[1] + ti[2][2] * zi[2];
        }
    }

    /// Phase 4: simplified Newton iterations on the collocation system,
    /// with RADAU5's convergence-rate monitor (which gives up early, and
    /// says by how much to cut `h`, when convergence is predicted too slow).
    fn solve_collocation(&mut self, h: f64) -> NewtonOutcome {
        self.jacobian.newton_started();
        let mut monitor =
            NewtonMonitor::new(self.settings.max_newton_iterations, self.settings.fnewt);
        let mut outcome = NewtonOutcome {
            converged: false,
            iterations: 0,
            h_factor: fixed::NEWTON_FAILURE_CUT,
        };
        while monitor.may_iterate() {
            if let Err(e) = self.stage_derivatives(h) {
                self.last_domain_error = Some(e);
                break;
            }
            self.stats.newton_iterations += 1;
            self.newton_residuals(h);
            self.newton.solve_real(&mut self.work.dw_real);
            self.newton.solve_complex(&mut self.work.dw_complex);
            let dyno = self.apply_newton_increment();
            let progress = monitor.iterated(dyno, &mut self.jacobian);
            outcome.iterations = monitor.iterations;
            match progress {
                NewtonProgress::Continue => {}
                NewtonProgress::Converged => {
                    outcome.converged = true;
                    break;
                }
                NewtonProgress::GiveUp(h_factor) => {
                    outcome.h_factor = h_factor;
                    break;
                }
            }
        }
        outcome
    }

    /// Phase 4a: `f` at the three stages `(t + c_k h, y + z_k)`.
    fn stage_derivatives(&mut self, h: f64) -> Result<(), DomainError> {
        let work = &mut self.work;
        for k in 0..3 {
            sum_into(&mut work.scratch, &self.y, &work.z[k]);
            self.stats.rhs_evals += 1;
            self.sys
                .rhs(self.t + self.tab.c[k] * h, &work.scratch, &mut work.fz[k])?;
        }
        Ok(())
    }

    /// Phase 4b: the right-hand sides of the real and the complex Newton
    /// systems, `T^-1 f(Y) - (Lambda / h) w`.
    fn newton_residuals(&mut self, h: f64) {
        let tab = &self.tab;
        let (g, a, b) = (tab.gamma / h, tab.alpha / h, tab.beta / h);
        let n = self.n;
        let work = &mut self.work;
        let [f0, f1, f2] = stages(&work.fz, n);
        let [w0, w1, w2] = stages(&work.w, n);
        let (dw_real, dw_complex) = (&mut work.dw_real[..n], &mut work.dw_complex[..n]);
        for i in 0..n {
            let f = [f0[i], f1[i], f2[i]];
            let gi: [f64; 3] = std::array::from_fn(|k| {
                tab.ti[k][0] * f[0] + tab.ti[k][1] * f[1] + tab.ti[k][2] * f[2]
            });
            let (w1, w2, w3) = (w0[i], w1[i], w2[i]);
            dw_real[i] = gi[0] - g * w1;
            dw_complex[i] = Complex64::new(gi[1] - (a * w2 - b * w3), gi[2] - (b * w2 + a * w3));
        }
    }

    /// Phase 4c: adds the solved increments to `w` and `z` and returns the
    /// increment's scaled norm. One pass over the vectors (at N = 1024 they
    /// no longer fit in cache); an iteration that then gives up leaves an
    /// updated iterate behind, which is harmless: a failed attempt's retry
    /// starts from fresh starting values.
    fn apply_newton_increment(&mut self) -> f64 {
        let mut sum = 0.0;
        let n = self.n;
        let work = &mut self.work;
        let [w0, w1, w2] = stages_mut(&mut work.w, n);
        let [z0, z1, z2] = stages_mut(&mut work.z, n);
        let (dw_real, dw_complex) = (&work.dw_real[..n], &work.dw_complex[..n]);
        let scal = &self.scal[..n];
        let t = &self.tab.t;
        for i in 0..n {
            let (r, c, s) = (dw_real[i], dw_complex[i], scal[i]);
            sum += (r / s).powi(2) + (c.re / s).powi(2) + (c.im / s).powi(2);
            w0[i] += r;
            w1[i] += c.re;
            w2[i] += c.im;
            let wi = [w0[i], w1[i], w2[i]];
            z0[i] = t[0][0] * wi[0] + t[0][1] * wi[1] + t[0][2] * wi[2];
            z1[i] = t[1][0] * wi[0] + t[1][1] * wi[1] + t[1][2] * wi[2];
            z2[i] = t[2][0] * wi[0] + t[2][1] * wi[1] + t[2][2] * wi[2];
        }
        (sum / (3 * self.n) as f64).sqrt()
    }

    /// Phase 5: the scaled error of the converged step; after a rejection
    /// (or on the first step) a failing estimate is refiltered once through
    /// the iteration matrix (Hairer and Wanner IV.8). Never NaN.
    fn error_norm(&mut self, h: f64) -> f64 {
        let mut err = self.estimate_error(h);
        if err >= 1.0 && self.controller.refilters_failing_estimate() {
            err = self.refiltered_error(h).unwrap_or(err);
        }
        if self.settings.order_reduction_control {
            err *= self.order_reduction_factor(h, err);
        }
        if self.quadrature.is_controlled() {
            // A NaN integrand must fail the test, not slip past `max`.
            let quad = self.quadrature_error(h);
            err = if quad.is_nan() {
                f64::MAX
            } else {
                err.max(quad)
            };
        }
        if err.is_finite() {
            err
        } else {
            f64::MAX
        }
    }

    /// Phase 5a: RADAU5's error estimate `(gamma/h - J)^-1 (f0 + dd.z / h)`
    /// into `dw_real`, and its scaled norm.
    fn estimate_error(&mut self, h: f64) -> f64 {
        let dd = self.tab.dd;
        let n = self.n;
        let work = &mut self.work;
        let [z0, z1, z2] = stages(&work.z, n);
        let (f0, dw) = (&self.f0[..n], &mut work.dw_real[..n]);
        for i in 0..n {
            let f2 = (dd[0] * z0[i] + dd[1] * z1[i] + dd[2] * z2[i]) / h;
            dw[i] = f0[i] + f2;
        }
        self.newton.solve_real(&mut work.dw_real);
        scaled_rms(&work.dw_real, &self.scal).max(1e-10)
    }

    /// Phase 5b: the estimate refiltered, with `f` at `y + e` in place of
    /// `f0`; `None` when `f` is undefined there.
    fn refiltered_error(&mut self, h: f64) -> Option<f64> {
        let dd = self.tab.dd;
        let work = &mut self.work;
        for i in 0..self.n {
            work.scratch2[i] = self.y[i] + work.dw_real[i];
        }
        let f = &mut work.scratch;
        self.stats.rhs_evals += 1;
        self.sys.rhs(self.t, &work.scratch2, f).ok()?;
        for i in 0..self.n {
            let f2 = dd[0] * work.z[0][i] + dd[1] * work.z[1][i] + dd[2] * work.z[2][i];
            work.dw_real[i] = f[i] + f2 / h;
        }
        self.newton.solve_real(&mut work.dw_real);
        Some(scaled_rms(&work.dw_real, &self.scal).max(1e-10))
    }

    /// The quadratures' scaled error (RMS), when they are under control.
    /// Their integrands `g` do not depend on the quadratures, so RADAU5's
    /// estimate `(gamma/h - J)^-1 (f0 + dd.z / h)` reduces, on those rows,
    /// to `(h / gamma) (g0 + dd.zq / h)`, with the stage increments
    /// `zq_k = h sum_m a_km g_m` (the coupling through `dg/dy` is left out,
    /// as CVODES leaves it out of its quadrature error test). The stage
    /// integrands are kept for [`Self::accept`].
    fn quadrature_error(&mut self, h: f64) -> f64 {
        let quadrature = &mut self.quadrature;
        if !quadrature.g0_valid {
            self.sys.quadrature(self.t, &self.y, &mut quadrature.g0);
            quadrature.g0_valid = true;
        }
        let work = &mut self.work;
        for k in 0..3 {
            sum_into(&mut work.scratch, &self.y, &work.z[k]);
            self.sys.quadrature(
                self.t + self.tab.c[k] * h,
                &work.scratch,
                &mut quadrature.stage[k],
            );
        }
        quadrature.scaled_error(&self.tab, h, self.settings.rtol, &self.quad)
    }

    /// How much tighter than RADAU5's mapped tolerance the estimate in
    /// `dw_real` must be held, from the stiffness of the components it
    /// lives in. The mapping `rtol' = 0.1 rtol^(2/3)` assumes the error of
    /// the order-5 solution is far below the order-3 estimate, true where
    /// `|h lambda|` is small; in a moderately stiff mode (`|h lambda|` of a
    /// few, the chain's slow mode late in a run) Radau IIA's order drops
    /// to its stage order and the error is about the estimate itself. The
    /// estimate filtered once more, `e2 = (gamma/h) (gamma/h - J)^-1 e`,
    /// keeps non-stiff components and divides one of stiffness
    /// `z = -h lambda / gamma` by `1 + z`; so `rho = |e| / |e2|` is about
    /// `1 + z` of the components that dominate `e`. The exponent of the
    /// mapping then moves from 2/3 (rho = 1) towards 1 (rho large): the
    /// factor is `(rtol' / rtol)^(1 - 1/rho^3)`, 1 in non-stiff steps and
    /// at most `rtol' / rtol` (the user's tolerance unmapped). The power 3
    /// was measured against 1 (docs/performance-notes-26.md), 2 and 4
    /// (docs/performance.md, issue 26): 1 leaves the final-state error
    /// above CVODE's at N = 64, 2 at N = 256 (9.0e-10 against 8.4e-10 at
    /// rtol 1e-8); 3 halves it for 1-5 % more right-hand sides; 4 costs
    /// more still and its final-state error is larger than 3's.
    fn order_reduction_factor(&mut self, h: f64, err: f64) -> f64 {
        let loosened = self.settings.rtol / self.settings.rtol_user;
        // Nothing to tighten (no loosening, or an estimate at its floor or
        // not finite, which error_norm turns into a rejection anyway).
        let applies = loosened > 1.0 && err > 1e-10 && err.is_finite();
        if !applies {
            return 1.0;
        }
        let g = self.tab.gamma / h;
        let work = &mut self.work;
        for (e2, e) in work.scratch2.iter_mut().zip(&work.dw_real) {
            *e2 = g * e;
        }
        self.newton.solve_real(&mut work.scratch2);
        let twice = scaled_rms(&work.scratch2, &self.scal);
        if twice.is_nan() || twice <= 0.0 {
            return 1.0;
        }
        let rho = (err / twice).max(1.0);
        loosened.powf(1.0 - 1.0 / (rho * rho * rho))
    }

    /// Phase 6, accepted: moves the state, and decides whether the next
    /// step keeps `h` (and the factored matrices) or takes `h_new`.
    fn accept_step(&mut self, h: f64, err: f64, h_new: f64, last: bool) -> Result<(), SolverError> {
        self.controller.accepted(h, err);
        self.accept(h, last)?;
        self.stats.steps += 1;
        let h_new = self
            .controller
            .next_after_acceptance(h, h_new, self.settings.h_max);
        if !self.jacobian.keeps_step(h, h_new) {
            self.h = h_new;
        }
        Ok(())
    }

    /// Phase 6, rejected: a smaller step next time.
    fn reject_step(&mut self, h: f64, h_new: f64) {
        self.stats.rejected_steps += 1;
        self.h = self.controller.rejected(h, h_new);
        self.jacobian.attempt_failed();
    }

    /// Moves the state to the end of the accepted step `h` (to `t_bound`
    /// exactly when it is the `last`), keeping its start for a rewind.
    fn accept(&mut self, h: f64, last: bool) -> Result<(), SolverError> {
        self.previous.save(self.t, &self.y, &self.f0, &self.quad);
        self.integrate_quadratures(h);
        self.dense
            .advance_and_fit(&mut self.y, &self.work.z, &self.tab.c, self.n);
        self.t = if last { self.t_bound } else { self.t + h };
        self.dense.fitted(self.t, h);
        self.jacobian.state_moved();
        self.update_scal();
        self.stats.rhs_evals += 1;
        self.sys
            .rhs_at_accepted(self.t, &self.y, &mut self.f0)
            .map_err(|e| SolverError::StepSizeTooSmall {
                t: self.t,
                h,
                cause: Some(e),
            })
    }

    /// Adds the accepted step `h` to the quadratures, with the Radau
    /// weights `b_k = a_3k`: the same formula as for `y`, so they are of
    /// order 5 too.
    fn integrate_quadratures(&mut self, h: f64) {
        let tab = &self.tab;
        if self.quadrature.is_controlled() {
            // The stage integrands are known from the error test (the
            // same values the branch below computes).
            self.quadrature.integrate_controlled(tab, h, &mut self.quad);
        } else if !self.quad.is_empty() {
            let (work, riding) = (&mut self.work, &mut self.quadrature.riding);
            for k in 0..3 {
                sum_into(&mut work.scratch, &self.y, &work.z[k]);
                self.sys
                    .quadrature(self.t + tab.c[k] * h, &work.scratch, riding);
                for (q, g) in self.quad.iter_mut().zip(riding.iter()) {
                    *q += h * tab.a[2][k] * g;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::solve::{BandMatrix, Bandwidth};

    /// Van der Pol, `y1' = y2`, `y2' = ((1 - y1^2) y2 - y1) / eps`.
    struct VanDerPol;

    const EPS: f64 = 1e-3;

    impl OdeSystem for VanDerPol {
        fn dim(&self) -> usize {
            2
        }
        fn bandwidth(&self) -> Bandwidth {
            Bandwidth { lower: 1, upper: 1 }
        }
        fn rhs(&self, _t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
            dy[0] = y[1];
            dy[1] = ((1.0 - y[0] * y[0]) * y[1] - y[0]) / EPS;
            Ok(())
        }
        fn jacobian(&self, _t: f64, y: &[f64], j: &mut BandMatrix<f64>) -> Result<(), DomainError> {
            j.set(0, 1, 1.0);
            j.set(1, 0, (-2.0 * y[0] * y[1] - 1.0) / EPS);
            j.set(1, 1, (1.0 - y[0] * y[0]) / EPS);
            Ok(())
        }
    }

    fn run(newton_tolerance: Option<f64>) -> (Vec<f64>, SolverStats) {
        let opts = RadauOptions {
            rtol: 1e-6,
            newton_tolerance,
            ..Default::default()
        };
        let mut ode = Radau5::new(&VanDerPol, 0.0, &[2.0, 0.0], 1.0, opts).unwrap();
        while ode.step().unwrap() {}
        (ode.y().to_vec(), ode.stats())
    }

    #[test]
    fn newton_tolerance_defaults_to_radau5s_and_is_live() {
        let mapped_rtol = 0.1 * 1e-6f64.powf(2.0 / 3.0);
        let default = run(None);
        // The default stated in the docs, given explicitly: bit for bit.
        assert_eq!(run(Some(default_newton_tolerance(mapped_rtol))), default);
        // Another value changes the Newton work (the option is read).
        let loose = run(Some(0.5));
        assert_ne!(loose.1.newton_iterations, default.1.newton_iterations);
    }

    #[test]
    #[should_panic(expected = "newton_tolerance")]
    fn newton_tolerance_below_its_range_is_refused() {
        run(Some(f64::EPSILON));
    }

    #[test]
    #[should_panic(expected = "newton_tolerance")]
    fn newton_tolerance_not_a_number_is_refused() {
        run(Some(f64::NAN));
    }

    #[test]
    fn jacobian_policy_keeps_the_step_only_while_newton_contracts_fast() {
        let opts = RadauOptions::default();
        let mut policy = JacobianPolicy::new(&opts);
        assert!(policy.needs_jacobian());
        policy.jacobian_evaluated();
        assert!(!policy.needs_jacobian() && policy.needs_factorisation(1e-3));
        policy.factorised(1e-3, true);
        assert!(!policy.needs_factorisation(1e-3));
        // Fast contraction: the step (and LU) is kept for ratios in [1, 1.2].
        policy.theta = 1e-4;
        assert!(policy.keeps_step(1e-3, 1.1e-3));
        assert!(!policy.keeps_step(1e-3, 2e-3));
        // Slow contraction: a new Jacobian at the next state, a new step.
        policy.theta = 0.1;
        assert!(!policy.keeps_step(1e-3, 1.1e-3));
        policy.state_moved();
        assert!(policy.needs_jacobian());
    }

    #[test]
    fn step_controller_cuts_a_rejected_first_step_tenfold() {
        let mut controller = StepController::new(&RadauOptions::default());
        assert_eq!(controller.rejected(1e-3, 5e-4), 0.1 * 1e-3);
        assert!(controller.refilters_failing_estimate());
        controller.accepted(1e-4, 0.5);
        // Just after a rejection the step does not grow.
        assert_eq!(controller.next_after_acceptance(1e-4, 3e-4, 1.0), 1e-4);
        assert_eq!(controller.rejected(1e-3, 5e-4), 5e-4);
    }

    #[test]
    fn step_controller_cuts_a_first_step_whose_newton_fails_tenfold() {
        let mut controller = StepController::new(&RadauOptions::default());
        assert_eq!(controller.newton_failure_cut(0.5), 0.1);
        assert_eq!(controller.newton_failure_cut(0.05), 0.05);
        controller.accepted(1e-4, 0.5);
        assert_eq!(controller.newton_failure_cut(0.5), 0.5);
        // A restart (a breakpoint) is a first step again.
        controller.restarted();
        assert_eq!(controller.newton_failure_cut(0.7), 0.1);
    }

    #[test]
    fn tableau_matches_collocation_conditions_and_closed_forms() {
        let tab = Tableau::new();
        // Collocation: sum_j a_ij c_j^(k-1) = c_i^k / k, k = 1..3.
        for i in 0..3 {
            for k in 1..=3 {
                let lhs: f64 = (0..3).map(|j| tab.a[i][j] * tab.c[j].powi(k - 1)).sum();
                assert!((lhs - tab.c[i].powi(k) / k as f64).abs() < 1e-15);
            }
        }
        // T^-1 A^-1 T is block diagonal with the eigenvalues.
        let ainv = inverse3(&tab.a);
        let mut m = [[0.0; 3]; 3];
        for i in 0..3 {
            for j in 0..3 {
                m[i][j] = (0..3)
                    .map(|k| {
                        (0..3)
                            .map(|l| tab.ti[i][k] * ainv[k][l] * tab.t[l][j])
                            .sum::<f64>()
                    })
                    .sum();
            }
        }
        let expected = [
            [tab.gamma, 0.0, 0.0],
            [0.0, tab.alpha, -tab.beta],
            [0.0, tab.beta, tab.alpha],
        ];
        for i in 0..3 {
            for j in 0..3 {
                assert!((m[i][j] - expected[i][j]).abs() < 1e-12, "{m:?}");
            }
        }
        // Published values (Hairer and Wanner IV.8).
        assert!((tab.gamma - 3.637834252744496).abs() < 1e-13);
        assert!((tab.alpha - 2.681082873627752).abs() < 1e-13);
        assert!((tab.beta - 3.05043019924741).abs() < 1e-13);
        let s6 = 6.0f64.sqrt();
        let dd = [
            -(13.0 + 7.0 * s6) / 3.0,
            (-13.0 + 7.0 * s6) / 3.0,
            -1.0 / 3.0,
        ];
        for k in 0..3 {
            assert!(
                (tab.dd[k] - dd[k]).abs() < 1e-12,
                "dd {:?} vs {dd:?}",
                tab.dd
            );
        }
    }
}
