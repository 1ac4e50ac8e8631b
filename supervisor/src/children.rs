//! The supervisor's children: starting them with their command line, noticing at once when one
//! exits (a pidfd per child, in one epoll set attached to the supervisor's WaitSet), restarting
//! with backoff, and stopping them.

use std::collections::VecDeque;
use std::os::unix::process::CommandExt;
use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::time::{Duration, Instant};

use anyhow::{Context, Result};
use iceoryx2_bb_posix::file_descriptor::{FileDescriptor, FileDescriptorBased};
use iceoryx2_bb_posix::file_descriptor_set::SynchronousMultiplexing;
use runtime::ClockMode;
use shm_types::ProducerKind;

use crate::health::Heartbeat;
use crate::launch::{Launch, ResolvedProcess, Restart, RestartWhen};

/// How long a process gets to exit after SIGTERM before SIGKILL.
pub const STOP_GRACE: Duration = Duration::from_secs(3);

/// A file descriptor that becomes readable when its process exits (Linux ≥ 5.3).
#[derive(Debug)]
pub struct PidFd(FileDescriptor);

impl PidFd {
    fn open(pid: u32) -> Option<Self> {
        // SAFETY: pidfd_open takes a pid and flags and returns a new descriptor or −1.
        let fd = unsafe { libc::syscall(libc::SYS_pidfd_open, pid as libc::pid_t, 0) };
        FileDescriptor::new(i32::try_from(fd).ok()?).map(PidFd)
    }
}

impl FileDescriptorBased for PidFd {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0
    }
}

impl SynchronousMultiplexing for PidFd {}

/// An epoll set of the children's pidfds, itself readable while a child has exited and is not
/// yet reaped: attached to the supervisor's WaitSet once, so a death wakes the wait at once
/// without attaching every pidfd at every wait (each attach reads iceoryx2's epoll capacity
/// from /proc: five system calls a child a wake-up, 2.5 a tick of a lockstep trot). A pidfd
/// leaves the set when it is closed, at its child's reaping.
#[derive(Debug)]
pub struct ExitWatch(FileDescriptor);

impl ExitWatch {
    pub fn new() -> Result<Self> {
        // SAFETY: epoll_create1 takes flags and returns a new descriptor or −1.
        let fd = unsafe { libc::epoll_create1(libc::EPOLL_CLOEXEC) };
        FileDescriptor::new(fd)
            .map(ExitWatch)
            .ok_or_else(|| anyhow::anyhow!("epoll_create1: {}", std::io::Error::last_os_error()))
    }

    /// Watches `pidfd` until it is closed.
    fn watch(&self, pidfd: &PidFd) -> std::io::Result<()> {
        let mut event = libc::epoll_event {
            events: libc::EPOLLIN as u32,
            u64: 0,
        };
        // SAFETY: both descriptors are open (owned by `self` and `pidfd`); the event is ours.
        let r = unsafe {
            libc::epoll_ctl(
                self.0.native_handle(),
                libc::EPOLL_CTL_ADD,
                pidfd.0.native_handle(),
                &mut event,
            )
        };
        if r == 0 {
            Ok(())
        } else {
            Err(std::io::Error::last_os_error())
        }
    }
}

impl FileDescriptorBased for ExitWatch {
    fn file_descriptor(&self) -> &FileDescriptor {
        &self.0
    }
}

impl SynchronousMultiplexing for ExitWatch {}

/// Where a child is in its life.
#[derive(Clone, Copy, Debug, PartialEq)]
pub enum Life {
    /// Started, not yet ready.
    Starting { since: Instant },
    /// Ready (its ports exist and it said so).
    Up,
    /// Asked to stop; SIGKILL after the grace.
    Stopping { kill_at: Instant },
    /// Died; to be started again at `at`.
    Backoff { at: Instant },
    /// Gone for good (stopped, or died without a restart).
    Gone,
}

