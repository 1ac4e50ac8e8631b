//! The control state machine of §III-B-1 (Fig. 4). Its two main states are S2 (RF and LH in
//! stance, LF and RH in swing) and S2' (the other diagonal). The sub-states S0, S1, S3 (a stance
//! leg lifting off, a swing leg touching down early) do not change the control: the legs keep their
//! phase control until S4, when both swing legs have touched down, and then the pairs swap.

use shm_types::{Leg, NUM_LEGS};

/// Which diagonal is in stance.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum MainState {
    /// S2: RF and LH in stance, LF and RH in swing.
    S2,
    /// S2': LF and RH in stance, RF and LH in swing.
    S2Prime,
}

impl MainState {
    /// Whether `leg` is in stance in this state.
    pub fn is_stance(self, leg: Leg) -> bool {
        matches!(
            (self, leg),
            (MainState::S2, Leg::RF | Leg::LH) | (MainState::S2Prime, Leg::LF | Leg::RH)
        )
    }

    pub fn other(self) -> Self {
        match self {
            MainState::S2 => MainState::S2Prime,
            MainState::S2Prime => MainState::S2,
        }
    }

    /// The two swing legs.
    pub fn swing_legs(self) -> [Leg; 2] {
        match self {
            MainState::S2 => [Leg::LF, Leg::RH],
            MainState::S2Prime => [Leg::RF, Leg::LH],
        }
    }
}

/// Why the pairs swapped.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Switch {
    /// S4: both swing legs touched down.
    Touchdown,
    /// The swing went on past its planned end by the timeout without both touchdowns.
    Timeout,
}

/// The state machine with its phase timer.
#[derive(Clone, Debug)]
pub struct StateMachine {
    pub state: MainState,
    /// Time in the current main state, s.
    pub phase_s: f64,
}

impl StateMachine {
    pub fn new(state: MainState) -> Self {
        Self {
            state,
            phase_s: 0.0,
        }
    }

    /// Advances by `dt_s` with the current contacts; returns the switch if one happened. A
    /// touchdown counts once `min_fraction` of the swing time `swing_s` has passed (a foot that
    /// just lifted can still read a force); after `swing_s + timeout_s` the pairs swap anyway.
    pub fn advance(
        &mut self,
        dt_s: f64,
        contact: &[bool; NUM_LEGS],
        swing_s: f64,
        min_fraction: f64,
        timeout_s: f64,
    ) -> Option<Switch> {
        self.phase_s += dt_s;
        let [a, b] = self.state.swing_legs();
        let both_down = contact[a.index()] && contact[b.index()];
        let switch = if both_down && self.phase_s >= min_fraction * swing_s {
            Some(Switch::Touchdown)
        } else if self.phase_s >= swing_s + timeout_s {
            Some(Switch::Timeout)
        } else {
            None
        };
        if switch.is_some() {
            self.state = self.state.other();
            self.phase_s = 0.0;
        }
        switch
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn diagonals_alternate_on_touchdown_of_both_swing_legs() {
        let mut m = StateMachine::new(MainState::S2);
        assert!(m.state.is_stance(Leg::RF) && m.state.is_stance(Leg::LH));
        let mut contact = [true, false, false, true];
        // S3: one swing leg (LF) down early: still S2.
        contact[Leg::LF.index()] = true;
        for _ in 0..300 {
            assert_eq!(m.advance(0.001, &contact, 0.25, 0.6, 0.08), None);
        }
        // S4: the other (RH) too, past the minimum fraction: swap.
        contact[Leg::RH.index()] = true;
        assert_eq!(
            m.advance(0.001, &contact, 0.25, 0.6, 0.08),
            Some(Switch::Touchdown)
        );
        assert_eq!(m.state, MainState::S2Prime);
        assert_eq!(m.phase_s, 0.0);
    }

    #[test]
    fn a_touchdown_right_after_liftoff_does_not_switch_but_the_timeout_does() {
        let mut m = StateMachine::new(MainState::S2Prime);
        let contact = [true; 4];
        assert_eq!(m.advance(0.01, &contact, 0.25, 0.6, 0.08), None);
        let none = [false; 4];
        let mut switched = None;
        for _ in 0..400 {
            if let Some(s) = m.advance(0.001, &none, 0.25, 0.6, 0.08) {
                switched = Some(s);
                break;
            }
        }
        assert_eq!(switched, Some(Switch::Timeout));
        assert_eq!(m.state, MainState::S2);
    }
}
