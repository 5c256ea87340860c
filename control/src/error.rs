//! Errors of the control layer.

/// Why a law or automaton produced no command.
#[derive(Debug, Clone, Copy, PartialEq, Eq, thiserror::Error)]
pub enum ControlError {
    /// An input was NaN or infinite; the string names which one.
    #[error("non-finite input: {0}")]
    NonFinite(&'static str),
    /// A geometric quantity is undefined, for example the bearing of a zero-length vector.
    #[error("degenerate geometry: {0}")]
    Degenerate(&'static str),
}

/// Returns `Err(NonFinite(what))` unless every value is finite.
#[inline]
pub fn ensure_finite(what: &'static str, values: &[f64]) -> Result<(), ControlError> {
    if values.iter().all(|v| v.is_finite()) { Ok(()) } else { Err(ControlError::NonFinite(what)) }
}