/// One child process of the run.
pub struct Child {
    /// Its key inside the supervisor (its role's name).
    pub name: String,
    /// Its launch entry's name (logs, errors and the record name it so).
    pub display: String,
    pub instance: u32,
    pub spec: ResolvedProcess,
    pub restart: Restart,
    pub life: Life,
    pub pid: u32,
    /// Whether it has reported Running since its (re)start.
    pub running: bool,
    /// Restarts so far.
    pub restarts: u32,
    /// Its statuses (a stalled process falls silent).
    pub heartbeat: Heartbeat,
    /// Started as a hot standby (`--standby`): silent until named the active one.
    pub standby: bool,
    /// CLOCK_MONOTONIC at its (re)start, ns: a status stamped before it is an earlier life's.
    pub started_ns: u64,
    /// Lockstep: the first tick the sim had not been released to publish at its (re)start.
    pub started_tick: u64,
    /// Its restart policy's book: the restarts within the window.
    budget: RestartBudget,
    proc: Option<std::process::Child>,
    pidfd: Option<PidFd>,
    /// Its pidfd is in the supervisor's exit watch.
    watched: bool,
}

impl Child {
    /// Log file of this child (restarts append to it), named as the launch file names it.
    pub fn log_path(&self, out_dir: &Path) -> PathBuf {
        log_path(out_dir, &self.display, self.instance)
    }

    pub fn is_alive(&self) -> bool {
        self.proc.is_some()
    }
}

pub fn log_path(out_dir: &Path, name: &str, instance: u32) -> PathBuf {
    let file = if instance == 0 {
        format!("{name}.log")
    } else {
        format!("{name}{instance}.log")
    };
    out_dir.join("logs").join(file)
}

/// A child that exited.
#[derive(Debug)]
pub struct Exit {
    pub index: usize,
    pub status: ExitStatus,
    /// Whether the supervisor had asked it to stop.
    pub requested: bool,
    /// When the supervisor saw it.
    pub seen: Instant,
}

/// What to do after a child died.
#[derive(Debug, PartialEq)]
pub enum AfterExit {
    /// Restart after this backoff.
    Restart(Duration),
    /// No restart (policy Never, a clean exit under OnFailure).
    Stay,
    /// The restart budget of the window is spent.
    Exhausted,
}

/// What the fleet knows of one exit.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ExitFacts {
    /// The supervisor had asked it to stop.
    pub requested: bool,
    /// It was the instance whose outputs the stack uses.
    pub active: bool,
    /// It was a hot swap's candidate.
    pub swap_candidate: bool,
    /// It was the sim: the robot's world.
    pub sim: bool,
}

/// What the fleet does with an exit.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub enum ExitAction {
    /// Asked for: logged, nothing else.
    Stopped,
    /// A swap candidate: the swap is rolled back, the process not restarted.
    RollBackSwap,
    /// The sim: the run ends.
    EndRun,
    /// A death: an incident, and its restart policy decides ([`RestartBudget`]).
    Incident,
}

impl ExitFacts {
    pub fn action(&self) -> ExitAction {
        if self.requested {
            ExitAction::Stopped
        } else if self.swap_candidate {
            ExitAction::RollBackSwap
        } else if self.sim {
            ExitAction::EndRun
        } else {
            ExitAction::Incident
        }
    }

    /// A dead active instance whose hot standby (if it has one) takes over.
    pub fn takes_over(&self) -> bool {
        !self.requested && self.active
    }
}

/// The exits of one wake-up in the order they are handled: the takeovers first, all of them,
/// so that the robot is driven again before any cleanup or restart; then every exit in turn.
pub fn exit_order(exits: &[ExitFacts]) -> (Vec<usize>, Vec<(usize, ExitAction)>) {
    let takeovers = (0..exits.len())
        .filter(|&i| exits[i].takes_over())
        .collect();
    let actions = exits.iter().map(ExitFacts::action).enumerate().collect();
    (takeovers, actions)
}

/// A restart policy's book of one process: the sim times of its restarts within the policy's
/// window (sim time, so that a lockstep run's restarts do not depend on the machine's speed).
#[derive(Clone, Debug, Default)]
pub struct RestartBudget {
    recent: VecDeque<f64>,
}

