//! The launch file (`configs/launch/*.ron`): which processes make up the stack, in which order,
//! with which configs; the robot, the scenario and the clock mode. Everything it names is loaded
//! and checked before any process starts.

use std::collections::{BTreeMap, HashMap};
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use config_io::{Invalid, Validate};
use robot_model::RobotDescription;
use runtime::ClockMode;
use runtime::check::{ConfigFacts, LegTestFacts};
use scenario::Scenario;
use serde::Deserialize;

use crate::role::Role;

#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum Mode {
    Lockstep,
    Realtime,
}

impl From<Mode> for ClockMode {
    fn from(m: Mode) -> Self {
        match m {
            Mode::Lockstep => ClockMode::Lockstep,
            Mode::Realtime => ClockMode::Realtime,
        }
    }
}

/// Real-time settings of one process.
#[derive(Clone, Debug, Default, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RtSettings {
    /// SCHED_FIFO priority 1–99.
    pub priority: Option<u8>,
    pub cpu: Option<usize>,
    pub lock_memory: bool,
}

/// One process of the launch file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ProcessSpec {
    /// Its name in events, the summary and `ctl` (letters, digits, `_`, `-`); without a
    /// `role:` it must be a role's name.
    pub name: String,
    /// What it is to the stack (`role: Planner`); default: the role its name names.
    #[serde(default, deserialize_with = "present_role")]
    pub role: Option<Role>,
    /// Program to run; default: the project's own binary for this process, beside the supervisor.
    #[serde(default)]
    pub command: Option<String>,
    /// Extra arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// The process's config file (relative to the launch file).
    #[serde(default)]
    pub config: Option<String>,
    /// Processes that must be ready before this one starts (`after: ["estimator"]`); default:
    /// every process listed before it. Processes whose dependencies are ready start together.
    #[serde(default, deserialize_with = "present")]
    pub after: Option<Vec<String>>,
    #[serde(default)]
    pub rt: RtSettings,
    /// Per-tick budget and what a miss does (realtime runs; lockstep has no wall-clock
    /// deadlines, the sim waits).
    #[serde(default)]
    pub deadline: Option<Deadline>,
    /// What to do when the process dies; default: restart after any exit the supervisor did
    /// not ask for (`Always`), except the sim (whose world cannot be restarted: its death ends
    /// the run).
    #[serde(default)]
    pub restart: Option<Restart>,
    /// The VMC and the estimator only: a second instance runs beside it as a hot standby (it
    /// computes every tick on the same inputs, and publishes only when the supervisor makes it
    /// the active one — at once when the active one dies).
    #[serde(default)]
    pub standby: bool,
}

/// The processes that can run a hot standby beside them (`standby: true`).
pub const HOT_STANDBY: [Role; 2] = [Role::Estimator, Role::Vmc];

/// A stage's budget per tick: its output must be published within `budget_us` of the sensor
/// sample it was computed from.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Deadline {
    pub budget_us: f64,
    pub on_miss: MissPolicy,
    /// On-time outputs in a row after which the policy's mode ends.
    #[serde(default = "default_recover_after")]
    pub recover_after: u32,
}

fn default_recover_after() -> u32 {
    50
}

/// What a deadline miss does beyond being counted and logged.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum MissPolicy {
    /// Counted and logged only.
    Count,
    /// The planner: the VMC holds the last plan (system mode `hold_plan`).
    HoldPlan,
    /// The estimator: after `after` misses in a row the VMC holds its safe stand (system mode
    /// `safe_stand`) until the estimates are on time again.
    SafeStand { after: u32 },
    /// The VMC: the sim's watchdog takes over (system mode `watchdog`).
    Watchdog,
}

/// When a process that died is started again.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum RestartWhen {
    Never,
    /// After a signal or a non-zero exit code (a process that exits 0 on an outside SIGTERM
    /// stays down).
    OnFailure,
    /// After any exit the supervisor did not ask for.
    Always,
}

/// Restart policy of one process.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct Restart {
    pub when: RestartWhen,
    /// Restarts allowed within `window_s`; one more ends the run.
    #[serde(default = "default_max_restarts")]
    pub max_restarts: u32,
    #[serde(default = "default_restart_window")]
    pub window_s: f64,
    /// Wait before the first restart in the window, doubled for each further one, ms.
    #[serde(default = "default_backoff_ms")]
    pub backoff_ms: f64,
    /// Longest wait, ms.
    #[serde(default = "default_max_backoff_ms")]
    pub max_backoff_ms: f64,
}

fn default_max_restarts() -> u32 {
    5
}
fn default_restart_window() -> f64 {
    60.0
}
fn default_backoff_ms() -> f64 {
    20.0
}
fn default_max_backoff_ms() -> f64 {
    2000.0
}

impl Restart {
    /// The policy of a process the launch file gives none.
    pub fn default_for(process: &str) -> Self {
        Self {
            when: if process == Role::Sim.name() {
                RestartWhen::Never
            } else {
                RestartWhen::Always
            },
            max_restarts: default_max_restarts(),
            window_s: default_restart_window(),
            backoff_ms: default_backoff_ms(),
            max_backoff_ms: default_max_backoff_ms(),
        }
    }
}

/// A hot swap at a scheduled sim time.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScheduledSwap {
    pub at_s: f64,
    pub process: String,
    /// The new process's config (relative to the launch file).
    pub config: String,
    /// Program to run instead of the project's own binary.
    #[serde(default)]
    pub command: Option<String>,
}

/// A fault injected at a scheduled sim time.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct ScheduledFault {
    pub at_s: f64,
    pub process: String,
    pub fault: Fault,
    /// Into the process's hot standby (the instance that is not active then), not the active
    /// one: its entry must have `standby: true`.
    #[serde(default)]
    pub standby: bool,
}

