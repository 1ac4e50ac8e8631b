//! `vmc`: joint torques from the estimate and the plan ([`vmc::VmcTask`]); `--leg-test`: the
//! paper's VMC-against-inverse-dynamics leg (§VII-D, [`vmc::LegTestTask`]).
fn main() -> std::process::ExitCode {
    const LEG_TEST: &str = "the VMC-against-inverse-dynamics leg test (the trunk held fixed)";
    runtime::task::main_either::<vmc::VmcTask, vmc::LegTestTask>("leg-test", LEG_TEST)
}
