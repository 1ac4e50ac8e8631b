//! The launch file (`configs/launch/*.ron`): which processes make up the stack, in which order,
//! with which configs; the robot, the scenario and the clock mode. Everything it names is loaded
//! and checked before any process starts.

use std::collections::HashMap;
use std::path::{Path, PathBuf};

use anyhow::{Context, Result, bail};
use config_io::{Invalid, Validate};
use robot_model::RobotDescription;
use runtime::ClockMode;
use scenario::Scenario;
use serde::Deserialize;

/// The processes the stack knows, and the binary each one runs by default.
pub const KNOWN_PROCESSES: [(&str, &str); 4] = [
    ("sim", "sim_process"),
    ("estimator", "estimator"),
    ("planner", "planner"),
    ("vmc", "vmc"),
];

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
    /// One of [`KNOWN_PROCESSES`].
    pub name: String,
    /// Program to run; default: the project's own binary for this process, beside the supervisor.
    #[serde(default)]
    pub command: Option<String>,
    /// Extra arguments.
    #[serde(default)]
    pub args: Vec<String>,
    /// The process's config file (relative to the launch file).
    #[serde(default)]
    pub config: Option<String>,
    /// Processes that must be ready before this one starts.
    #[serde(default)]
    pub after: Vec<String>,
    #[serde(default)]
    pub rt: RtSettings,
}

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
}

impl Validate for LaunchFile {
    fn validate(&self) -> Result<(), Invalid> {
        config_io::check::positive("ready_timeout_s", self.ready_timeout_s)?;
        if let Some(t) = self.wall_timeout_s {
            config_io::check::positive("wall_timeout_s", t)?;
        }
        let mut seen = HashMap::new();
        for (i, p) in self.processes.iter().enumerate() {
            if !KNOWN_PROCESSES.iter().any(|(n, _)| *n == p.name) {
                let known: Vec<_> = KNOWN_PROCESSES.iter().map(|(n, _)| *n).collect();
                return Err(Invalid::new(
                    format!("processes[{i}].name"),
                    format!("unknown process `{}` (known: {})", p.name, known.join(", ")),
                ));
            }
            if seen.insert(p.name.as_str(), i).is_some() {
                return Err(Invalid::new(
                    format!("processes[{i}].name"),
                    format!("process `{}` is listed twice", p.name),
                ));
            }
            if let Some(prio) = p.rt.priority
                && !(1..=99).contains(&prio)
            {
                return Err(Invalid::new(
                    format!("processes[{i}].rt.priority"),
                    "SCHED_FIFO priorities are 1–99",
                ));
            }
        }
        for (i, p) in self.processes.iter().enumerate() {
            for dep in &p.after {
                match seen.get(dep.as_str()) {
                    None => {
                        return Err(Invalid::new(
                            format!("processes[{i}].after"),
                            format!(
                                "`{}` waits for `{dep}`, which is not in the launch file",
                                p.name
                            ),
                        ));
                    }
                    Some(j) if *j >= i => {
                        return Err(Invalid::new(
                            format!("processes[{i}].after"),
                            format!(
                                "`{}` waits for `{dep}`, which starts later: reorder the processes (or the dependencies are circular)",
                                p.name
                            ),
                        ));
                    }
                    Some(_) => {}
                }
            }
        }
        for required in ["sim", "estimator", "vmc"] {
            if !seen.contains_key(required) {
                return Err(Invalid::new(
                    "processes",
                    format!("the stack needs a `{required}` process"),
                ));
            }
        }
        Ok(())
    }
}

/// A process ready to be started: resolved paths and its full command line.
#[derive(Clone, Debug)]
pub struct ResolvedProcess {
    pub spec: ProcessSpec,
    pub program: PathBuf,
    pub config: Option<PathBuf>,
}

/// A launch file with everything it names loaded and checked.
#[derive(Clone, Debug)]
pub struct Launch {
    pub file: LaunchFile,
    pub path: PathBuf,
    pub robot_path: PathBuf,
    pub scenario_path: PathBuf,
    pub robot: RobotDescription,
    pub scenario: Scenario,
    pub processes: Vec<ResolvedProcess>,
    /// Gait cycle (stance + swing) of the planner's config, s: the window of eq. (38).
    pub gait_cycle_s: f64,
    /// The estimator's mode, from its config.
    pub estimator_mode: String,
}