/// The faults the supervisor can inject.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq)]
pub enum Fault {
    /// Each output of `ticks` ticks published `delay_ms` late.
    Delay { delay_ms: f64, ticks: u64 },
    /// The outputs of `ticks` ticks not published.
    Drop { ticks: u64 },
    /// The outputs of `ticks` ticks published corrupted (NaN, inf, or out of range).
    Corrupt {
        ticks: u64,
        #[serde(default)]
        value: Corruption,
    },
    /// The process killed with SIGKILL (`sigterm: true`: SIGTERM).
    Kill {
        #[serde(default)]
        sigterm: bool,
    },
    /// The process stopped (SIGSTOP) for `duration_ms`, then continued (SIGCONT).
    Stall { duration_ms: f64 },
    /// A rogue publisher on the process's output service: `samples` copies of its last output,
    /// shifted, from a producer that is not the process. Consumers must refuse them.
    Rogue { samples: u32 },
}

/// The longest delay of one output: longer is a stall of the process (`Stall`), which the
/// heartbeat watch is there to see; a delayed output still comes.
pub const MAX_FAULT_DELAY_MS: f64 = 1_000.0;
/// The most ticks a fault on outputs lasts: 1 000 s at 1 kHz.
pub const MAX_FAULT_TICKS: u64 = 1_000_000;
/// The longest stall: a minute, beyond any deadline or heartbeat timeout of the stack.
pub const MAX_STALL_MS: f64 = 60_000.0;
/// The most samples of one rogue burst (published inside the supervisor's loop: 10 000 take
/// a few milliseconds).
pub const MAX_ROGUE_SAMPLES: u32 = 10_000;

impl Fault {
    /// Every value in its range, or the first one out of it (`field` names the fault).
    pub fn validate(&self, field: &str) -> Result<(), Invalid> {
        use config_io::check::{up_to, within};
        let ticks = |t: u64| {
            within(
                &format!("{field}.ticks"),
                t as f64,
                1.0,
                MAX_FAULT_TICKS as f64,
            )
        };
        match *self {
            Fault::Delay { delay_ms, ticks: t } => {
                up_to(&format!("{field}.delay_ms"), delay_ms, MAX_FAULT_DELAY_MS)?;
                ticks(t)
            }
            Fault::Drop { ticks: t } | Fault::Corrupt { ticks: t, .. } => ticks(t),
            Fault::Kill { .. } => Ok(()),
            Fault::Stall { duration_ms } => {
                up_to(&format!("{field}.duration_ms"), duration_ms, MAX_STALL_MS)
            }
            Fault::Rogue { samples } => within(
                &format!("{field}.samples"),
                f64::from(samples),
                1.0,
                f64::from(MAX_ROGUE_SAMPLES),
            ),
        }
    }

    /// A fault on the process's outputs, applied by the process itself (the sim takes none).
    pub fn on_outputs(&self) -> bool {
        matches!(
            self,
            Fault::Delay { .. } | Fault::Drop { .. } | Fault::Corrupt { .. }
        )
    }

    pub fn name(&self) -> &'static str {
        self.kind().name()
    }

    /// What it does, as the fault book tells faults apart.
    pub fn kind(&self) -> crate::faults::Kind {
        use crate::faults::Kind;
        match self {
            Fault::Delay { .. } => Kind::Delay,
            Fault::Drop { .. } => Kind::Drop,
            Fault::Corrupt { .. } => Kind::Corrupt,
            Fault::Kill { sigterm: false } => Kind::Kill,
            Fault::Kill { sigterm: true } => Kind::Terminate,
            Fault::Stall { .. } => Kind::Stall,
            Fault::Rogue { .. } => Kind::Rogue,
        }
    }
}

/// What a corrupted output carries.
#[derive(Clone, Copy, Debug, Default, Deserialize, PartialEq, Eq)]
pub enum Corruption {
    #[default]
    Nan,
    Inf,
    OutOfRange,
}

impl From<Corruption> for shm_types::Corruption {
    fn from(c: Corruption) -> Self {
        match c {
            Corruption::Nan => shm_types::Corruption::Nan,
            Corruption::Inf => shm_types::Corruption::Inf,
            Corruption::OutOfRange => shm_types::Corruption::OutOfRange,
        }
    }
}

/// The longest a process may take to become ready, s.
pub const MAX_READY_TIMEOUT_S: f64 = 600.0;
/// The longest wall-clock limit of a run (and restart window), s: a week.
pub const MAX_WALL_TIMEOUT_S: f64 = 604_800.0;
/// The longest restart back-off, ms.
pub const MAX_BACKOFF_MS: f64 = 600_000.0;
/// The largest per-tick budget, µs (a second).
pub const MAX_BUDGET_US: f64 = 1e6;
/// The latest a swap or fault is scheduled, s of sim time (a scenario's longest).
pub const MAX_AT_S: f64 = scenario::ranges::MAX_DURATION_S;
/// The thinnest a record may keep the per-tick streams.
pub const MAX_EVERY_TICKS: u64 = 1_000_000;
/// CPUs a process may be pinned to (glibc's CPU_SETSIZE).
pub const MAX_CPUS: usize = 1024;

fn default_ready_timeout() -> f64 {
    10.0
}

/// The launch file.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, rename = "Launch")]
pub struct LaunchFile {
    pub name: String,
    pub robot: String,
    pub scenario: String,
    pub mode: Mode,
    pub processes: Vec<ProcessSpec>,
    /// How long a process may take to become ready, s.
    #[serde(default = "default_ready_timeout")]
    pub ready_timeout_s: f64,
    /// Wall-clock limit of the whole run, s; default 60 s plus 20 × the scenario's duration.
    #[serde(default)]
    pub wall_timeout_s: Option<f64>,
    /// Lockstep at most this many times real time (a run meant for driving or watching: 1);
    /// none: as fast as the stack goes. `supervisor run --pace` overrides it.
    #[serde(default)]
    pub pace: Option<f64>,
    /// Sim time a swapped-in process publishes valid outputs before the switch, s.
    #[serde(default = "default_swap_warmup")]
    pub swap_warmup_s: f64,
    #[serde(default)]
    pub swaps: Vec<ScheduledSwap>,
    #[serde(default)]
    pub faults: Vec<ScheduledFault>,
    /// The CPU wake-up latency the run asks the kernel for while it goes on, µs
    /// (`/dev/cpu_dma_latency`; idle CPUs poll instead of halting, so every hop of the stack
    /// wakes its reader sooner); `None`: the machine's own. Refused (no privilege): a warning.
    #[serde(default = "default_cpu_latency")]
    pub cpu_latency_us: Option<u32>,
    /// How the run is drawn on the well-known Foxglove channels (record and live view).
    #[serde(default)]
    pub visualization: VizSettings,
    /// What the run's folder keeps.
    #[serde(default)]
    pub record: RecordSettings,
    /// Whether the run takes operator commands (`supervisor ctl drive`, `ctl teleop`) and what
    /// the planner does once one runs out: `Some(Resume)` the scenario's commands again,
    /// `Some(Stand)` stand until the next. `None` (the default): refused.
    #[serde(default)]
    pub operator: Option<AfterOperator>,
    /// The Zenoh bridge (`bridge`, a process off the control chain): the contract's services
    /// on Zenoh as a ROS 2 node on rmw_zenoh sees them, and `ctl --zenoh` from another host.
    /// `None` (the default): no bridge.
    #[serde(default)]
    pub bridge: Option<BridgeSettings>,
}

