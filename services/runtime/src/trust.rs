//! Who may publish to the stack: a sample is taken only from a port of a process the run's
//! supervisor started (or the supervisor itself, on its own services). A sample's header says
//! whatever its publisher wrote; iceoryx2's id of the publishing port does not (it is made from
//! the creating process's pid, its creation time and a counter, `UniqueSystemId`), so the port's
//! process is known, and `/proc` says whose child it is. A process on the bus that nobody started
//! (another terminal's script following docs/contract.md) is refused however valid its samples.

use std::collections::HashMap;
use std::sync::OnceLock;

/// The environment variable through which the supervisor tells its processes its pid (a
/// wrapper that forks leaves the real process a grandchild; its parent is not the supervisor).
pub const SUPERVISOR_PID_ENV: &str = "QV_SUPERVISOR_PID";

static SUPERVISOR: OnceLock<u32> = OnceLock::new();

/// The supervisor's pid as this process knows it: set by the supervisor for itself
/// ([`set_supervisor`]), else `QV_SUPERVISOR_PID`, else the parent's.
pub fn supervisor_pid() -> u32 {
    *SUPERVISOR.get_or_init(|| {
        std::env::var(SUPERVISOR_PID_ENV)
            .ok()
            .and_then(|v| v.parse().ok())
            .unwrap_or_else(std::os::unix::process::parent_id)
    })
}

/// The supervisor's process: it is the root of trust itself.
pub fn set_supervisor(pid: u32) {
    let _ = SUPERVISOR.set(pid);
}

/// The pid of the process that created the port whose iceoryx2 id is `port_id`.
pub fn pid_of_port(port_id: u128) -> u32 {
    iceoryx2_bb_posix::unique_system_id::UniqueSystemId::from(port_id)
        .pid()
        .value() as u32
}

/// Whom a reader takes samples from.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum Admit {
    /// Anybody (a tool reading a run from outside).
    Anyone,
    /// The processes the supervisor started and their children: the stack's services.
    Stack,
    /// The supervisor only: its control, fault orders and clock gate.
    Supervisor,
}

/// The fields of `/proc/PID/stat` after the command name (field 3 on: the state, the parent,
/// …), if the process exists.
pub fn stat_fields(pid: u32) -> Option<Vec<String>> {
    let stat = std::fs::read_to_string(format!("/proc/{pid}/stat")).ok()?;
    // The command name (field 2) is in parentheses and may hold spaces and parentheses.
    let after = &stat[stat.rfind(')')? + 1..];
    Some(after.split_whitespace().map(str::to_owned).collect())
}

/// The parent of `pid` (`/proc/PID/stat`, field 4), if it is alive.
fn parent_of(pid: u32) -> Option<u32> {
    stat_fields(pid)?.get(1)?.parse().ok()
}

/// Whether `pid` descends from `ancestor` (a child, a grandchild, …; not `ancestor` itself).
pub fn descends_from(pid: u32, ancestor: u32, parent: impl Fn(u32) -> Option<u32>) -> bool {
    let mut p = pid;
    // A pid chain is short; the bound only guards against a loop in a changing table.
    for _ in 0..64 {
        match parent(p) {
            Some(q) if q == ancestor => return true,
            Some(q) if q > 1 && q != p => p = q,
            _ => return false,
        }
    }
    false
}

/// The verdicts on the ports a reader has seen, by port id (ids are never reused, pids are).
#[derive(Debug, Default)]
pub struct Gatekeeper {
    verdicts: HashMap<u128, bool>,
}

/// Ports remembered at once; a reader sees a handful (a restart, a swap, a rogue add one each).
const MAX_PORTS: usize = 256;

impl Gatekeeper {
    /// Whether port `port_id` has been judged already.
    pub fn knows(&self, port_id: u128) -> bool {
        self.verdicts.contains_key(&port_id)
    }

    /// Whether a sample from port `port_id` is taken under `admit`.
    pub fn admits(&mut self, admit: Admit, port_id: u128) -> bool {
        if admit == Admit::Anyone {
            return true;
        }
        if let Some(v) = self.verdicts.get(&port_id) {
            return *v;
        }
        let pid = pid_of_port(port_id);
        let supervisor = supervisor_pid();
        let verdict = match admit {
            Admit::Anyone => true,
            Admit::Supervisor => pid == supervisor,
            Admit::Stack => descends_from(pid, supervisor, parent_of),
        };
        if self.verdicts.len() == MAX_PORTS {
            self.verdicts.clear();
        }
        self.verdicts.insert(port_id, verdict);
        verdict
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_grandchild_of_the_supervisor_descends_from_it_a_stranger_does_not() {
        // 10 ← 20 (a wrapper) ← 30 (the real process); 40 under init.
        let parent = |p: u32| match p {
            30 => Some(20),
            20 => Some(10),
            10 => Some(1),
            40 => Some(1),
            _ => None,
        };
        assert!(descends_from(30, 10, parent));
        assert!(descends_from(20, 10, parent));
        assert!(!descends_from(10, 10, parent), "not its own descendant");
        assert!(!descends_from(40, 10, parent));
        assert!(!descends_from(99, 10, parent), "a process that is gone");
    }

    #[test]
    fn a_port_of_this_process_names_this_process() {
        let id = iceoryx2_bb_posix::unique_system_id::UniqueSystemId::new().unwrap();
        assert_eq!(pid_of_port(id.value()), std::process::id());
    }

    #[test]
    fn the_parent_of_this_process_is_read_from_proc() {
        assert_eq!(
            parent_of(std::process::id()),
            Some(std::os::unix::process::parent_id())
        );
    }
}
