//! The mass-enhanced Hill-type muscle (MODEL.md sections 1-5): curves,
//! fibre types, geometry and scaling, and the chain of point masses as an
//! ODE system.

pub mod chain;
pub mod curves;
pub mod muscle;

pub use chain::Chain;
pub use curves::{ActiveForceLength, ForceVelocity, PassiveForceLength};
pub use muscle::{Fibre, MuscleSpec, BASE_MUSCLE};