/// The launch file's `bridge` block.
#[derive(Clone, Debug, Deserialize, serde::Serialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct BridgeSettings {
    /// Zenoh endpoints the bridge listens on (`tcp/HOST:PORT`, `tls/HOST:PORT`); loopback
    /// unless said otherwise.
    pub listen: Vec<String>,
    /// A Zenoh configuration file (JSON5; TLS certificates, users and passwords as Zenoh
    /// configures them), relative to the launch file; `listen` still applies on top.
    pub zenoh_config: Option<String>,
    /// The ROS 2 domain id in the topics' keys and tokens (`ROS_DOMAIN_ID`).
    pub ros_domain_id: u32,
    /// Messages per second of sim time for the topics named (`"/sim/ground_truth": 50.0`);
    /// the others go at their full rate.
    pub rates_hz: BTreeMap<String, f64>,
    /// Whether a remote `ctl` may change the run (stop, drive, swap, inject); `false`: only
    /// `status`.
    pub remote_writes: bool,
    /// Before the stack starts, wait up to this long for a remote subscriber of every topic
    /// (a recorder or a test that must see the first tick), s; `None`: do not wait.
    pub wait_for_subscriber_s: Option<f64>,
}

/// The contract's services the bridge carries, as topics (`/sim/sensors`): all but the lockstep
/// handshake, which is the run's own.
pub fn bridge_topics() -> Vec<String> {
    runtime::ports::SERVICES
        .iter()
        .filter(|s| s.leaf != "supervisor/lockstep")
        .map(|s| format!("/{}", s.leaf))
        .collect()
}

/// The bridge's endpoint when the launch file names none: loopback, Zenoh's port.
pub const DEFAULT_BRIDGE_LISTEN: &str = "tcp/127.0.0.1:7447";
/// The largest ROS 2 domain id (REP 2000's range for rmw_zenoh and DDS alike).
pub const MAX_ROS_DOMAIN_ID: u32 = 232;

impl Default for BridgeSettings {
    fn default() -> Self {
        Self {
            listen: vec![DEFAULT_BRIDGE_LISTEN.to_owned()],
            zenoh_config: None,
            ros_domain_id: 0,
            rates_hz: BTreeMap::new(),
            remote_writes: false,
            wait_for_subscriber_s: None,
        }
    }
}

impl BridgeSettings {
    /// The launch file's fields, named `bridge.*` in an error; `topics`: the contract's.
    pub fn check(&self, topics: &[String]) -> Result<(), config_io::Invalid> {
        for (i, e) in self.listen.iter().enumerate() {
            check_endpoint(&format!("bridge.listen[{i}]"), e)?;
        }
        if self.ros_domain_id > MAX_ROS_DOMAIN_ID {
            return Err(config_io::Invalid::new(
                "bridge.ros_domain_id",
                format!("{}: at most {MAX_ROS_DOMAIN_ID}", self.ros_domain_id),
            ));
        }
        if let Some(t) = self.wait_for_subscriber_s {
            config_io::check::up_to("bridge.wait_for_subscriber_s", t, MAX_READY_TIMEOUT_S)?;
        }
        for (topic, hz) in &self.rates_hz {
            if !topics.contains(topic) {
                return Err(config_io::Invalid::new(
                    format!("bridge.rates_hz[\"{topic}\"]"),
                    format!("no such topic; the contract's: {}", topics.join(", ")),
                ));
            }
            config_io::check::within(&format!("bridge.rates_hz[\"{topic}\"]"), *hz, 1e-3, 1000.0)?;
        }
        Ok(())
    }
}

/// A Zenoh endpoint of the project's transports: `tcp/HOST:PORT` or `tls/HOST:PORT`.
pub fn check_endpoint(field: &str, e: &str) -> Result<(), config_io::Invalid> {
    let ok = e
        .split_once('/')
        .is_some_and(|(proto, addr)| ["tcp", "tls"].contains(&proto) && !addr.is_empty());
    match ok {
        true => Ok(()),
        false => Err(config_io::Invalid::new(
            field,
            format!("`{e}`: a Zenoh endpoint `tcp/HOST:PORT` or `tls/HOST:PORT`"),
        )),
    }
}

/// The launch file's `operator`: what follows an operator command once its deadman runs out.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq)]
pub enum AfterOperator {
    Resume,
    Stand,
}

impl From<AfterOperator> for shm_types::OperatorAfter {
    fn from(a: AfterOperator) -> Self {
        match a {
            AfterOperator::Resume => shm_types::OperatorAfter::Resume,
            AfterOperator::Stand => shm_types::OperatorAfter::Stand,
        }
    }
}

/// The launch file's `record` block: what the run's folder keeps. The default keeps every
/// sample; a long run may keep less (a minute of every sample is ~70 MB of run.mcap and
/// ~60 MB of truth.csv).
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct RecordSettings {
    /// run.mcap keeps the per-tick streams (sensors, ground truth, estimates, commands) every
    /// this many ticks; plans, status, control, faults and terrain patches are all kept. The
    /// live view is served from the same channels: it is thinned alike.
    pub every_ticks: u64,
    /// Write truth.csv (every tick's ground truth as text; run.mcap has it too, bit for bit,
    /// when `every_ticks` is 1).
    pub truth_csv: bool,
}

