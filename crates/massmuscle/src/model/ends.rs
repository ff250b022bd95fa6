//! End conditions: what holds the free end of the chain (docs/model.md
//! sections 6 and 11). The study pulls it with a constant force; the
//! length-controlled protocols and the series tendon add variants here.

use serde::Serialize;

/// What acts on the last mass.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
#[serde(tag = "kind", rename_all = "snake_case")]
pub enum EndCondition {
    /// A constant external force pulling the free end away from the fixed
    /// one (it resists shortening).
    ConstantForce {
        /// The force, N.
        force: f64,
    },
}

impl EndCondition {
    /// The force on the last mass, N (positive: towards +x).
    #[inline]
    pub fn force(&self) -> f64 {
        match self {
            EndCondition::ConstantForce { force } => *force,
        }
    }
}
