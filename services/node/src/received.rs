//! What a port made of a received sample: valid, a lockstep withheld marker, or rejected. The
//! transports check samples ([`shm_types::Sample::is_finite`], the producer, the contract
//! version); the nodes act on the verdict.

use shm_types::{Header, Sample};

/// What a port made of a received sample.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Received<T> {
    Valid(T),
    /// Lockstep: the producer publishes nothing for this tick (a marker flagged
    /// [`shm_types::header_flags::WITHHELD`]).
    Withheld(Header),
    /// Wrong contract version, a non-finite or inconsistent value, or an unexpected producer:
    /// counted, never used. The header is given when it can be trusted (this contract version,
    /// the expected kind of producer): in lockstep the producer has done that tick.
    Rejected(Option<Header>),
}

impl<T: Sample> Received<T> {
    /// The tick the producer has done with this sample, if that can be trusted: a valid sample,
    /// a withheld marker, or a sample refused for its payload only.
    pub fn done_tick(&self) -> Option<u64> {
        match self {
            Received::Valid(v) => Some(v.header().tick),
            Received::Withheld(h) | Received::Rejected(Some(h)) => Some(h.tick),
            Received::Rejected(None) => None,
        }
    }

    /// The first tick the producer has not answered yet, as this sample says
    /// ([`Header::next`]), if it can be trusted.
    pub fn next_tick(&self) -> Option<u64> {
        match self {
            Received::Valid(v) => Some(v.header().next()),
            Received::Withheld(h) | Received::Rejected(Some(h)) => Some(h.next()),
            Received::Rejected(None) => None,
        }
    }

    /// The producer of the sample, if it can be trusted.
    pub fn producer(&self) -> Option<shm_types::ProducerId> {
        match self {
            Received::Valid(v) => Some(v.header().producer),
            Received::Withheld(h) | Received::Rejected(Some(h)) => Some(h.producer),
            Received::Rejected(None) => None,
        }
    }

    pub fn valid(self) -> Option<T> {
        match self {
            Received::Valid(v) => Some(v),
            _ => None,
        }
    }
}