impl RestartBudget {
    /// The decision for a process that exited (`success`: with code 0) at sim time `now_s`:
    /// restart after a backoff that doubles with each restart in the window (up to the
    /// policy's longest), stay down, or give up once the window's budget is spent.
    pub fn after_exit(&mut self, policy: &Restart, success: bool, now_s: f64) -> AfterExit {
        let restart = match policy.when {
            RestartWhen::Never => false,
            RestartWhen::OnFailure => !success,
            RestartWhen::Always => true,
        };
        if !restart {
            return AfterExit::Stay;
        }
        while self
            .recent
            .front()
            .is_some_and(|t| now_s - t > policy.window_s)
        {
            self.recent.pop_front();
        }
        let n = self.recent.len() as u32;
        if n >= policy.max_restarts {
            return AfterExit::Exhausted;
        }
        let ms = (policy.backoff_ms * 2f64.powi(n as i32)).min(policy.max_backoff_ms);
        AfterExit::Restart(Duration::from_secs_f64(ms / 1000.0))
    }

    /// The process was started again at sim time `now_s`.
    pub fn restarted(&mut self, now_s: f64) {
        self.recent.push_back(now_s);
    }
}

/// What every child's command line shares.
pub struct SpawnContext<'a> {
    pub launch: &'a Launch,
    pub domain: &'a str,
    pub mode: ClockMode,
    pub out_dir: &'a Path,
    /// Where each child's pidfd goes.
    pub exits: &'a ExitWatch,
}

#[derive(Default)]
pub struct Children {
    pub list: Vec<Child>,
}

impl Children {
    /// Starts `spec` as instance `instance`; returns its index.
    pub fn spawn(
        &mut self,
        ctx: &SpawnContext,
        spec: &ResolvedProcess,
        instance: u32,
        standby: bool,
    ) -> Result<usize> {
        let restart = spec
            .spec
            .restart
            .clone()
            .unwrap_or_else(|| Restart::default_for(&spec.spec.name));
        let mut child = Child {
            name: spec.spec.name.clone(),
            display: ctx.launch.names.display(&spec.spec.name).to_owned(),
            instance,
            spec: spec.clone(),
            restart,
            life: Life::Gone,
            pid: 0,
            running: false,
            restarts: 0,
            heartbeat: Heartbeat::new(Instant::now()),
            standby,
            started_ns: 0,
            started_tick: 0,
            budget: RestartBudget::default(),
            proc: None,
            pidfd: None,
            watched: false,
        };
        start(&mut child, ctx)?;
        self.list.push(child);
        Ok(self.list.len() - 1)
    }

    /// A hot standby becomes the active instance: it runs at its process's priority from now
    /// on. An error is the priority change refused (the standby drives on at its own).
    pub fn promote(&mut self, index: usize) -> std::io::Result<()> {
        let c = &mut self.list[index];
        c.standby = false;
        match c.spec.spec.rt.priority {
            Some(priority) if c.proc.is_some() => set_fifo_priority(c.pid, priority),
            _ => Ok(()),
        }
    }

    /// Starts a child that died again (its restart count goes up); `standby`: as a hot
    /// standby.
    /// `now_s` is the sim time.
    pub fn respawn(
        &mut self,
        index: usize,
        ctx: &SpawnContext,
        standby: bool,
        now_s: f64,
    ) -> Result<()> {
        let c = &mut self.list[index];
        c.standby = standby;
        c.restarts += 1;
        c.budget.restarted(now_s);
        start(c, ctx)
    }

    /// Whether every running child's exit wakes the supervisor (its pidfd is watched).
    pub fn all_watched(&self) -> bool {
        self.list
            .iter()
            .all(|c| c.proc.is_none() || (c.pidfd.is_some() && c.watched))
    }

    /// Reaps the children that exited.
    pub fn reap(&mut self) -> Vec<Exit> {
        let mut exits = Vec::new();
        for (index, c) in self.list.iter_mut().enumerate() {
            let Some(p) = c.proc.as_mut() else { continue };
            if let Ok(Some(status)) = p.try_wait() {
                let requested = matches!(c.life, Life::Stopping { .. });
                c.proc = None;
                c.pidfd = None;
                c.running = false;
                c.life = Life::Gone;
                exits.push(Exit {
                    index,
                    status,
                    requested,
                    seen: Instant::now(),
                });
            }
        }
        exits
    }

