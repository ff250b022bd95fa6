//! What a caller controls about a run besides its physics, passed
//! explicitly down to the event loop: a [`Cancel`] flag (polled by the
//! integrator before every step), whether to record the trajectory, and
//! requested times at which a recorded trajectory is also sampled from
//! the dense output (`t_eval`).

use super::Cancel;
use std::sync::Arc;

/// A run's non-physical options; the default records nothing and cannot
/// be cancelled.
#[derive(Debug, Clone, Default)]
pub struct RunContext {
    /// Stops the run (with [`super::SolverError::Cancelled`]) once set.
    pub cancel: Option<Cancel>,
    /// Keep the trajectory (every step, for the time series).
    pub record: bool,
    /// Times, s (finite, >= 0, non-decreasing), at which a recorded
    /// trajectory is also sampled from the integrator's dense output, in
    /// [`super::Trajectory::requested`]; those after the run's end are
    /// left out.
    pub t_eval: Option<Arc<[f64]>>,
}

impl RunContext {
    /// A context that records the trajectory when `record` is true.
    pub fn recording(record: bool) -> Self {
        Self {
            record,
            ..Default::default()
        }
    }

    /// This context without recording (a search's intermediate runs).
    pub fn without_recording(&self) -> Self {
        Self {
            record: false,
            t_eval: None,
            cancel: self.cancel.clone(),
        }
    }

    /// Whether the cancel flag is set.
    pub fn is_cancelled(&self) -> bool {
        self.cancel.as_ref().is_some_and(Cancel::is_cancelled)
    }
}