impl Launch {
    /// Loads the launch file at `path` and everything it names; binaries are looked up in
    /// `bin_dir` unless a process names its own command.
    pub fn load(path: &Path, bin_dir: &Path) -> Result<Self> {
        let file: LaunchFile = config_io::load(path)?;
        let base = path.parent().unwrap_or(Path::new("."));
        let robot_path = base.join(&file.robot);
        let scenario_path = base.join(&file.scenario);
        let robot = RobotDescription::load(&robot_path)?;
        let scenario = Scenario::load(&scenario_path)?;
        let mut processes = Vec::new();
        let mut gait_cycle_s = DEFAULT_GAIT_CYCLE_S;
        let mut estimator_mode = String::new();
        for spec in &file.processes {
            let config = spec.config.as_ref().map(|c| base.join(c));
            match check_process_config(&spec.name, config.as_deref())
                .with_context(|| format!("{}: process `{}`", path.display(), spec.name))?
            {
                ProcessFacts::GaitCycle(cycle) => gait_cycle_s = cycle,
                ProcessFacts::EstimatorMode(mode) => estimator_mode = mode,
                ProcessFacts::None => {}
            }
            let program = match &spec.command {
                Some(c) => find_program(c, base)
                    .with_context(|| format!("{}: process `{}`", path.display(), spec.name))?,
                None => {
                    let bin = KNOWN_PROCESSES
                        .iter()
                        .find(|(n, _)| *n == spec.name)
                        .map(|(_, b)| *b)
                        .unwrap_or_default();
                    let p = bin_dir.join(bin);
                    if !p.is_file() {
                        bail!(
                            "{}: process `{}`: its program {} does not exist (build the workspace: cargo build --release --workspace)",
                            path.display(),
                            spec.name,
                            p.display()
                        );
                    }
                    p
                }
            };
            processes.push(ResolvedProcess {
                spec: spec.clone(),
                program,
                config,
            });
        }
        Ok(Self {
            file,
            path: path.to_owned(),
            robot_path,
            scenario_path,
            robot,
            scenario,
            processes,
            gait_cycle_s,
            estimator_mode,
        })
    }
}

/// Gait cycle used for eq. (38) when no planner config gives one, s.
const DEFAULT_GAIT_CYCLE_S: f64 = 0.5;

/// What the supervisor learns from a process's config.
enum ProcessFacts {
    None,
    /// The planner's gait cycle (stance + swing), s.
    GaitCycle(f64),
    EstimatorMode(String),
}

/// Parses a process's config with that process's own type, so a bad file is refused before
/// anything starts.
fn check_process_config(name: &str, config: Option<&Path>) -> Result<ProcessFacts> {
    let needs = matches!(name, "estimator" | "planner" | "vmc");
    match (config, needs) {
        (None, true) => bail!("needs a `config` file"),
        (Some(_), false) => bail!("takes no `config` file"),
        (None, false) => Ok(ProcessFacts::None),
        (Some(c), true) => Ok(match name {
            "estimator" => ProcessFacts::EstimatorMode(
                estimator::EstimatorConfig::load(c)?.mode.name().to_owned(),
            ),
            "planner" => {
                let p = planner::PlannerConfig::load(c)?;
                ProcessFacts::GaitCycle(p.stance_s + p.swing_s)
            }
            _ => vmc::VmcConfig::load(c).map(|_| ProcessFacts::None)?,
        }),
    }
}

/// A command given as a path (relative to the launch file) or a name on PATH.
fn find_program(command: &str, base: &Path) -> Result<PathBuf> {
    if command.contains('/') {
        let p = base.join(command);
        if p.is_file() {
            return Ok(p);
        }
        bail!("command `{command}` does not exist ({})", p.display());
    }
    let path = std::env::var_os("PATH").unwrap_or_default();
    std::env::split_paths(&path)
        .map(|d| d.join(command))
        .find(|p| p.is_file())
        .with_context(|| format!("command `{command}` is not on PATH"))
}