    /// The restart decision for a child that died with `status`.
    /// `now_s` is the sim time.
    pub fn after_exit(&mut self, index: usize, status: ExitStatus, now_s: f64) -> AfterExit {
        let c = &mut self.list[index];
        let decision = c.budget.after_exit(&c.restart, status.success(), now_s);
        if let AfterExit::Restart(wait) = decision {
            c.life = Life::Backoff {
                at: Instant::now() + wait,
            };
        }
        decision
    }

    /// Asks child `index` to stop (SIGTERM now, SIGKILL after the grace); its exit is reaped
    /// like any other and marked as requested.
    pub fn request_stop(&mut self, index: usize) {
        let c = &mut self.list[index];
        if let Some(p) = &c.proc {
            // A stopped (stalled) process would not see the SIGTERM.
            signal(p.id(), libc::SIGCONT);
            signal(p.id(), libc::SIGTERM);
            c.life = Life::Stopping {
                kill_at: Instant::now() + STOP_GRACE,
            };
        } else {
            c.life = Life::Gone;
        }
    }

    /// SIGKILLs children whose grace is over.
    pub fn enforce_grace(&mut self) {
        for c in &mut self.list {
            if let (Life::Stopping { kill_at }, Some(p)) = (c.life, c.proc.as_mut())
                && Instant::now() >= kill_at
            {
                tracing::warn!("supervisor: {} ignored SIGTERM; killing it", c.name);
                let _ = p.kill();
            }
        }
    }

    /// Sends `sig` to child `index` (fault injection); false if it is not running.
    pub fn signal(&self, index: usize, sig: libc::c_int) -> bool {
        match &self.list[index].proc {
            Some(p) => signal(p.id(), sig),
            None => false,
        }
    }

    /// The live (or restarting) child called `name` that the run currently uses.
    pub fn current(&self, name: &str) -> Option<usize> {
        self.list
            .iter()
            .rposition(|c| c.name == name && !matches!(c.life, Life::Gone | Life::Stopping { .. }))
    }

    /// The live (or restarting) child called `name` with instance `instance`.
    pub fn instance(&self, name: &str, instance: u32) -> Option<usize> {
        self.list.iter().rposition(|c| {
            c.name == name
                && c.instance == instance
                && !matches!(c.life, Life::Gone | Life::Stopping { .. })
        })
    }

    /// The child whose process has `pid`.
    /// The live child a status comes from, by its identity on the bus (its role's producer
    /// kind and its instance), not its pid: a wrapper that forks the real process is the same
    /// child. A status stamped before the child's (re)start is an earlier life's.
    pub fn by_producer(&self, kind: ProducerKind, instance: u32, stamp_ns: u64) -> Option<usize> {
        self.list.iter().position(|c| {
            c.proc.is_some()
                && c.spec.role.kind() == kind
                && c.instance == instance
                && stamp_ns >= c.started_ns
        })
    }

    /// Stops every child in reverse start order: SIGTERM, SIGKILL after the grace.
    pub fn stop_all(&mut self) {
        for c in self.list.iter_mut().rev() {
            let Some(mut p) = c.proc.take() else { continue };
            c.pidfd = None;
            c.life = Life::Gone;
            terminate(&mut p, &c.name);
        }
    }
}

/// Ends process `p` (named `name` in the log) unless it has exited: SIGTERM (a stopped one is
/// continued first: it would not see it), SIGKILL after [`STOP_GRACE`]; reaped either way.
pub(crate) fn terminate(p: &mut std::process::Child, name: &str) {
    if matches!(p.try_wait(), Ok(Some(_))) {
        return;
    }
    signal(p.id(), libc::SIGCONT);
    signal(p.id(), libc::SIGTERM);
    let deadline = Instant::now() + STOP_GRACE;
    loop {
        match p.try_wait() {
            Ok(Some(_)) => break,
            Ok(None) if Instant::now() < deadline => {
                std::thread::sleep(Duration::from_millis(2));
            }
            _ => {
                tracing::warn!("supervisor: {name} ignored SIGTERM; killing it");
                let _ = p.kill();
                let _ = p.wait();
                break;
            }
        }
    }
}

