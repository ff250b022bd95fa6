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
//! Layers, each depending only on those above it:
//! [`config`] (input) -> [`model`] (the ODE system) -> [`solve`] (a generic
//! stiff integrator) -> [`protocol`] (simulations I and II, metrics) ->
//! [`study`] (grids and sweeps) -> [`output`] (files and figures).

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
