//! `sim_mujoco`: the robot's hardware on MuJoCo (see [`sim::mujoco`]), in place of
//! `sim_process` as a launch file's `sim` (`command: Some("sim_mujoco")`).

fn main() -> std::process::ExitCode {
    runtime::source::main::<sim::hardware::SimSource<sim::mujoco::MujocoWorld>>()
}
