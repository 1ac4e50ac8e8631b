//! Every configuration file of the project is RON, read through [`load`]: a file that does not
//! parse, misses a field or has an unknown one is refused with its path, line, column and the
//! field; a file that parses is then checked by its type's [`Validate`] for physically invalid
//! values, again naming the file and the field.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// Why a configuration file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    #[error("{path}: cannot read the file: {source}")]
    Read {
        path: PathBuf,
        #[source]
        source: std::io::Error,
    },
    #[error("{path}:{line}:{column}: {message}")]
    Parse {
        path: PathBuf,
        line: usize,
        column: usize,
        message: String,
    },
    #[error("{path}: field `{field}`: {reason}")]
    Invalid {
        path: PathBuf,
        field: String,
        reason: String,
    },
}

/// One invalid value found by [`Validate`]: the field's path inside the file and why.
#[derive(Debug, Clone, PartialEq)]
pub struct Invalid {
    pub field: String,
    pub reason: String,
}

impl Invalid {
    pub fn new(field: impl Into<String>, reason: impl Into<String>) -> Self {
        Self {
            field: field.into(),
            reason: reason.into(),
        }
    }
}

/// Physical validity of a configuration, checked after it parsed.
pub trait Validate {
    /// Ok, or the first invalid field.
    fn validate(&self) -> Result<(), Invalid>;
}

/// Reads, parses and validates the RON file at `path`.
pub fn load<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = std::fs::read_to_string(path).map_err(|source| ConfigError::Read {
        path: path.to_owned(),
        source,
    })?;
    parse(path, &text)
}

/// Parses and validates RON `text` that came from `path` (named in errors).
pub fn parse<T: DeserializeOwned + Validate>(path: &Path, text: &str) -> Result<T, ConfigError> {
    let value: T =
        ron::Options::default()
            .from_str(text)
            .map_err(|e: ron::error::SpannedError| ConfigError::Parse {
                path: path.to_owned(),
                line: e.span.start.line,
                column: e.span.start.col,
                message: e.code.to_string(),
            })?;
    value.validate().map_err(|i| ConfigError::Invalid {
        path: path.to_owned(),
        field: i.field,
        reason: i.reason,
    })?;
    Ok(value)
}

/// Checks shared by the validators.
pub mod check {
    use super::Invalid;

    /// `value` must be finite and > 0.
    pub fn positive(field: &str, value: f64) -> Result<(), Invalid> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(Invalid::new(field, format!("must be > 0, got {value}")))
        }
    }

    /// `value` must be finite and ≥ 0.
    pub fn non_negative(field: &str, value: f64) -> Result<(), Invalid> {
        if value.is_finite() && value >= 0.0 {
            Ok(())
        } else {
            Err(Invalid::new(field, format!("must be ≥ 0, got {value}")))
        }
    }

    /// Every value must be finite.
    pub fn finite(field: &str, values: &[f64]) -> Result<(), Invalid> {
        match values.iter().find(|v| !v.is_finite()) {
            None => Ok(()),
            Some(v) => Err(Invalid::new(field, format!("must be finite, got {v}"))),
        }
    }

    /// `lo < hi`, both finite.
    pub fn range(field: &str, lo: f64, hi: f64) -> Result<(), Invalid> {
        if lo.is_finite() && hi.is_finite() && lo < hi {
            Ok(())
        } else {
            Err(Invalid::new(
                field,
                format!("needs lower < upper, got ({lo}, {hi})"),
            ))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use serde::Deserialize;

    #[derive(Debug, Deserialize)]
    #[serde(deny_unknown_fields)]
    struct Thing {
        mass_kg: f64,
        #[allow(dead_code)]
        name: String,
    }

    impl Validate for Thing {
        fn validate(&self) -> Result<(), Invalid> {
            check::positive("mass_kg", self.mass_kg)
        }
    }

    #[test]
    fn parse_error_names_file_line_column() {
        let e = parse::<Thing>(Path::new("x.ron"), "(\n  mass_kg: 1.0,\n  nme: \"a\",\n)")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("x.ron:3:"), "{e}");
        assert!(e.contains("nme"), "{e}");
    }

    #[test]
    fn missing_field_is_named() {
        let e = parse::<Thing>(Path::new("y.ron"), "(mass_kg: 1.0)")
            .unwrap_err()
            .to_string();
        assert!(e.contains("y.ron:") && e.contains("name"), "{e}");
    }

    #[test]
    fn invalid_value_names_field() {
        let e = parse::<Thing>(Path::new("z.ron"), "(mass_kg: -1.0, name: \"a\")")
            .unwrap_err()
            .to_string();
        assert_eq!(e, "z.ron: field `mass_kg`: must be > 0, got -1");
    }
}
