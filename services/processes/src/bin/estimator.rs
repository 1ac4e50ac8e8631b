//! `estimator`: sensor samples in, state estimates out ([`estimator::EstimatorTask`]).
fn main() -> std::process::ExitCode {
    runtime::task::main::<estimator::EstimatorTask>()
}
