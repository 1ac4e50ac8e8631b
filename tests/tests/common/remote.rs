//! A planner on "another host" for the tests: `remote_planner` serving a run whose planner role
//! is `planner_proxy`, reached through the run's bridge (configs/remote/planner.ron's fields).

use std::process::{Child, Command, Stdio};
use std::time::Duration;

use super::{TempFile, bin_dir, launch_file, root, temp_file};

/// A launch file of the project's stack on `scenario` in `mode` whose planner role is
/// `planner_proxy` connecting to `endpoint`, with a bridge listening on `listen`; and the
/// proxy's config (keep both while the run lasts).
pub fn remote_planned(
    name: &str,
    mode: &str,
    scenario: &str,
    endpoint: &str,
    listen: &[&str],
    extra: &str,
) -> (TempFile, TempFile) {
    let planner = root().join("configs/controllers/planner.ron");
    let proxy = temp_file(
        &format!("{name}_proxy.ron"),
        &format!(
            r#"(endpoint: "{endpoint}", config: "{}", connect_timeout_s: 50.0)"#,
            planner.display()
        ),
    );
    let listen = serde_json::to_string(listen).expect("JSON of strings");
    let local = launch_file(
        name,
        mode,
        scenario,
        r#"command: Some("planner_proxy")"#,
        "",
        &format!("ready_timeout_s: 60.0, bridge: Some((listen: {listen})), {extra}"),
    );
    let at = |cfg: &std::path::Path| format!(r#"config: Some("{}"), command"#, cfg.display());
    let text = std::fs::read_to_string(&*local).expect("the launch file");
    assert!(text.contains(&at(&planner)), "{text}");
    let text = text.replacen(&at(&planner), &at(&proxy), 1);
    (temp_file(&format!("{name}.ron"), &text), proxy)
}

/// A `remote_planner` process (killed if the test ends before it does).
pub struct RemotePlanner {
    child: Option<Child>,
}

impl RemotePlanner {
    /// Serves the planner of run `domain` in `mode` (`lockstep`, `realtime`) on `scenario`
    /// (under configs/scenarios/, or a path), through `endpoint`; `wrap`: a command it runs
    /// under (`ip netns exec NS`).
    pub fn start(wrap: &[&str], endpoint: &str, domain: &str, mode: &str, scenario: &str) -> Self {
        let c = root().join("configs");
        let program = bin_dir().join("remote_planner");
        let mut cmd = match wrap.split_first() {
            Some((first, rest)) => {
                let mut cmd = Command::new(first);
                cmd.args(rest).arg(&program);
                cmd
            }
            None => Command::new(&program),
        };
        let child = cmd
            .current_dir(root())
            .args(["--zenoh", endpoint, "--domain", domain, "--mode", mode])
            .arg("--robot")
            .arg(c.join("robots/a1.ron"))
            .arg("--scenario")
            .arg(c.join("scenarios").join(scenario))
            .arg("--config")
            .arg(c.join("controllers/planner.ron"))
            .stdout(Stdio::piped())
            .stderr(Stdio::piped())
            .spawn()
            .expect("remote_planner starts");
        Self { child: Some(child) }
    }

    /// Its end once the run's proxy has gone (within 60 s): the counts it printed last.
    pub fn finish(mut self) -> serde_json::Value {
        let child = self.child.take().expect("a child");
        let pid = child.id();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || tx.send(child.wait_with_output()));
        let out = match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(out) => out.expect("remote_planner's output"),
            Err(_) => {
                // SAFETY: a signal to the child this test started.
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                panic!("remote_planner did not end within 60 s of the run");
            }
        };
        let stdout = String::from_utf8_lossy(&out.stdout);
        assert!(
            out.status.success(),
            "remote_planner: {:?}\n{stdout}\n{}",
            out.status,
            String::from_utf8_lossy(&out.stderr)
        );
        let last = stdout.lines().last().unwrap_or_default();
        serde_json::from_str(last).unwrap_or_else(|e| panic!("{e}: {stdout}"))
    }
}

impl Drop for RemotePlanner {
    fn drop(&mut self) {
        if let Some(mut child) = self.child.take() {
            let _ = child.kill();
            let _ = child.wait();
        }
    }
}
