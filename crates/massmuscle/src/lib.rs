//! # massmuscle
//!
//! Simulation of the mass-enhanced Hill-type muscle: a 1-D chain of `N`
//! equal point masses joined by `N - 1` contractile segments (active
//! force-length x force-velocity, plus a parallel elastic element), after
//! the supplementary material of a study of how a muscle's own mass slows
//! submaximal contractions. The model is specified in `docs/model.md`.
//!
//! Units are SI throughout. **Sign convention:** shortening is a negative
//! strain rate; the maximum strain rate of a contraction is its most
//! negative value.
//!
//! Layers, lowest first; each imports only from the layers before it (the
//! test `tests/layers.rs` reads the sources and fails on an import against
//! this order, also between the files of a layer):
//!
//! 1. [`solve`]: a generic stiff integrator (Radau IIA, banded algebra),
//!    the event loop that drives it through breakpoints and events, and
//!    the explicit [`RunContext`] (cancel, recording, sample times); it
//!    knows no muscle.
//! 2. [`error`]: the error types (bad input, a failed run, I/O).
//! 3. [`model`]: the muscle as an ODE system: the laws behind one
//!    [`model::Curve`] interface, what drives and holds the chain, the
//!    validated [`MuscleSpec`] with its bounds, and the [`Chain`].
//! 4. [`config`]: the one list of keys and their validation into a plan.
//! 5. [`protocol`]: the experiments (simulations I and II, length control)
//!    and their metrics.
//! 6. [`output`]: summaries, time series, run folders and (feature
//!    `figures`) figures.
//! 7. [`study`] (feature `batch`): grids, sweeps, journals, locks, shards,
//!    Slurm and the study reports.

#![warn(missing_docs)]
// Index loops in the numerical kernels mirror the formulas they implement
// (several arrays indexed together); iterator chains would hide that.
#![allow(clippy::needless_range_loop)]

pub mod config;
pub mod error;
pub mod model;
pub mod output;
pub mod protocol;
pub mod solve;
#[cfg(feature = "batch")]
pub mod study;

pub use config::SimulationConfig;
pub use error::{ConfigError, Error, MergeError, SimulationError};
pub use model::{Chain, Fibre, MuscleSpec};
pub use protocol::{simulate, simulate_in, Outcome, Status};
pub use solve::RunContext;

/// The library version, written into every manifest.
pub const VERSION: &str = env!("CARGO_PKG_VERSION");