/// A hot standby runs this many SCHED_FIFO levels below its process's priority: on a shared CPU
/// the active instance goes first, the standby computes in what is left.
const STANDBY_PRIORITY_BELOW: u8 = 1;

/// Sets the SCHED_FIFO priority of `pid`'s main thread (the control loop's).
fn set_fifo_priority(pid: u32, priority: u8) -> std::io::Result<()> {
    let param = libc::sched_param {
        sched_priority: libc::c_int::from(priority),
    };
    // SAFETY: sched_setscheduler(2) on our own child's pid with a valid sched_param.
    if unsafe { libc::sched_setscheduler(pid as libc::pid_t, libc::SCHED_FIFO, &param) } == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error())
    }
}

fn signal(pid: u32, sig: libc::c_int) -> bool {
    // SAFETY: plain kill(2) on our own child's pid (not yet reaped, so not reused).
    unsafe { libc::kill(pid as libc::pid_t, sig) == 0 }
}

fn start(c: &mut Child, ctx: &SpawnContext) -> Result<()> {
    let p = &c.spec;
    let log_path = c.log_path(ctx.out_dir);
    let log = std::fs::OpenOptions::new()
        .create(true)
        .append(true)
        .open(&log_path)
        .with_context(|| format!("opening {}", log_path.display()))?;
    let mut cmd = Command::new(&p.program);
    // Its samples are taken from the ports of this supervisor's descendants only, and the
    // supervisor's from its own (runtime::trust): a wrapper that forks leaves the real process
    // a grandchild, whose parent is not the supervisor.
    cmd.env(
        runtime::trust::SUPERVISOR_PID_ENV,
        std::process::id().to_string(),
    );
    cmd.arg("--domain")
        .arg(ctx.domain)
        .arg("--robot")
        .arg(&ctx.launch.robot_path)
        .arg("--scenario")
        .arg(&ctx.launch.scenario_path)
        .arg("--mode")
        .arg(ctx.mode.as_str());
    // Always, as the contract lists it (a process written from it read its absence as "not
    // instance 0").
    cmd.arg("--instance").arg(c.instance.to_string());
    if c.standby {
        cmd.arg("--standby");
    }
    if let Some(cfg) = &p.config {
        cmd.arg("--config").arg(cfg);
    }
    if let Some(prio) = p.spec.rt.priority {
        let prio = if c.standby {
            prio.saturating_sub(STANDBY_PRIORITY_BELOW).max(1)
        } else {
            prio
        };
        cmd.arg("--rt-priority").arg(prio.to_string());
    }
    if let Some(cpu) = p.spec.rt.cpu {
        cmd.arg("--cpu").arg(cpu.to_string());
    }
    if p.spec.rt.lock_memory {
        cmd.arg("--lock-memory");
    }
    cmd.args(&p.spec.args)
        .stdin(Stdio::null())
        .stdout(log.try_clone()?)
        .stderr(log);
    ends_with_the_supervisor(&mut cmd);
    let started_ns = shm_types::monotonic_ns();
    let proc = cmd
        .spawn()
        .with_context(|| format!("starting `{}` ({})", c.name, p.program.display()))?;
    c.pid = proc.id();
    c.started_ns = started_ns;
    c.pidfd = PidFd::open(c.pid);
    c.watched = false;
    match &c.pidfd {
        None => tracing::warn!(
            "supervisor: no pidfd for {} (kernel < 5.3?): its exit is seen at the next poll",
            c.name
        ),
        Some(fd) => match ctx.exits.watch(fd) {
            Ok(()) => c.watched = true,
            Err(e) => tracing::warn!(
                "supervisor: {}'s pidfd is not watched ({e}): its exit is seen at the next poll",
                c.name
            ),
        },
    }
    c.proc = Some(proc);
    c.running = false;
    c.heartbeat = Heartbeat::new(Instant::now());
    c.life = Life::Starting {
        since: Instant::now(),
    };
    Ok(())
}