impl Default for RecordSettings {
    fn default() -> Self {
        Self {
            every_ticks: 1,
            truth_csv: true,
        }
    }
}

fn default_cpu_latency() -> Option<u32> {
    Some(0)
}

fn default_swap_warmup() -> f64 {
    0.2
}

impl Validate for LaunchFile {
    fn validate(&self) -> Result<(), Invalid> {
        use config_io::check::{up_to, within};
        up_to("ready_timeout_s", self.ready_timeout_s, MAX_READY_TIMEOUT_S)?;
        if let Some(t) = self.wall_timeout_s {
            up_to("wall_timeout_s", t, MAX_WALL_TIMEOUT_S)?;
        }
        if let Some(x) = self.pace {
            within("pace", x, 1e-3, crate::MAX_PACE)?;
        }
        self.visualization.check()?;
        if let Some(b) = &self.bridge {
            b.check(&bridge_topics())?;
        }
        if self.record.every_ticks == 0 {
            return Err(Invalid::new(
                "record.every_ticks",
                "must be ≥ 1 (1 keeps every sample)",
            ));
        }
        within(
            "record.every_ticks",
            self.record.every_ticks as f64,
            1.0,
            MAX_EVERY_TICKS as f64,
        )?;
        if let Some(us) = self.cpu_latency_us {
            within("cpu_latency_us", f64::from(us), 0.0, 1e6)?;
        }
        let mut seen = HashMap::new();
        let mut roles = BTreeMap::new();
        for (i, p) in self.processes.iter().enumerate() {
            if p.name.is_empty()
                || !p
                    .name
                    .chars()
                    .all(|c| c.is_ascii_alphanumeric() || c == '_' || c == '-')
            {
                return Err(Invalid::new(
                    format!("processes[{i}].name"),
                    format!("`{}`: use letters, digits, `_` or `-`", p.name),
                ));
            }
            let Some(role) = p.role() else {
                return Err(Invalid::new(
                    format!("processes[{i}].role"),
                    format!(
                        "`{}` is no role's name: give it a `role:` (one of {})",
                        p.name,
                        Role::names()
                    ),
                ));
            };
            if let Some(other) = Role::from_name(&p.name)
                && other != role
            {
                return Err(Invalid::new(
                    format!("processes[{i}].name"),
                    format!(
                        "`{}` names another role than its `role:` ({role:?})",
                        p.name
                    ),
                ));
            }
            if let Some(first) = roles.insert(role, i) {
                return Err(Invalid::new(
                    format!("processes[{i}].role"),
                    format!(
                        "a second {} (processes[{first}] is one; a standby is `standby: true`)",
                        role.name()
                    ),
                ));
            }
            if p.standby && !HOT_STANDBY.contains(&role) {
                return Err(Invalid::new(
                    format!("processes[{i}].standby"),
                    format!(
                        "only the {} have a hot standby (asked for `{}`)",
                        HOT_STANDBY.map(Role::name).join(" and the "),
                        p.name
                    ),
                ));
            }
            if seen.insert(p.name.as_str(), i).is_some() {
                return Err(Invalid::new(
                    format!("processes[{i}].name"),
                    format!("process `{}` is listed twice", p.name),
                ));
            }
            if let Some(d) = &p.deadline {
                up_to(
                    &format!("processes[{i}].deadline.budget_us"),
                    d.budget_us,
                    MAX_BUDGET_US,
                )?;
                let count = |f: &str, n: u32| {
                    within(
                        &format!("processes[{i}].deadline.{f}"),
                        f64::from(n),
                        1.0,
                        1e6,
                    )
                };
                count("recover_after", d.recover_after)?;
                if let MissPolicy::SafeStand { after } = d.on_miss {
                    count("on_miss.after", after)?;
                }
                let fits = match d.on_miss {
                    MissPolicy::Count => true,
                    MissPolicy::HoldPlan => role == Role::Planner,
                    MissPolicy::SafeStand { .. } => role == Role::Estimator,
                    MissPolicy::Watchdog => role == Role::Vmc,
                };
                if !fits {
                    return Err(Invalid::new(
                        format!("processes[{i}].deadline.on_miss"),
                        format!(
                            "{:?} does not apply to `{}` (HoldPlan: planner, SafeStand: estimator, Watchdog: vmc, Count: any)",
                            d.on_miss, p.name
                        ),
                    ));
                }
                if role == Role::Sim {
                    return Err(Invalid::new(
                        format!("processes[{i}].deadline"),
                        "the sim is the clock: it has no deadline",
                    ));
                }
            }
            if let Some(r) = &p.restart {
                let f = |n: &str| format!("processes[{i}].restart.{n}");
                within(&f("max_restarts"), f64::from(r.max_restarts), 0.0, 1e4)?;
                up_to(&f("window_s"), r.window_s, MAX_WALL_TIMEOUT_S)?;
                up_to(&f("backoff_ms"), r.backoff_ms, MAX_BACKOFF_MS)?;
                up_to(&f("max_backoff_ms"), r.max_backoff_ms, MAX_BACKOFF_MS)?;
                if role == Role::Sim && r.when != RestartWhen::Never {
                    return Err(Invalid::new(
                        f("when"),
                        "the sim cannot be restarted (its world would start over): use Never",
                    ));
                }
            }
            if let Some(prio) = p.rt.priority
                && !(1..=99).contains(&prio)
            {
                return Err(Invalid::new(
                    format!("processes[{i}].rt.priority"),
                    "SCHED_FIFO priorities are 1–99",
                ));
            }
            if let Some(cpu) = p.rt.cpu
                && cpu >= MAX_CPUS
            {
                return Err(Invalid::new(
                    format!("processes[{i}].rt.cpu"),
                    format!("CPU {cpu}: CPUs are numbered 0–{}", MAX_CPUS - 1),
                ));
            }
        }
        if let Err(e) = self.start_order() {
            return Err(Invalid::new(
                format!("processes[{}].after", e.process),
                e.reason,
            ));
        }
        up_to("swap_warmup_s", self.swap_warmup_s, 60.0)?;
        let role_of = |name: &str| {
            self.processes
                .iter()
                .find(|p| p.name == name)
                .and_then(ProcessSpec::role)
        };
        for (i, sw) in self.swaps.iter().enumerate() {
            if role_of(&sw.process) != Some(Role::Planner) {
                return Err(Invalid::new(
                    format!("swaps[{i}].process"),
                    "only the planner can be hot-swapped",
                ));
            }
            within(&format!("swaps[{i}].at_s"), sw.at_s, 0.0, MAX_AT_S)?;
        }
        for (i, f) in self.faults.iter().enumerate() {
            if !seen.contains_key(f.process.as_str()) {
                return Err(Invalid::new(
                    format!("faults[{i}].process"),
                    format!("`{}` is not in the launch file", f.process),
                ));
            }
            within(&format!("faults[{i}].at_s"), f.at_s, 0.0, MAX_AT_S)?;
            let has_standby = |i: &usize| self.processes[*i].standby;
            if f.standby && !seen.get(f.process.as_str()).is_some_and(has_standby) {
                return Err(Invalid::new(
                    format!("faults[{i}].standby"),
                    format!("`{}` has no hot standby (`standby: true`)", f.process),
                ));
            }
            f.fault.validate(&format!("faults[{i}].fault"))?;
            if role_of(&f.process) == Some(Role::Sim) && f.fault.on_outputs() {
                return Err(Invalid::new(
                    format!("faults[{i}].fault"),
                    "the sim takes Kill, Stall and Rogue faults only",
                ));
            }
        }
        for required in [Role::Sim, Role::Estimator, Role::Vmc] {
            if !roles.contains_key(&required) {
                return Err(Invalid::new(
                    "processes",
                    format!("the stack needs a `{}` process", required.name()),
                ));
            }
        }
        Ok(())
    }
}

