//! Error types shared by the library, the CLI and the Python bindings. Every
//! message names what was wrong, the value, and what is allowed.

use crate::solve::SolverError;

/// A parameter outside its allowed range, or a malformed configuration.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("invalid value for `{field}`: {value} (allowed: {allowed})")]
pub struct ConfigError {
    /// The configuration key or CLI flag name (without dashes).
    pub field: String,
    /// The offending value as given.
    pub value: String,
    /// What would have been accepted.
    pub allowed: String,
}

impl ConfigError {
    /// Builds an error for `field` holding `value`.
    pub fn new(
        field: impl Into<String>,
        value: impl std::fmt::Display,
        allowed: impl Into<String>,
    ) -> Self {
        Self {
            field: field.into(),
            value: short_number(value.to_string()),
            allowed: allowed.into(),
        }
    }
}

/// A number as a message shows it: a very small or large one (`1e-300`
/// displays with 300 digits) in short scientific form, which still
/// round-trips; integers and plain values as they are.
fn short_number(text: String) -> String {
    match text.parse::<f64>() {
        Ok(x) if x != 0.0 && x.is_finite() && !(1e-3..1e7).contains(&x.abs()) => format!("{x:e}"),
        _ => text,
    }
}

/// A simulation that could not be completed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("simulation failed at t = {t:.9e} s: {message}")]
pub struct SimulationError {
    /// Time reached, s.
    pub t: f64,
    /// The segment (1-based, between masses n and n+1) involved, if any.
    pub segment: Option<usize>,
    /// What happened, in words.
    pub message: String,
    /// What the solver said, as a value (callers match on it, never on
    /// the message).
    pub cause: SolverError,
    /// The solution recorded up to the failure (when the run recorded one).
    pub partial: Option<Box<crate::solve::Trajectory>>,
}

impl SimulationError {
    pub(crate) fn from_solver(e: SolverError, segment: Option<usize>) -> Self {
        let t = match &e {
            SolverError::InitialState(_) => 0.0,
            SolverError::StepSizeTooSmall { t, .. }
            | SolverError::TooManySteps { t, .. }
            | SolverError::Cancelled { t } => *t,
        };
        // The time is the error's own field (its message shows it once).
        let message = match &e {
            SolverError::StepSizeTooSmall { h, cause, .. } => match cause {
                Some(c) => format!("step size {h:.3e} s too small: {c}"),
                None => format!("step size {h:.3e} s too small"),
            },
            SolverError::TooManySteps { max_steps, .. } => format!(
                "more than {max_steps} steps were needed; raise max-steps or loosen the tolerances"
            ),
            SolverError::Cancelled { .. } => "cancelled".to_string(),
            SolverError::InitialState(_) => e.to_string(),
        };
        Self {
            t,
            segment,
            message,
            cause: e,
            partial: None,
        }
    }

    /// The same error carrying the samples recorded before it.
    pub(crate) fn with_partial(mut self, partial: Option<Box<crate::solve::Trajectory>>) -> Self {
        self.partial = partial;
        self
    }
}

/// Shard folders that cannot be merged (mixed specs, missing or
/// duplicated points): bad input, like a [`ConfigError`].
#[derive(Debug, Clone, PartialEq)]
pub struct MergeError {
    /// Every problem found, one sentence each.
    pub problems: Vec<String>,
    /// Commands that would fill in the missing points.
    pub rerun: Vec<String>,
}

impl std::fmt::Display for MergeError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "cannot merge the shards:")?;
        for p in &self.problems {
            write!(f, "\n  - {p}")?;
        }
        if !self.rerun.is_empty() {
            write!(f, "\nrun what is missing, then merge again:")?;
            for c in &self.rerun {
                write!(f, "\n  {c}")?;
            }
        }
        Ok(())
    }
}

impl std::error::Error for MergeError {}

/// An element of an OpenSim model file (`model::opensim::osim`) that
/// could not be read: bad input, like a [`ConfigError`].
#[derive(Debug, Clone, PartialEq)]
pub struct OsimError {
    /// The element: its path from the document root (muscles by name) and
    /// its line.
    pub element: String,
    /// What is wrong with it.
    pub message: String,
}

impl std::fmt::Display for OsimError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.element, self.message)
    }
}

impl std::error::Error for OsimError {}

/// Any error of the library.
#[derive(Debug, thiserror::Error)]
pub enum Error {
    /// Bad input.
    #[error(transparent)]
    Config(#[from] ConfigError),
    /// A run that failed.
    #[error(transparent)]
    Simulation(#[from] SimulationError),
    /// Shards that cannot be merged (bad input).
    #[error(transparent)]
    Merge(#[from] MergeError),
    /// An OpenSim model file that cannot be used (bad input; the message
    /// names the element).
    #[error(transparent)]
    Osim(#[from] OsimError),
    /// A file could not be read or written.
    #[error("{path}: {source}")]
    Io {
        /// The file.
        path: String,
        /// The cause.
        source: std::io::Error,
    },
    /// Anything else (message in words).
    #[error("{0}")]
    Other(String),
}

impl Error {
    /// Wraps an I/O error with the path it concerns.
    pub fn io(path: impl AsRef<std::path::Path>, source: std::io::Error) -> Self {
        Error::Io {
            path: path.as_ref().display().to_string(),
            source,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_simulation_states_its_time_once() {
        for e in [
            SolverError::StepSizeTooSmall {
                t: 0.25,
                h: 0.0,
                cause: None,
            },
            SolverError::TooManySteps {
                t: 0.25,
                max_steps: 10,
            },
            SolverError::Cancelled { t: 0.25 },
        ] {
            let text = SimulationError::from_solver(e, None).to_string();
            assert_eq!(text.matches("t = ").count(), 1, "{text}");
            assert!(text.contains("2.500000000e-1 s"), "{text}");
        }
    }

    #[test]
    fn numbers_in_messages_are_short() {
        let e = ConfigError::new("rtol", 1e-300, "1e-13 <= rtol <= 1e-2");
        assert_eq!(e.value, "1e-300");
        assert_eq!(ConfigError::new("mass", 1e308, "").value, "1e308");
        assert_eq!(ConfigError::new("load", 0.25, "").value, "0.25");
        assert_eq!(ConfigError::new("curvature", 1e-9, "").value, "1e-9");
        assert_eq!(ConfigError::new("masses", 3, "").value, "3");
        assert_eq!(
            ConfigError::new("fibre", "\"medium\"", "").value,
            "\"medium\""
        );
    }
}
