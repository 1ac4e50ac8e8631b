//! What a port made of a received sample: valid, a lockstep withheld marker, or rejected. The
//! transports check samples ([`shm_types::Sample::is_finite`], the producer, the contract
//! version); the nodes act on the verdict.

use shm_types::{Header, ProducerKind, Sample, WireEnum};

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
    /// The verdict on `sample` as it arrived, from a producer of kind `expected` (`None`: any):
    /// its header is trusted when it is of this contract's version, from the expected kind and
    /// at a finite sim time; then it is a withheld marker, or valid when every value is finite
    /// and consistent, or refused with its header. An untrusted one is refused without.
    pub fn of(sample: T, expected: Option<ProducerKind>) -> Self {
        let header = *sample.header();
        let from_expected = expected.is_none_or(|k| header.producer.kind == k.to_wire());
        let trusted = header.is_compatible() && from_expected && header.sim_time_s.is_finite();
        if trusted && header.is_withheld() {
            Received::Withheld(header)
        } else if trusted && sample.is_finite() && sample.is_consistent() {
            Received::Valid(sample)
        } else {
            Received::Rejected(trusted.then_some(header))
        }
    }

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

#[cfg(test)]
mod tests {
    use super::*;
    use shm_types::{ProducerId, StateEstimate, header_flags};

    fn estimate() -> StateEstimate {
        let mut e = StateEstimate {
            orientation_wxyz: [1.0, 0.0, 0.0, 0.0],
            ..Default::default()
        };
        e.header = Header::new(
            3,
            0.003,
            ProducerId::new(ProducerKind::Estimator, 0),
            Default::default(),
        );
        e
    }

    #[test]
    fn a_sample_is_valid_withheld_or_refused_with_or_without_its_header() {
        let from = Some(ProducerKind::Estimator);
        assert!(matches!(Received::of(estimate(), from), Received::Valid(_)));
        let mut w = estimate();
        w.header.flags |= header_flags::WITHHELD;
        assert!(matches!(Received::of(w, from), Received::Withheld(h) if h.tick == 3));
        let mut nan = estimate();
        nan.position_m[0] = f64::NAN;
        assert!(matches!(
            Received::of(nan, from),
            Received::Rejected(Some(_))
        ));
        // From another kind of producer: nothing of it is trusted.
        assert!(matches!(
            Received::of(estimate(), Some(ProducerKind::Planner)),
            Received::Rejected(None)
        ));
    }
}