impl LaunchFile {
    /// The processes' start order from their `after:` lists.
    pub fn start_order(&self) -> Result<crate::start::StartOrder, crate::start::OrderError> {
        let names: Vec<String> = self.processes.iter().map(|p| p.name.clone()).collect();
        let deps: Vec<Vec<String>> = self
            .processes
            .iter()
            .enumerate()
            .map(|(i, p)| p.after.clone().unwrap_or_else(|| names[..i].to_vec()))
            .collect();
        let order: Vec<(&str, &[String])> = names
            .iter()
            .zip(&deps)
            .map(|(n, d)| (n.as_str(), &d[..]))
            .collect();
        crate::start::StartOrder::new(&order)
    }
}

/// A field that is there (`after: [...]`) as `Some`; absent, its default `None`.
fn present<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Vec<String>>, D::Error> {
    Vec::deserialize(d).map(Some)
}

fn present_role<'de, D: serde::Deserializer<'de>>(d: D) -> Result<Option<Role>, D::Error> {
    Role::deserialize(d).map(Some)
}

impl ProcessSpec {
    /// Its role: the one given, or the one its name names.
    pub fn role(&self) -> Option<Role> {
        self.role.or_else(|| Role::from_name(&self.name))
    }
}

/// The launch file's names of the processes: inside the supervisor a process is known by its
/// role's name (one process per role); events, the summary and `ctl` speak the launch file's.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct ProcessNames {
    /// Role name → the launch entry's name, for the entries named otherwise.
    renamed: BTreeMap<String, String>,
}

impl ProcessNames {
    /// The launch file's name of the process known as `key`.
    pub fn display<'a>(&'a self, key: &'a str) -> &'a str {
        self.renamed.get(key).map_or(key, String::as_str)
    }

    /// The launch file's name of the instance known as `key` (`vmc1`: the VMC entry's hot
    /// standby, named as the entry is, with its instance).
    pub fn display_instance(&self, key: &str) -> String {
        let base = key.trim_end_matches(|c: char| c.is_ascii_digit());
        match self.renamed.get(base) {
            Some(name) => format!("{name}{}", &key[base.len()..]),
            None => key.to_owned(),
        }
    }

    /// The key of the process the launch file (or a `ctl` user) calls `name`; a role's name
    /// is understood too.
    pub fn key<'a>(&'a self, name: &'a str) -> &'a str {
        self.renamed
            .iter()
            .find(|(_, n)| n.as_str() == name)
            .map_or(name, |(k, _)| k.as_str())
    }
}

impl LaunchFile {
    /// The file with every process named by its role (its `after:`, faults and swaps too), and
    /// the names the file gave them. Call on a validated file.
    pub fn by_role(&self) -> (LaunchFile, ProcessNames) {
        let mut names = ProcessNames::default();
        for p in &self.processes {
            if let Some(r) = p.role()
                && r.name() != p.name
            {
                names.renamed.insert(r.name().to_owned(), p.name.clone());
            }
        }
        let key = |n: &str| names.key(n).to_owned();
        let mut file = self.clone();
        for p in &mut file.processes {
            p.name = key(&p.name);
            p.role = None;
            if let Some(after) = &mut p.after {
                for a in after.iter_mut() {
                    *a = key(a);
                }
            }
        }
        for f in &mut file.faults {
            f.process = key(&f.process);
        }
        for s in &mut file.swaps {
            s.process = key(&s.process);
        }
        (file, names)
    }
}

/// A process ready to be started: resolved paths and its full command line.
#[derive(Clone, Debug)]
pub struct ResolvedProcess {
    pub spec: ProcessSpec,
    pub role: Role,
    pub program: PathBuf,
    pub config: Option<PathBuf>,
}

