//! Generic stiff ODE machinery. Nothing here knows about muscles: the
//! integrator sees an [`OdeSystem`] with a banded Jacobian and is tested on
//! textbook problems (Van der Pol, Robertson, a linear system with a known
//! solution) as well as on the muscle chain.

pub mod trajectory;
pub use trajectory::Trajectory;
pub mod banded;
pub mod cancel;
pub mod context;
pub mod event_loop;
pub mod events;
pub mod newton;
pub mod radau5;
pub mod sensitivity;

pub use banded::{BandLu, BandMatrix};
pub use cancel::Cancel;
pub use context::RunContext;
pub use event_loop::{
    run_events, run_events_observed, Direction, Event, LoopEnd, LoopError, LoopPlan, LoopResult,
    StepObserver,
};
pub use newton::LinearAlgebra;
pub use radau5::{Radau5, RadauOptions, SolverStats};

/// A right-hand side evaluated outside its domain (for the muscle: a
/// segment of zero or negative length). The integrator answers by cutting
/// the step; if that does not help it stops with [`SolverError`].
#[derive(Debug, Clone, PartialEq)]
pub struct DomainError {
    /// What went wrong, in words a user can act on.
    pub message: String,
}

impl std::fmt::Display for DomainError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(&self.message)
    }
}

impl std::error::Error for DomainError {}

/// Lower and upper bandwidth of a Jacobian: entry `(i, j)` may be non-zero
/// only for `i - lower <= j <= i + upper`.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bandwidth {
    /// Sub-diagonals.
    pub lower: usize,
    /// Super-diagonals.
    pub upper: usize,
}

/// A first-order system `y' = f(t, y)` with a banded Jacobian.
pub trait OdeSystem {
    /// Number of unknowns, the [`OdeSystem::driver_dim`] trailing ones
    /// included.
    fn dim(&self) -> usize;

    /// Bandwidth of `df/dy` restricted to the leading (non-driver) states.
    fn bandwidth(&self) -> Bandwidth;

    /// Number of trailing *driver* states: states whose derivatives do not
    /// depend on the leading ones (for the muscle: the activation, driven by
    /// a prescribed excitation). The Jacobian is then block upper
    /// triangular, `[[A, C], [0, D]]` with `A` banded (see
    /// [`OdeSystem::jacobian`]) and `C`, `D` dense but thin (see
    /// [`OdeSystem::driver_jacobian`]), and a Newton solve stays O(n): the
    /// small driver block first, then the banded block with `C x_driver`
    /// moved to the right-hand side. Default 0.
    fn driver_dim(&self) -> usize {
        0
    }

    /// For a system with [`OdeSystem::driver_dim`] `m > 0`: writes
    /// `C = d f_lead / d y_driver` (`(dim - m) x m`, column-major) into
    /// `coupling` and `D = d f_driver / d y_driver` (`m x m`, column-major)
    /// into `block`, both zeroed on entry.
    fn driver_jacobian(
        &self,
        _t: f64,
        _y: &[f64],
        _coupling: &mut [f64],
        _block: &mut [f64],
    ) -> Result<(), DomainError> {
        Ok(())
    }

