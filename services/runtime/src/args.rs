//! The command line every process of the stack takes; the supervisor fills it in.

use std::path::PathBuf;

use clap::Args;
pub use node::ClockMode;

/// Arguments common to every process.
#[derive(Args, Clone, Debug)]
pub struct ProcessArgs {
    /// Domain of the run: isolates its iceoryx2 services and files from every other run.
    #[arg(long)]
    pub domain: String,
    /// Robot description (RON).
    #[arg(long)]
    pub robot: PathBuf,
    /// Scenario (RON).
    #[arg(long)]
    pub scenario: PathBuf,
    /// Clock mode of the run.
    #[arg(long, value_enum, default_value_t = ClockMode::Lockstep)]
    pub mode: ClockMode,
    /// Instance number (distinguishes two planners during a hot swap).
    #[arg(long, default_value_t = 0)]
    pub instance: u32,
    /// SCHED_FIFO priority (1–99); none: the default scheduler.
    #[arg(long)]
    pub rt_priority: Option<u8>,
    /// CPU to pin the process to.
    #[arg(long)]
    pub cpu: Option<usize>,
    /// Lock all memory (mlockall) to avoid page faults in the loop.
    #[arg(long, default_value_t = false)]
    pub lock_memory: bool,
}

impl ProcessArgs {
    /// What a task or source of this process is opened with (`standby`: started as a hot
    /// standby).
    pub fn setup<'a>(
        &'a self,
        robot: &'a robot_model::RobotDescription,
        scenario: &'a scenario::Scenario,
        standby: bool,
    ) -> node::Setup<'a> {
        node::Setup {
            robot,
            robot_path: &self.robot,
            scenario,
            scenario_path: &self.scenario,
            domain: Some(&self.domain),
            mode: self.mode,
            instance: self.instance,
            standby,
        }
    }
}