/// A launch file with everything it names loaded and checked.
#[derive(Clone, Debug)]
pub struct Launch {
    /// The launch file, every process named by its role ([`LaunchFile::by_role`]).
    pub file: LaunchFile,
    /// The names the launch file gave the processes.
    pub names: ProcessNames,
    pub path: PathBuf,
    /// Folder of the project's process binaries.
    pub bin_dir: PathBuf,
    pub robot_path: PathBuf,
    pub scenario_path: PathBuf,
    pub robot: RobotDescription,
    pub scenario: Scenario,
    pub processes: Vec<ResolvedProcess>,
    /// Gait cycle (stance + swing) of the planner's config, s: the window of eq. (38).
    pub gait_cycle_s: f64,
    /// The estimator's mode, from its config.
    pub estimator_mode: String,
    /// The planner's period in ticks (its plans fall on multiples of it).
    pub planner_period_ticks: u64,
    /// The horizontal speed the planner caps every plan at, m/s, when it says
    /// (`--check-config`).
    pub planner_speed_limit_mps: Option<f64>,
    /// Scheduled swaps with their resolved paths (configs checked like the launch file's).
    pub swaps: Vec<ResolvedSwap>,
    /// The leg test's gait and legs when the VMC runs it (`--leg-test`).
    pub leg_test: Option<LegTestFacts>,
}

/// A swap with its config and program resolved.
#[derive(Clone, Debug)]
pub struct ResolvedSwap {
    pub at_s: f64,
    pub process: String,
    pub target: SwapTarget,
}

/// What a swap starts: a config its program has checked, and the plan period it reported.
#[derive(Clone, Debug)]
pub struct SwapTarget {
    pub config: PathBuf,
    /// The program instead of the project's own binary.
    pub program: Option<PathBuf>,
    /// The candidate's plan period in ticks, from its `--check-config` facts (none reported:
    /// the planner's it replaces).
    pub period_ticks: Option<u64>,
}

/// Checks the config a swap names (the same check as at launch) and resolves its program.
pub fn resolve_swap(
    process: &str,
    config: &Path,
    command: Option<&str>,
    base: &Path,
    bin_dir: &Path,
    tick_s: f64,
) -> Result<SwapTarget> {
    if process != Role::Planner.name() {
        bail!("only the planner can be hot-swapped (asked: `{process}`)");
    }
    let program = command
        .map(|c| find_program(c, base, bin_dir))
        .transpose()?;
    let checker = program
        .clone()
        .unwrap_or_else(|| bin_dir.join(Role::Planner.binary()));
    let facts = check_process_config(Role::Planner, Some(config), &[], &checker)?;
    Ok(SwapTarget {
        config: config.to_owned(),
        program,
        period_ticks: facts
            .planner
            .map(|p| ((p.period_s / tick_s).round() as u64).max(1)),
    })
}

/// The scenario's commands beyond the planner's speed limit, each as the warning a person
/// reads before the run: when, how fast, and what the plan is clamped to.
pub fn speed_clamps(scenario: &Scenario, limit_mps: Option<f64>) -> Vec<String> {
    let Some(limit) = limit_mps else {
        return Vec::new();
    };
    scenario
        .commands
        .iter()
        .filter_map(|c| {
            let speed = c.forward_mps.hypot(c.lateral_mps);
            (speed > limit).then(|| {
                format!(
                    "the command at {} s asks {speed:.3} m/s; the planner's speed limit is \
                     {limit:.3} m/s (its v_max_mps), so its plans are clamped to it",
                    c.at_s
                )
            })
        })
        .collect()
}

impl Launch {
    /// What instance `instance` of a stage of this run is opened with, in `mode` (the in-process
    /// runner and `resim` open the stages themselves).
    pub fn setup(&self, mode: node::ClockMode, instance: u32) -> node::Setup<'_> {
        node::Setup {
            robot: &self.robot,
            robot_path: &self.robot_path,
            scenario: &self.scenario,
            scenario_path: &self.scenario_path,
            domain: None,
            mode,
            instance,
            standby: false,
        }
    }

    /// Loads the launch file at `path` and everything it names; binaries are looked up in
    /// `bin_dir` unless a process names its own command.
    pub fn load(path: &Path, bin_dir: &Path) -> Result<Self> {
        let given: LaunchFile = config_io::load(path)?;
        let (file, names) = given.by_role();
        let base = path.parent().unwrap_or(Path::new("."));
        let robot_path = base.join(&file.robot);
        let scenario_path = base.join(&file.scenario);
        let robot = RobotDescription::load(&robot_path)?;
        let scenario = Scenario::load(&scenario_path)?;
        let mut processes = Vec::new();
        let mut gait_cycle_s = DEFAULT_GAIT_CYCLE_S;
        let mut planner_period_ticks = 1;
        let mut planner_speed_limit_mps = None;
        let mut estimator_mode = String::new();
        let mut leg_test = None;
        for spec in &file.processes {
            // Validated: every name is a role's.
            let role = Role::from_name(&spec.name).with_context(|| {
                format!(
                    "{}: process `{}`",
                    path.display(),
                    names.display(&spec.name)
                )
            })?;
            let program = match &spec.command {
                Some(c) => find_program(c, base, bin_dir).with_context(|| {
                    format!(
                        "{}: process `{}`",
                        path.display(),
                        names.display(&spec.name)
                    )
                })?,
                None => {
                    let p = bin_dir.join(role.binary());
                    if !p.is_file() {
                        bail!(
                            "{}: process `{}`: its program {} does not exist (build the workspace: cargo build --release --workspace)",
                            path.display(),
                            names.display(&spec.name),
                            p.display()
                        );
                    }
                    p
                }
            };
            let config = spec.config.as_ref().map(|c| base.join(c));
            let facts = check_process_config(role, config.as_deref(), &spec.args, &program)
                .with_context(|| {
                    format!(
                        "{}: process `{}`",
                        path.display(),
                        names.display(&spec.name)
                    )
                })?;
            if let Some(p) = facts.planner {
                gait_cycle_s = p.gait_cycle_s;
                planner_period_ticks = ((p.period_s / scenario.sim.dt_s).round() as u64).max(1);
                planner_speed_limit_mps = p.speed_limit_mps;
            }
            if let Some(mode) = facts.estimator_mode {
                estimator_mode = mode;
            }
            if let Some(leg) = facts.leg_test {
                if !scenario.initial.trunk_held {
                    bail!(
                        "{}: process `vmc` runs the leg test, but the scenario does not hold \
                         the trunk (`initial: (trunk_held: true)`)",
                        path.display()
                    );
                }
                leg_test = Some(leg);
            }
            processes.push(ResolvedProcess {
                spec: spec.clone(),
                role,
                program,
                config,
            });
        }
        let mut swaps = Vec::new();
        for (i, sw) in file.swaps.iter().enumerate() {
            let target = resolve_swap(
                &sw.process,
                &base.join(&sw.config),
                sw.command.as_deref(),
                base,
                bin_dir,
                scenario.sim.dt_s,
            )
            .with_context(|| format!("{}: swaps[{i}]", path.display()))?;
            swaps.push(ResolvedSwap {
                at_s: sw.at_s,
                process: sw.process.clone(),
                target,
            });
        }
        Ok(Self {
            planner_period_ticks,
            planner_speed_limit_mps,
            swaps,
            file,
            names,
            path: path.to_owned(),
            bin_dir: bin_dir.to_owned(),
            robot_path,
            scenario_path,
            robot,
            scenario,
            processes,
            gait_cycle_s,
            estimator_mode,
            leg_test,
        })
    }
}