    /// Writes `f(t, y)` into `dy`.
    fn rhs(&self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError>;

    /// [`OdeSystem::rhs`] at a state the integrator has accepted (or starts
    /// from), where its next Jacobian, if any, is evaluated: a system may
    /// keep what its Jacobian at exactly this `(t, y)` needs, so as not to
    /// evaluate it twice. The default keeps nothing.
    fn rhs_at_accepted(&self, t: f64, y: &[f64], dy: &mut [f64]) -> Result<(), DomainError> {
        self.rhs(t, y, dy)
    }

    /// Simplified Newton failed on a step from `(t, y)`, the state the
    /// Jacobian in hand was evaluated at; its last iterates are the stage
    /// states `y + z[k]`. A system whose Jacobian makes a choice at `y`
    /// that the iterates can inform (the slope it takes at a kink of a
    /// law) may revise that choice, and returns true if it did: the
    /// integrator then evaluates (and factorises) the Jacobian again
    /// before its next attempt. Each `z[k]` has the system's full length
    /// (driver states included); after a domain error on the first
    /// iteration it holds the starting values. The default has nothing to
    /// revise.
    fn newton_failed(&self, _t: f64, _y: &[f64], _z: [&[f64]; 3]) -> bool {
        false
    }

    /// Writes `df/dy` of the leading states at `(t, y)` into `jac`
    /// (already zeroed, of order `dim - driver_dim`, with this system's
    /// bandwidth).
    fn jacobian(&self, t: f64, y: &[f64], jac: &mut BandMatrix<f64>) -> Result<(), DomainError>;

    /// For a second-order system `x' = v, v' = a(t, x, v)` whose state
    /// interleaves `[x1, v1, x2, v2, ...]` (before any driver states), the
    /// bandwidth of `da/dx` and `da/dv` (each of order
    /// `(dim - driver_dim) / 2`). The integrator then solves its
    /// Newton systems in half size: `(s^2 I - s da/dv - da/dx) dx = ...`.
    /// `None` (the default): a general first-order system.
    fn second_order_bandwidth(&self) -> Option<Bandwidth> {
        None
    }

    /// Writes `da/dx` and `da/dv` (both zeroed on entry) for a system that
    /// declares [`OdeSystem::second_order_bandwidth`].
    fn acceleration_jacobian(
        &self,
        _t: f64,
        _y: &[f64],
        _da_dx: &mut BandMatrix<f64>,
        _da_dv: &mut BandMatrix<f64>,
    ) -> Result<(), DomainError> {
        Err(DomainError {
            message: "this system does not provide acceleration Jacobians".into(),
        })
    }

    /// Number of quadrature outputs `q' = g(t, y)` integrated alongside the
    /// solution (work, energy, ...). They do not feed back into `f` and are
    /// integrated with the same Radau weights (so to the same order); they
    /// take part in error control only where
    /// [`RadauOptions::quadrature_atol`] puts them under it.
    fn quadrature_dim(&self) -> usize {
        0
    }

    /// Writes the quadrature integrands `g(t, y)`.
    fn quadrature(&self, _t: f64, _y: &[f64], _g: &mut [f64]) {}
}

/// A system whose right-hand side is piecewise in time: an event loop stops
/// at every breakpoint and moves the system onto its next piece.
pub trait Piecewise {
    /// The first breakpoint strictly after `t`.
    fn next_breakpoint(&self, t: f64) -> Option<f64>;
    /// Switches to the piece that starts at `t`.
    fn enter_piece(&self, t: f64);
    /// The input (for the muscle: the excitation) at `t` on the current
    /// piece, recorded with the trajectory.
    fn input(&self, t: f64) -> f64;
}

/// Why an integration stopped early.
#[derive(Debug, Clone, PartialEq)]
pub enum SolverError {
    /// The right-hand side is undefined at the initial state.
    InitialState(DomainError),
    /// The step size fell below what floating point can resolve.
    StepSizeTooSmall {
        /// Time reached, s.
        t: f64,
        /// Step size tried last.
        h: f64,
        /// The last domain error met while cutting the step, if any.
        cause: Option<DomainError>,
    },
    /// `max_steps` accepted steps were taken without reaching the end.
    TooManySteps {
        /// Time reached.
        t: f64,
        /// The limit.
        max_steps: usize,
    },
    /// The run's [`Cancel`] flag was set.
    Cancelled {
        /// Time reached, s.
        t: f64,
    },
}

impl std::fmt::Display for SolverError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            SolverError::InitialState(e) => write!(f, "the initial state is invalid: {e}"),
            SolverError::StepSizeTooSmall { t, h, cause } => {
                write!(f, "step size {h:.3e} s too small at t = {t:.9e} s")?;
                if let Some(c) = cause {
                    write!(f, ": {c}")?;
                }
                Ok(())
            }
            SolverError::TooManySteps { t, max_steps } => write!(
                f,
                "more than {max_steps} steps were needed (stopped at t = {t:.9e} s); raise max-steps or loosen the tolerances"
            ),
            SolverError::Cancelled { t } => write!(f, "cancelled at t = {t:.9e} s"),
        }
    }
}

impl std::error::Error for SolverError {}
