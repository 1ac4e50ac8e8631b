//! `sim_process`: the robot's hardware on rapier3d (see [`sim::hardware`]).

fn main() -> std::process::ExitCode {
    runtime::source::main::<sim::hardware::SimSource<sim::Simulation>>()
}
