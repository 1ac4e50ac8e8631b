//! Every configuration file of the project is RON, read through [`load`]: a file that does not
//! parse, misses a field or has an unknown one is refused with its path, line, column and the
//! field; a file that parses is then checked by its type's [`Validate`] for physically invalid
//! values, again naming the file and the field.

use std::path::{Path, PathBuf};

use serde::de::DeserializeOwned;

/// Why a configuration file was refused.
#[derive(Debug, thiserror::Error)]
pub enum ConfigError {
    // The io error is in the message, not a `#[source]`: a chain printed with `{:#}` would
    // tell it twice.
    #[error("{path}: cannot read the file: {error}")]
    Read {
        path: PathBuf,
        error: std::io::Error,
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

/// The largest configuration file, bytes (the largest shipped is a few kB).
pub const MAX_FILE_BYTES: u64 = 16 << 20;

/// Reads, parses and validates the RON file at `path`.
pub fn load<T: DeserializeOwned + Validate>(path: &Path) -> Result<T, ConfigError> {
    let text = read_text(path).map_err(|error| ConfigError::Read {
        path: path.to_owned(),
        error,
    })?;
    parse(path, &text)
}

/// The text of the regular file at `path`, at most [`MAX_FILE_BYTES`]: a FIFO, a device or a
/// folder given as a config is refused at once instead of blocking or filling the memory.
pub fn read_text(path: &Path) -> std::io::Result<String> {
    read_regular(path, MAX_FILE_BYTES, 0)
}

/// The text of the regular file at `path`, opened without blocking (and with `open_flags`, e.g.
/// `O_NOFOLLOW`); refused when it is no regular file or longer than `max_bytes`.
pub fn read_regular(path: &Path, max_bytes: u64, open_flags: i32) -> std::io::Result<String> {
    use std::io::{Error, ErrorKind, Read};
    use std::os::unix::fs::OpenOptionsExt;
    let file = std::fs::OpenOptions::new()
        .read(true)
        .custom_flags(libc::O_NONBLOCK | open_flags)
        .open(path)?;
    let meta = file.metadata()?;
    if !meta.is_file() {
        return Err(Error::new(ErrorKind::InvalidInput, "not a regular file"));
    }
    if meta.len() > max_bytes {
        return Err(Error::new(
            ErrorKind::InvalidInput,
            format!("{} bytes: at most {max_bytes}", meta.len()),
        ));
    }
    let mut text = String::new();
    file.take(max_bytes).read_to_string(&mut text)?;
    Ok(text)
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

    /// A value as an error shows it: 1e300 as `1e300`, not three hundred digits.
    pub fn shown(v: f64) -> String {
        if v.is_finite() && v != 0.0 && !(1e-4..1e9).contains(&v.abs()) {
            format!("{v:e}")
        } else {
            format!("{v}")
        }
    }

    /// `value` must be finite and > 0.
    pub fn positive(field: &str, value: f64) -> Result<(), Invalid> {
        if value.is_finite() && value > 0.0 {
            Ok(())
        } else {
            Err(Invalid::new(
                field,
                format!("must be > 0, got {}", shown(value)),
            ))
        }
    }

    /// `value` must be finite and ≥ 0.
    pub fn non_negative(field: &str, value: f64) -> Result<(), Invalid> {
        if value.is_finite() && value >= 0.0 {
            Ok(())
        } else {
            Err(Invalid::new(
                field,
                format!("must be ≥ 0, got {}", shown(value)),
            ))
        }
    }

    /// `value` must be finite and in `[lo, hi]`: the physical range of the field.
    pub fn within(field: &str, value: f64, lo: f64, hi: f64) -> Result<(), Invalid> {
        if value.is_finite() && (lo..=hi).contains(&value) {
            Ok(())
        } else {
            Err(Invalid::new(
                field,
                format!(
                    "must be in [{}, {}], got {}",
                    shown(lo),
                    shown(hi),
                    shown(value)
                ),
            ))
        }
    }

    /// `value` must be finite, > 0 and ≤ `hi`.
    pub fn up_to(field: &str, value: f64, hi: f64) -> Result<(), Invalid> {
        if value.is_finite() && value > 0.0 && value <= hi {
            Ok(())
        } else {
            Err(Invalid::new(
                field,
                format!("must be > 0 and ≤ {}, got {}", shown(hi), shown(value)),
            ))
        }
    }

    /// Every value must be finite.
    pub fn finite(field: &str, values: &[f64]) -> Result<(), Invalid> {
        match values.iter().find(|v| !v.is_finite()) {
            None => Ok(()),
            Some(v) => Err(Invalid::new(
                field,
                format!("must be finite, got {}", shown(*v)),
            )),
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
