//! Integration tests live in `tests/`; see `tests/common` for how runs are started.
