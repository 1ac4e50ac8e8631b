//! `planner`: the upper controller's plans at its own rate ([`planner::PlannerTask`]).
fn main() -> std::process::ExitCode {
    runtime::task::main::<planner::PlannerTask>()
}