/// The child of `cmd` gets SIGTERM when the supervisor dies, however it dies.
pub(crate) fn ends_with_the_supervisor(cmd: &mut Command) {
    // SAFETY: prctl is async-signal-safe; it runs in the child between fork and exec.
    unsafe {
        cmd.pre_exec(|| {
            if libc::prctl(libc::PR_SET_PDEATHSIG, libc::SIGTERM) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn policy(when: RestartWhen) -> Restart {
        Restart {
            when,
            max_restarts: 3,
            window_s: 10.0,
            backoff_ms: 100.0,
            max_backoff_ms: 300.0,
        }
    }

    fn ms(d: AfterExit) -> f64 {
        match d {
            AfterExit::Restart(w) => w.as_secs_f64() * 1e3,
            other => panic!("{other:?}"),
        }
    }

    #[test]
    fn the_backoff_doubles_within_the_window_up_to_its_longest() {
        let p = policy(RestartWhen::Always);
        let mut b = RestartBudget::default();
        let mut waits = Vec::new();
        for t in [1.0, 2.0, 3.0] {
            waits.push(ms(b.after_exit(&p, false, t)));
            b.restarted(t);
        }
        assert_eq!(waits, [100.0, 200.0, 300.0], "capped at max_backoff_ms");
        // The fourth death within 10 s of sim time spends the budget.
        assert_eq!(b.after_exit(&p, false, 4.0), AfterExit::Exhausted);
    }

    #[test]
    fn restarts_older_than_the_window_are_forgotten() {
        let p = policy(RestartWhen::Always);
        let mut b = RestartBudget::default();
        for t in [1.0, 2.0, 3.0] {
            b.after_exit(&p, false, t);
            b.restarted(t);
        }
        // At 12.5 s the restarts at 1 and 2 s are out of the window: one left, so the backoff
        // is the second step's.
        assert_eq!(ms(b.after_exit(&p, false, 12.5)), 200.0);
    }

    #[test]
    fn two_deaths_in_one_wake_up_each_get_their_own_decision_after_the_takeovers() {
        let death = ExitFacts {
            requested: false,
            active: true,
            swap_candidate: false,
            sim: false,
        };
        // The active VMC and the planner die together; the old planner of a finished swap was
        // being stopped at the same time.
        let exits = [
            ExitFacts {
                requested: true,
                active: false,
                ..death
            },
            death,
            death,
        ];
        let (takeovers, actions) = exit_order(&exits);
        assert_eq!(
            takeovers,
            [1, 2],
            "both dead active instances are replaced first"
        );
        assert_eq!(
            actions,
            [
                (0, ExitAction::Stopped),
                (1, ExitAction::Incident),
                (2, ExitAction::Incident)
            ]
        );
        // Each one's restart budget is its own: the VMC's third restart does not spend the
        // planner's.
        let p = policy(RestartWhen::Always);
        let (mut vmc, mut planner) = (RestartBudget::default(), RestartBudget::default());
        for t in [1.0, 2.0] {
            vmc.after_exit(&p, false, t);
            vmc.restarted(t);
        }
        assert_eq!(ms(vmc.after_exit(&p, false, 3.0)), 300.0);
        assert_eq!(ms(planner.after_exit(&p, false, 3.0)), 100.0);
    }

    #[test]
    fn a_dead_candidate_is_rolled_back_and_a_dead_sim_ends_the_run() {
        let base = ExitFacts {
            requested: false,
            active: false,
            swap_candidate: false,
            sim: false,
        };
        let candidate = ExitFacts {
            swap_candidate: true,
            ..base
        };
        assert_eq!(candidate.action(), ExitAction::RollBackSwap);
        assert!(!candidate.takes_over());
        let sim = ExitFacts {
            sim: true,
            active: true,
            ..base
        };
        assert_eq!(sim.action(), ExitAction::EndRun);
    }

    #[test]
    fn the_policy_says_which_exits_restart() {
        let mut b = RestartBudget::default();
        assert_eq!(
            b.after_exit(&policy(RestartWhen::Never), false, 1.0),
            AfterExit::Stay
        );
        assert_eq!(
            b.after_exit(&policy(RestartWhen::OnFailure), true, 1.0),
            AfterExit::Stay,
            "a clean exit under OnFailure stays down"
        );
        assert_eq!(
            ms(b.after_exit(&policy(RestartWhen::OnFailure), false, 1.0)),
            100.0
        );
    }
}
