//! The process model without a transport. A [`Task`] is a stage of the stack (its config, its
//! input and output, the side inputs it reads, what it makes of one input); a [`Driver`] makes
//! every decision of the stage's loop as a state machine; the executors drive it — `runtime`'s
//! processes over iceoryx2, the in-process runner, a recording's replay — and only move
//! samples. The pieces the executors share: [`Received`], [`Schedule`], [`Standby`], the
//! [`commands::CommandPicker`] of a source, the [`faults::FaultBook`], the [`ConfigFacts`] a
//! process tells the supervisor, the stack's [`Role`]s.

pub mod commands;
pub mod driver;
pub mod facts;
pub mod faults;
pub mod mode;
pub mod received;
pub mod role;
pub mod schedule;
pub mod source;
pub mod standby;
pub mod task;

pub use driver::{Cycle, Driver, DriverSetup, Send, Turn};
pub use facts::ConfigFacts;
pub use mode::ClockMode;
pub use received::Received;
pub use role::Role;
pub use schedule::{Due, Schedule};
pub use source::{Command, Source, TickSamples};
pub use standby::{Output, Standby};
pub use task::{Setup, SideInput, SideSample, Task};
