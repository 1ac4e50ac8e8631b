//! `supervisor`: the stack's one command line ([`tools::main`]).
fn main() -> std::process::ExitCode {
    tools::main()
}
