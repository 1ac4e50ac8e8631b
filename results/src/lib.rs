//! What a run leaves behind, as types.
//!
//! - [`Summary`]: `summary.json`, written once at the end of a run;
//! - [`EventLine`] and [`Event`]: `events.jsonl`, one line per event as it happens.
//!
//! The supervisor writes them; the offline tools and the tests read them back through the same
//! types, so a renamed field is a compile error in every reader, never a silent default.

mod event;
mod summary;

pub use event::{DeadlockLink, Event, EventLine, MissCause, read_events};
pub use summary::*;

/// The file names of a run folder.
pub mod files {
    pub const SUMMARY: &str = "summary.json";
    pub const EVENTS: &str = "events.jsonl";
}