/// Gait cycle used for eq. (38) when no planner config gives one, s.
const DEFAULT_GAIT_CYCLE_S: f64 = 0.5;

/// How long a program has to answer `--check-config`.
const CHECK_TIMEOUT: std::time::Duration = std::time::Duration::from_secs(10);

/// Checks a process's config with that process's own `program` (`--check-config`: a third-party
/// process brings its own config schema), so a bad file is refused before anything starts, and
/// returns what the config tells the supervisor.
fn check_process_config(
    role: Role,
    config: Option<&Path>,
    args: &[String],
    program: &Path,
) -> Result<ConfigFacts> {
    let config = match (config, role.takes_config()) {
        (None, true) => bail!("needs a `config` file"),
        (Some(_), false) => bail!("takes no `config` file"),
        (None, false) => return Ok(ConfigFacts::default()),
        (Some(c), true) => c,
    };
    let out = run_check(program, config, args)?;
    if !out.status.success() {
        bail!("{}", String::from_utf8_lossy(&out.stderr).trim_end());
    }
    let facts: ConfigFacts = serde_json::from_slice(&out.stdout).with_context(|| {
        format!(
            "{} {} printed no facts: {}",
            program.display(),
            runtime::check::FLAG,
            String::from_utf8_lossy(&out.stdout)
        )
    })?;
    facts.validate().map_err(|i| {
        anyhow::anyhow!(
            "{} {} answered `{}`: {}",
            program.display(),
            runtime::check::FLAG,
            i.field,
            i.reason
        )
    })?;
    Ok(facts)
}

/// `program --check-config config args…`, answered within [`CHECK_TIMEOUT`].
fn run_check(program: &Path, config: &Path, args: &[String]) -> Result<std::process::Output> {
    use std::process::Stdio;
    let what = || format!("{} {}", program.display(), runtime::check::FLAG);
    let mut child = std::process::Command::new(program)
        .arg(runtime::check::FLAG)
        .arg(config)
        .args(args)
        .stdin(Stdio::null())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .with_context(|| format!("running {}", what()))?;
    let deadline = std::time::Instant::now() + CHECK_TIMEOUT;
    // Its answer is a line or an error message: far below a pipe's buffer, so waiting for the
    // exit before reading cannot block it.
    while child.try_wait()?.is_none() {
        if std::time::Instant::now() > deadline {
            let _ = child.kill();
            let _ = child.wait();
            bail!(
                "{} did not answer within {} s (a process must check its config and exit)",
                what(),
                CHECK_TIMEOUT.as_secs()
            );
        }
        std::thread::sleep(std::time::Duration::from_millis(2));
    }
    child
        .wait_with_output()
        .with_context(|| format!("running {}", what()))
}

