//! Prints a robot file as MuJoCo MJCF on flat ground (the model `sim_vs_mujoco` times):
//! `cargo run --release -p sim_process --example mjcf -- configs/robots/a1.ron > a1.xml`.

use std::process::ExitCode;

fn main() -> ExitCode {
    let Some(path) = std::env::args().nth(1) else {
        eprintln!("usage: mjcf ROBOT.ron");
        return ExitCode::from(2);
    };
    match robot_model::RobotDescription::load(std::path::Path::new(&path)) {
        Ok(robot) => {
            print!(
                "{}",
                sim::mjcf::robot_on_flat_ground(
                    &robot,
                    0.001,
                    robot.foot_friction,
                    scenario::MujocoFriction::default(),
                    sim::mjcf::Drive::Torque,
                )
            );
            ExitCode::SUCCESS
        }
        Err(e) => {
            eprintln!("{e}");
            ExitCode::from(2)
        }
    }
}
