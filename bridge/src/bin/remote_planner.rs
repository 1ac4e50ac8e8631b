//! `remote_planner`: the planner on another host, serving a run's `planner_proxy` over Zenoh
//! ([`bridge::remote_task`]).
fn main() -> std::process::ExitCode {
    bridge::remote_task::main::<planner::PlannerTask>()
}
