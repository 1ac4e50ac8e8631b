//! `supervisor ctl drive` and `supervisor ctl teleop`: an operator's velocity command to a run
//! whose launch file takes them (`operator`), its deadman kept alive while it is held.
//!
//! Keys (`teleop`): ↑/w faster, ↓/s slower (or back), ←/a turn left, →/d turn right, z/c step
//! left/right, space stand, q quit. Each press changes the command by a step; the command is
//! sent ten times a second, each valid for [`DEADMAN_S`] of sim time, so a teleop that quits
//! or dies leaves the robot to the launch file's `operator` (resume the scenario, or stand)
//! within half a second.

use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use shm_types::{Gait, OperatorCommand, WireEnum};

use crate::ctl::{CtlClient, Request};

/// The deadman of a held command (`drive` without `--for`, `teleop`), s of sim time.
pub const DEADMAN_S: f64 = 0.5;
/// How often a held command is renewed (wall time): five renewals per deadman at real time.
pub const RENEW: Duration = Duration::from_millis(100);
/// How long one request may wait for its answer (a lockstep hold is a few ticks away).
const ANSWER_TIMEOUT: Duration = Duration::from_secs(10);

/// What an operator asks: a gait and the velocities of the heading frame.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Ask {
    pub trot: bool,
    pub forward_mps: f64,
    pub lateral_mps: f64,
    pub yaw_rate_rad_s: f64,
}

impl Ask {
    pub const STAND: Ask = Ask {
        trot: false,
        forward_mps: 0.0,
        lateral_mps: 0.0,
        yaw_rate_rad_s: 0.0,
    };

    /// `ctl drive`'s ask: stand, or trot at these heading-frame velocities.
    pub fn drive(stand: bool, forward_mps: f64, lateral_mps: f64, yaw_rate_rad_s: f64) -> Ask {
        match stand {
            true => Ask::STAND,
            false => Ask {
                trot: true,
                forward_mps,
                lateral_mps,
                yaw_rate_rad_s,
            },
        }
    }

    /// The command on the wire, valid for `valid_for_s` (the supervisor stamps it).
    pub fn command(&self, valid_for_s: f64) -> OperatorCommand {
        OperatorCommand {
            gait: if self.trot { Gait::Trot } else { Gait::Stand }.to_wire(),
            forward_mps: self.forward_mps,
            lateral_mps: self.lateral_mps,
            yaw_rate_rad_s: self.yaw_rate_rad_s,
            valid_for_s,
            ..Default::default()
        }
    }

    /// `trot 0.30 m/s fwd, 0.00 m/s left, 0.20 rad/s yaw` or `stand`.
    pub fn describe(&self) -> String {
        if self.trot {
            format!(
                "trot {:+.2} m/s forward, {:+.2} m/s left, {:+.2} rad/s yaw",
                self.forward_mps, self.lateral_mps, self.yaw_rate_rad_s
            )
        } else {
            "stand".to_owned()
        }
    }
}

/// A key of the teleop, decoded.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Key {
    Faster,
    Slower,
    Left,
    Right,
    StepLeft,
    StepRight,
    Stand,
    Quit,
}

/// The teleop's steps per key press.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Steps {
    pub speed_mps: f64,
    pub yaw_rate_rad_s: f64,
}

/// The command after `key` (`None`: quit). A motion key starts the trot.
pub fn apply(ask: Ask, key: Key, steps: Steps) -> Option<Ask> {
    let mut a = ask;
    let round = |x: f64| (x * 1000.0).round() / 1000.0;
    match key {
        Key::Quit => return None,
        Key::Stand => return Some(Ask::STAND),
        Key::Faster => a.forward_mps = round(a.forward_mps + steps.speed_mps),
        Key::Slower => a.forward_mps = round(a.forward_mps - steps.speed_mps),
        Key::StepLeft => a.lateral_mps = round(a.lateral_mps + steps.speed_mps),
        Key::StepRight => a.lateral_mps = round(a.lateral_mps - steps.speed_mps),
        Key::Left => a.yaw_rate_rad_s = round(a.yaw_rate_rad_s + steps.yaw_rate_rad_s),
        Key::Right => a.yaw_rate_rad_s = round(a.yaw_rate_rad_s - steps.yaw_rate_rad_s),
    }
    a.trot = true;
    Some(a)
}

fn send(client: &CtlClient, ask: &Ask, valid_for_s: f64) -> Result<String> {
    let (ok, text) = client.call(&Request::Drive(ask.command(valid_for_s)), ANSWER_TIMEOUT)?;
    if !ok {
        anyhow::bail!("{text}");
    }
    Ok(text)
}

/// `ctl drive`: with `for_s`, one command valid that long; without, the command renewed until
/// Ctrl-C (or SIGTERM), then left to run out.
pub fn drive(client: &CtlClient, ask: Ask, for_s: Option<f64>) -> Result<()> {
    let who = client.run_label(ANSWER_TIMEOUT);
    if let Some(s) = for_s {
        println!(
            "{who}: {} for {s} s: {}",
            ask.describe(),
            send(client, &ask, s)?
        );
        return Ok(());
    }
    println!(
        "{who}: {}: {} (held until Ctrl-C)",
        ask.describe(),
        send(client, &ask, DEADMAN_S)?
    );
    while client.wait(RENEW) {
        send(client, &ask, DEADMAN_S)?;
    }
    println!("released: the command runs out within {DEADMAN_S} s");
    Ok(())
}

/// The terminal in raw mode while the teleop runs (restored on every way out).
struct RawMode;

