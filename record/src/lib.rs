//! A run's record, kept out of the real-time supervisor (as iceoryx2 keeps its recorder in
//! userland and copper its monitors apart): every sample the supervisor takes in goes through
//! [`Meters`] — the figures of summary.json ([`meters`], [`fidelity`], [`latency`],
//! [`leg_test`]), run.mcap and the live Foxglove view ([`mcap_log`], drawn by [`viz`]),
//! truth.csv and the series ([`record`]), the 3-D replay page ([`replay`]). The supervisor knows
//! it as a [`supervisor::recorder::Recorder`] opened by [`open`].

pub mod commands;
pub mod fidelity;
pub mod latency;
pub mod leg_test;
pub mod live_front;
pub mod mcap_log;
pub mod meters;
pub mod record;
pub mod recording;
pub mod replay;
pub mod summary;
pub mod teleop;
pub mod viz;

pub use summary::{Meters, Observer, human, open};