/// A command given as a path (relative to the launch file), or a name: one of the workspace's
/// binaries (beside the supervisor, e.g. `cruise_planner`), else a program on PATH.
pub(crate) fn find_program(command: &str, base: &Path, bin_dir: &Path) -> Result<PathBuf> {
    if command.contains('/') {
        let p = base.join(command);
        if p.is_file() {
            return Ok(p);
        }
        bail!("command `{command}` does not exist ({})", p.display());
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::iter::once(bin_dir.to_owned())
        .chain(std::env::split_paths(&path))
        .map(|d| d.join(command))
        .find(|p| p.is_file())
        .with_context(|| {
            format!(
                "command `{command}` is neither in {} nor on PATH",
                bin_dir.display()
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_bridge_block_defaults_to_loopback_and_a_bad_field_is_named() {
        let ok = |more: &str| {
            let text = format!(
                r#"Launch(name: "t", robot: "r.ron", scenario: "s.ron", mode: Lockstep, processes: [(name: "estimator"), (name: "planner"), (name: "vmc"), (name: "sim")], {more})"#
            );
            ron::from_str::<LaunchFile>(&text).unwrap().validate()
        };
        let f: LaunchFile = ron::from_str(
            r#"Launch(name: "t", robot: "r.ron", scenario: "s.ron", mode: Lockstep, processes: [], bridge: Some(()))"#,
        )
        .unwrap();
        let b = f.bridge.expect("a bridge");
        assert_eq!(b.listen, [DEFAULT_BRIDGE_LISTEN]);
        assert!(!b.remote_writes);
        assert!(ok(r#"bridge: Some((rates_hz: {"/sim/ground_truth": 50.0}))"#).is_ok());
        for (more, field) in [
            (
                r#"bridge: Some((listen: ["udp/1.2.3.4:5"]))"#,
                "bridge.listen[0]",
            ),
            (
                r#"bridge: Some((ros_domain_id: 300))"#,
                "bridge.ros_domain_id",
            ),
            (
                r#"bridge: Some((rates_hz: {"/sim/nothing": 5.0}))"#,
                "bridge.rates_hz[\"/sim/nothing\"]",
            ),
            (
                r#"bridge: Some((rates_hz: {"/vmc/command": 0.0}))"#,
                "bridge.rates_hz[\"/vmc/command\"]",
            ),
            (
                r#"bridge: Some((wait_for_subscriber_s: Some(-1.0)))"#,
                "bridge.wait_for_subscriber_s",
            ),
        ] {
            let e = ok(more).expect_err(more);
            assert_eq!(e.field, field, "{more}: {e:?}");
        }
    }

    fn launch(processes: &str) -> LaunchFile {
        let text = format!(
            r#"Launch(name: "t", robot: "r.ron", scenario: "s.ron", mode: Lockstep, processes: [{processes}])"#
        );
        ron::from_str(&text).unwrap()
    }

    #[test]
    fn an_entry_of_any_name_is_known_by_its_role_inside_and_by_its_name_outside() {
        let f = launch(
            r#"(name: "estimator"), (name: "paper_planner", role: Planner),
               (name: "vmc", after: ["paper_planner"]), (name: "sim")"#,
        );
        f.validate().unwrap();
        let (by_role, names) = f.by_role();
        assert_eq!(by_role.processes[1].name, "planner");
        assert_eq!(by_role.processes[2].after, Some(vec!["planner".to_owned()]));
        assert_eq!(names.display("planner"), "paper_planner");
        assert_eq!(names.display("vmc"), "vmc");
        assert_eq!(names.key("paper_planner"), "planner");
        assert_eq!(names.key("planner"), "planner");
    }

    #[test]
    fn an_entry_without_a_role_must_be_named_after_one_and_a_role_is_played_once() {
        let f =
            launch(r#"(name: "estimator"), (name: "my_planner"), (name: "vmc"), (name: "sim")"#);
        let e = f.validate().unwrap_err();
        assert_eq!(e.field, "processes[1].role", "{e:?}");
        let f = launch(
            r#"(name: "estimator"), (name: "a", role: Planner), (name: "b", role: Planner),
               (name: "vmc"), (name: "sim")"#,
        );
        let e = f.validate().unwrap_err();
        assert!(
            e.field == "processes[2].role" && e.reason.contains("second planner"),
            "{e:?}"
        );
        let f = launch(r#"(name: "estimator"), (name: "vmc", role: Planner), (name: "sim")"#);
        assert_eq!(f.validate().unwrap_err().field, "processes[1].name");
    }

    #[test]
    fn without_after_a_process_waits_for_every_process_before_it() {
        let f = launch(r#"(name: "estimator"), (name: "planner"), (name: "vmc"), (name: "sim")"#);
        let mut order = f.start_order().unwrap();
        let mut ready = [false; 4];
        for next in 0..4 {
            assert_eq!(
                order.startable(&ready),
                [next],
                "one at a time, in the list's order"
            );
            ready[next] = true;
        }
    }

    #[test]
    fn after_lets_independent_processes_start_together() {
        let f = launch(
            r#"(name: "estimator"), (name: "planner", after: ["estimator"]),
               (name: "vmc", after: ["estimator"]), (name: "sim", after: ["planner", "vmc"])"#,
        );
        let mut order = f.start_order().unwrap();
        assert_eq!(order.startable(&[false; 4]), [0]);
        assert_eq!(order.startable(&[true, false, false, false]), [1, 2]);
        assert!(f.validate().is_ok());
    }
}

/// The launch file's `visualization` block: how often the well-known channels are drawn and
/// how.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields, default)]
pub struct VizSettings {
    /// Frame transforms and the scene per second of sim time (the contract's channels keep
    /// every sample; these are for the eye: 30 Hz is a display's rate).
    pub rate_hz: f64,
    /// Foot-force arrow length per newton, m/N (the A1's stance forces of ~30–60 N give
    /// arrows of a thigh's length).
    pub force_m_per_n: f64,
    /// Footholds shown (the newest; a trot places 4 per cycle).
    pub footholds: usize,
    /// The commanded path drawn ahead of the trunk, s.
    pub path_horizon_s: f64,
    /// The terrain under the robot redrawn per second of sim time (it moves with the trunk by
    /// a patch's width in about a second of a fast trot).
    pub terrain_rate_hz: f64,
    /// What the live view (`--foxglove`) holds for a client that reads slower than the run
    /// sends, MB; beyond it the oldest messages are dropped and counted. 8 MB is about 2 s of
    /// every channel at `--pace 1`.
    pub live_buffer_mb: f64,
}

impl Default for VizSettings {
    fn default() -> Self {
        Self {
            rate_hz: 30.0,
            force_m_per_n: 0.004,
            footholds: 16,
            path_horizon_s: 2.0,
            terrain_rate_hz: 2.0,
            live_buffer_mb: 8.0,
        }
    }
}

/// The most footholds drawn (each is a marker of every scene update).
pub const MAX_FOOTHOLDS: usize = 1_000;
/// The live view's buffer per client, MB: many frames of the largest message (a flat trot's
/// terrain mesh is 10.6 KB; a message larger than the buffer never reaches a slow client), at
/// most what one client may cost the supervisor.
pub const MIN_LIVE_BUFFER_MB: f64 = 0.25;
pub const MAX_LIVE_BUFFER_MB: f64 = 1024.0;

impl VizSettings {
    /// The launch file's fields, named `visualization.*` in an error.
    pub fn check(&self) -> Result<(), config_io::Invalid> {
        use config_io::check;
        check::positive("visualization.rate_hz", self.rate_hz)?;
        if self.rate_hz > 1000.0 {
            return Err(config_io::Invalid::new(
                "visualization.rate_hz",
                format!("{} Hz: at most 1000 (the sim's tick rate)", self.rate_hz),
            ));
        }
        check::within("visualization.force_m_per_n", self.force_m_per_n, 0.0, 1.0)?;
        check::within(
            "visualization.footholds",
            self.footholds as f64,
            0.0,
            MAX_FOOTHOLDS as f64,
        )?;
        check::within(
            "visualization.path_horizon_s",
            self.path_horizon_s,
            0.0,
            60.0,
        )?;
        check::up_to(
            "visualization.terrain_rate_hz",
            self.terrain_rate_hz,
            1000.0,
        )?;
        // At least a terrain mesh's frame; at most what a client may cost the supervisor.
        check::within(
            "visualization.live_buffer_mb",
            self.live_buffer_mb,
            MIN_LIVE_BUFFER_MB,
            MAX_LIVE_BUFFER_MB,
        )?;
        Ok(())
    }
}
