//! `planner_proxy`: the planner role on the robot's host, its plans made by a `remote_planner`
//! on another host over Zenoh ([`bridge::remote_task`]).
fn main() -> std::process::ExitCode {
    runtime::task::main::<bridge::remote_task::Proxy<planner::PlannerTask>>()
}
