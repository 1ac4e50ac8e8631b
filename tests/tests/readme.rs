//! The README's commands work: every line of its shell blocks is run here (the demo to its end,
//! the other runs checked with `--check`, every `ctl` line against a run going on), but `.ci/run`
//! (this suite) and `ctl teleop` (it needs a terminal: typed through tmux in `realtime.rs`).

use crate::common::*;

/// The README's shell lines, in order (`cargo build … && CMD` gives CMD: the suite is built).
fn readme_commands() -> Vec<String> {
    let text = std::fs::read_to_string(root().join("README.md")).expect("README.md");
    let mut out = Vec::new();
    let mut in_block = false;
    for line in text.lines() {
        match (in_block, line.trim()) {
            (false, "```sh") => in_block = true,
            (true, "```") => in_block = false,
            (true, l) if !l.is_empty() && !l.starts_with('#') => {
                let cmd = l.rsplit("&& ").next().unwrap_or(l);
                out.push(cmd.trim().to_owned());
            }
            _ => {}
        }
    }
    out
}

/// The words of `line` after `./target/release/supervisor`, `--domain D` made `domain`.
fn args_of(line: &str, domain: &str) -> Vec<String> {
    let mut words: Vec<String> = line.split_whitespace().skip(1).map(str::to_owned).collect();
    for k in 1..words.len() {
        if words[k - 1] == "--domain" && words[k] == "D" {
            words[k] = domain.to_owned();
        }
    }
    words
}

#[test]
fn every_command_of_the_readme_runs() {
    let commands = readme_commands();
    assert!(commands.len() >= 10, "{commands:?}");
    let supervisor_line = |c: &String| c.starts_with("./target/release/supervisor ");
    for c in &commands {
        assert!(
            supervisor_line(c) || c == ".ci/run",
            "a README command this test does not know: `{c}`"
        );
    }
    // The runs: the demo to its end, the others checked.
    for c in commands.iter().filter(|c| c.contains(" run ")) {
        let words = args_of(c, "");
        let demo = c.ends_with("configs/launch/demo.ron");
        let (mut cmd, _, out) = run_command(&words[1], "readme");
        if !demo {
            cmd.args(&words[2..]);
            if !words.iter().any(|w| w == "--check") {
                cmd.arg("--check");
            }
        }
        let o = cmd.output().expect("supervisor runs");
        // The run's folder goes with the test, as a `Run`'s does.
        let _ = std::fs::remove_dir_all(&out);
        assert!(
            o.status.success(),
            "`{c}` exited {:?}: {}",
            o.status.code(),
            String::from_utf8_lossy(&o.stderr)
        );
        if demo {
            let said = String::from_utf8_lossy(&o.stdout);
            assert!(
                said.contains("stayed up") && said.contains("scenario: trot 0.30 m/s fwd"),
                "{said}"
            );
        }
    }
    // The ctl lines, against a run going on; `stop` ends it.
    let mut bg =
        Background::start_with("configs/launch/trot_ctl.ron", "readmectl", &["--pace", "2"]);
    bg.wait_for_sim_time(2.0);
    for c in commands.iter().filter(|c| c.contains(" ctl ")) {
        let mut words = args_of(c, &bg.domain);
        match words.get(1).map(String::as_str) {
            Some("teleop") => continue,
            Some("echo") => words.extend(["--count".into(), "1".into()]),
            Some("hz") => words.extend(["--count", "1", "--window", "0.5"].map(String::from)),
            _ => {}
        }
        let o = std::process::Command::new(supervisor())
            .current_dir(root())
            .args(&words)
            .output()
            .expect("supervisor ctl runs");
        assert!(
            o.status.success(),
            "`{c}` exited {:?}: {}",
            o.status.code(),
            String::from_utf8_lossy(&o.stderr)
        );
    }
    let run = bg.finish();
    assert_eq!(
        run.output.status.code(),
        Some(4),
        "stopped by the README's `ctl stop`"
    );
    assert_clean(&run);
}
