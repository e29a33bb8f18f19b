//! Validation errors shared by the stage parameter types.
//!
//! Every stage kind parses its parameters (a TOML table) with serde into a typed struct and then
//! checks ranges and consistency. A failed check is an [`Invalid`]: the key path inside the
//! stage's table and a message that says what would be valid. The engine turns it into a
//! diagnostic with the pipeline file, line and column.

/// One invalid parameter value.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    /// Dotted key path relative to the stage table, e.g. `column.height` or `blocks[0].x1`.
    pub path: String,
    /// Lower-case message without a trailing period that says what would be valid.
    pub message: String,
}

impl Invalid {
    /// Creates an error for `path`.
    pub fn new(path: impl Into<String>, message: impl Into<String>) -> Self {
        Invalid {
            path: path.into(),
            message: message.into(),
        }
    }
}

impl std::fmt::Display for Invalid {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "{}: {}", self.path, self.message)
    }
}

/// Checks that `value` is finite and inside `[lo, hi]`.
pub fn check_range(path: &str, value: f64, lo: f64, hi: f64) -> Result<(), Invalid> {
    if !value.is_finite() || value < lo || value > hi {
        return Err(Invalid::new(
            path,
            format!("must be a finite number in [{lo}, {hi}], got {value}"),
        ));
    }
    Ok(())
}

/// Checks that `value` is finite and strictly positive.
pub fn check_positive(path: &str, value: f64) -> Result<(), Invalid> {
    if !value.is_finite() || value <= 0.0 {
        return Err(Invalid::new(
            path,
            format!("must be a finite number > 0, got {value}"),
        ));
    }
    Ok(())
}