impl RawMode {
    fn on() -> Result<Self> {
        crossterm::terminal::enable_raw_mode()
            .context("the teleop needs a terminal (raw mode could not be set)")?;
        Ok(Self)
    }
}

impl Drop for RawMode {
    fn drop(&mut self) {
        let _ = crossterm::terminal::disable_raw_mode();
    }
}

fn key_of(event: &crossterm::event::Event) -> Option<Key> {
    use crossterm::event::{Event, KeyCode, KeyEventKind, KeyModifiers};
    let Event::Key(k) = event else {
        return None;
    };
    if k.kind == KeyEventKind::Release {
        return None;
    }
    if k.modifiers.contains(KeyModifiers::CONTROL) && k.code == KeyCode::Char('c') {
        return Some(Key::Quit);
    }
    Some(match k.code {
        KeyCode::Up | KeyCode::Char('w') => Key::Faster,
        KeyCode::Down | KeyCode::Char('s') => Key::Slower,
        KeyCode::Left | KeyCode::Char('a') => Key::Left,
        KeyCode::Right | KeyCode::Char('d') => Key::Right,
        KeyCode::Char('z') => Key::StepLeft,
        KeyCode::Char('c') => Key::StepRight,
        KeyCode::Char(' ') => Key::Stand,
        KeyCode::Char('q') | KeyCode::Esc => Key::Quit,
        _ => return None,
    })
}

/// `ctl teleop`: keys in the terminal, the command shown live and renewed ten times a second.
pub fn teleop(client: &CtlClient, steps: Steps) -> Result<()> {
    println!("teleop of {}", client.run_label(ANSWER_TIMEOUT));
    println!(
        "teleop: ↑/w ↓/s speed, ←/a →/d turn, z/c step sideways, space stand, q quit (steps {} m/s, {} rad/s)",
        steps.speed_mps, steps.yaw_rate_rad_s
    );
    let _raw = RawMode::on()?;
    print!("the scenario drives until the first key");
    use std::io::Write;
    let _ = std::io::stdout().flush();
    let mut ask = Ask::STAND;
    // Nothing is sent before the first key: a teleop started beside a trot does not stop it.
    let mut held = false;
    let mut last_sent: Option<Instant> = None;
    let mut answer = String::from("nothing sent");
    loop {
        let due = last_sent.map_or(RENEW, |t| RENEW.saturating_sub(t.elapsed()));
        if crossterm::event::poll(due).context("reading the terminal")? {
            let event = crossterm::event::read().context("reading the terminal")?;
            match key_of(&event).map(|k| apply(ask, k, steps)) {
                Some(None) => break,
                Some(Some(a)) => {
                    ask = a;
                    held = true;
                    // A change goes out at once.
                    last_sent = None;
                }
                None => {}
            }
        }
        if held && last_sent.is_none_or(|t| t.elapsed() >= RENEW) {
            answer = send(client, &ask, DEADMAN_S)?;
            last_sent = Some(Instant::now());
            print!("\r\x1b[2K{} | {answer}", ask.describe());
            let _ = std::io::stdout().flush();
        }
    }
    drop(_raw);
    println!(
        "\r\nteleop: quit ({}; {answer}); the command runs out within {DEADMAN_S} s",
        ask.describe()
    );
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    const STEPS: Steps = Steps {
        speed_mps: 0.1,
        yaw_rate_rad_s: 0.2,
    };

    #[test]
    fn a_motion_key_starts_the_trot_and_steps_the_command() {
        let a = apply(Ask::STAND, Key::Faster, STEPS).unwrap();
        assert!(a.trot);
        assert_eq!(a.forward_mps, 0.1);
        let a = apply(apply(a, Key::Faster, STEPS).unwrap(), Key::Left, STEPS).unwrap();
        assert_eq!((a.forward_mps, a.yaw_rate_rad_s), (0.2, 0.2));
        let a = apply(a, Key::StepRight, STEPS).unwrap();
        assert_eq!(a.lateral_mps, -0.1);
        // Steps do not accumulate rounding: ten presses are 1.0 exactly.
        let mut b = Ask::STAND;
        for _ in 0..10 {
            b = apply(b, Key::Faster, STEPS).unwrap();
        }
        assert_eq!(b.forward_mps, 1.0);
    }

    #[test]
    fn space_stands_and_q_quits() {
        let a = apply(Ask::STAND, Key::Faster, STEPS).unwrap();
        assert_eq!(apply(a, Key::Stand, STEPS), Some(Ask::STAND));
        assert_eq!(apply(a, Key::Quit, STEPS), None);
        let stand = Ask::STAND.command(DEADMAN_S);
        assert_eq!(Gait::from_wire(stand.gait), Some(Gait::Stand));
        assert_eq!(stand.valid_for_s, DEADMAN_S);
    }

    #[test]
    fn arrows_and_letters_are_the_same_keys() {
        use crossterm::event::{Event, KeyCode, KeyEvent, KeyModifiers};
        let key = |c| key_of(&Event::Key(KeyEvent::new(c, KeyModifiers::NONE)));
        assert_eq!(key(KeyCode::Up), key(KeyCode::Char('w')));
        assert_eq!(key(KeyCode::Left), Some(Key::Left));
        assert_eq!(key(KeyCode::Char(' ')), Some(Key::Stand));
        assert_eq!(key(KeyCode::Char('x')), None);
        let ctrl_c = Event::Key(KeyEvent::new(KeyCode::Char('c'), KeyModifiers::CONTROL));
        assert_eq!(key_of(&ctrl_c), Some(Key::Quit));
    }
}
