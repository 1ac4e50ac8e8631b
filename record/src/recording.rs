//! A recording error never stops the run: a file whose write fails is abandoned (its later
//! samples are not written, so it ends with a hole, not with garbage), the error is counted,
//! said once on stderr and in events.jsonl, and summarized in summary.json's `recording`.

use std::collections::BTreeMap;

use results::RecordingFigures;

#[derive(Debug, Default)]
pub struct RecordingErrors {
    /// The first error of each failed file.
    failed: BTreeMap<String, String>,
    /// Failed files not yet reported in events.jsonl.
    unreported: Vec<(String, String)>,
    /// Failed writes, and samples not written to a failed file.
    errors: u64,
}

impl RecordingErrors {
    /// A write to `file` failed.
    pub fn failed(&mut self, file: &str, e: impl std::fmt::Display) {
        self.errors += 1;
        if !self.failed.contains_key(file) {
            let message = e.to_string();
            eprintln!("supervisor: writing {file} failed (the run goes on without it): {message}");
            self.failed.insert(file.to_owned(), message.clone());
            self.unreported.push((file.to_owned(), message));
        }
    }

    /// Whether `file` has failed: its writes are skipped, each counted.
    pub fn skip(&mut self, file: &str) -> bool {
        let failed = self.failed.contains_key(file);
        if failed {
            self.errors += 1;
        }
        failed
    }

    /// Runs `write` for `file` unless it has failed; records its error.
    pub fn write<E: std::fmt::Display>(
        &mut self,
        file: &str,
        write: impl FnOnce() -> Result<(), E>,
    ) {
        if !self.skip(file)
            && let Err(e) = write()
        {
            self.failed(file, e);
        }
    }

    /// The failures not yet reported, to be logged as events.
    pub fn take_unreported(&mut self) -> Vec<(String, String)> {
        std::mem::take(&mut self.unreported)
    }

    pub fn figures(&self) -> RecordingFigures {
        RecordingFigures {
            errors: self.errors,
            first_errors: self.failed.clone(),
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_failed_file_is_reported_once_and_skipped_after() {
        let mut r = RecordingErrors::default();
        let mut writes = 0;
        for k in 0..5 {
            r.write("truth.csv", || {
                writes += 1;
                if k >= 2 { Err("disk full") } else { Ok(()) }
            });
        }
        assert_eq!(writes, 3, "no write after the first failure");
        assert_eq!(
            r.take_unreported(),
            [("truth.csv".to_owned(), "disk full".to_owned())]
        );
        assert!(r.take_unreported().is_empty());
        let f = r.figures();
        assert_eq!(f.errors, 3);
        assert_eq!(f.first_errors["truth.csv"], "disk full");
    }
}
