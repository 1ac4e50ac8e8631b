//! `bridge`: the run's services on Zenoh (see the crate's doc). The supervisor starts it for a
//! launch file with a `bridge` block.
fn main() -> std::process::ExitCode {
    bridge::main()
}
