//! The run's clock mode.

use clap::ValueEnum;

/// How simulated time relates to wall-clock time.
#[derive(Clone, Copy, Debug, PartialEq, Eq, ValueEnum, serde::Deserialize, serde::Serialize)]
#[serde(rename_all = "lowercase")]
pub enum ClockMode {
    /// The sim advances tick k only when the command for tick k has arrived: deterministic,
    /// faster than real time.
    Lockstep,
    /// The sim steps on a fixed wall-clock period; a late command is counted and the previous
    /// one held.
    Realtime,
}

impl ClockMode {
    pub fn as_str(self) -> &'static str {
        match self {
            ClockMode::Lockstep => "lockstep",
            ClockMode::Realtime => "realtime",
        }
    }
}
