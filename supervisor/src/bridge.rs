//! The Zenoh bridge's process (`bridge`, a launch file's `bridge` block): started once the
//! supervisor has opened every service and before the stack, so it reads from the first tick;
//! off the control chain (no deadline, no lockstep gate: the stack never waits for it); ended
//! with the run. Its stdout says when it is ready and, at its end, what it sent per topic
//! (written to the run's `bridge.json`).

use std::io::{BufRead, BufReader};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::mpsc;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow, bail};

use crate::launch::{BridgeSettings, Launch};

/// The line the bridge prints once its ports are open (`bridge::READY`).
const READY: &str = "bridge ready";
/// Its binary, beside the supervisor's.
pub const BINARY: &str = "bridge";
/// The file of the run's folder with the bridge's counts per topic.
pub const FILE: &str = "bridge.json";

pub struct Bridge {
    child: Child,
    lines: mpsc::Receiver<String>,
}

impl Bridge {
    /// Starts the bridge of `launch` for `domain` and waits (up to the launch file's
    /// `ready_timeout_s`) for it to say it is ready.
    pub fn start(
        launch: &Launch,
        settings: &BridgeSettings,
        domain: &str,
        out_dir: &Path,
    ) -> Result<Self> {
        let mut settings = settings.clone();
        // Its Zenoh file is relative to the launch file, as every path of it.
        if let Some(file) = &settings.zenoh_config {
            let base = launch.path.parent().unwrap_or(Path::new("."));
            settings.zenoh_config = Some(base.join(file).display().to_string());
        }
        let ron = ron::to_string(&settings).context("the bridge's settings as RON")?;
        let program = launch.bin_dir.join(BINARY);
        let log = std::fs::File::create(out_dir.join("bridge.stderr"))
            .with_context(|| format!("creating {}", out_dir.join("bridge.stderr").display()))?;
        let mut cmd = Command::new(&program);
        cmd.args(["--domain", domain, "--settings", &ron])
            .stdin(Stdio::null())
            .stdout(Stdio::piped())
            .stderr(log);
        crate::children::ends_with_the_supervisor(&mut cmd);
        let mut child = cmd
            .spawn()
            .with_context(|| format!("starting the bridge ({})", program.display()))?;
        let stdout = child
            .stdout
            .take()
            .ok_or_else(|| anyhow!("the bridge's stdout"))?;
        let (tx, lines) = mpsc::channel();
        std::thread::Builder::new()
            .name("bridge-out".into())
            .spawn(move || {
                for line in BufReader::new(stdout).lines().map_while(Result::ok) {
                    if tx.send(line).is_err() {
                        break;
                    }
                }
            })
            .context("the bridge's stdout reader")?;
        let mut bridge = Self { child, lines };
        let deadline = Instant::now()
            + Duration::from_secs_f64(
                launch.file.ready_timeout_s + settings.wait_for_subscriber_s.unwrap_or(0.0),
            );
        loop {
            let left = deadline.saturating_duration_since(Instant::now());
            match bridge
                .lines
                .recv_timeout(left.min(Duration::from_millis(100)))
            {
                Ok(line) if line == READY => break,
                Ok(_) => {}
                Err(mpsc::RecvTimeoutError::Timeout) => {
                    if let Some(status) = bridge.child.try_wait()? {
                        bail!(
                            "the bridge exited before it was ready ({status}); see {}",
                            out_dir.join("bridge.stderr").display()
                        );
                    }
                    if left.is_zero() {
                        bridge.stop(out_dir);
                        bail!(
                            "the bridge was not ready within ready_timeout_s = {} s (plus \
                             bridge.wait_for_subscriber_s)",
                            launch.file.ready_timeout_s
                        );
                    }
                }
                Err(mpsc::RecvTimeoutError::Disconnected) => {
                    let status = bridge.child.wait()?;
                    bail!(
                        "the bridge exited before it was ready ({status}); see {}",
                        out_dir.join("bridge.stderr").display()
                    );
                }
            }
        }
        tracing::info!(
            "supervisor: bridge ready on {:?} (ROS domain {})",
            settings.listen,
            settings.ros_domain_id
        );
        Ok(bridge)
    }

    /// Ends the bridge (SIGTERM; killed after the children's grace) and writes its counts to
    /// `bridge.json`.
    pub fn stop(mut self, out_dir: &Path) {
        if let Some(status) = self.child.try_wait().ok().flatten() {
            // Not restarted: the robot does not need it, and its remote readers saw its
            // liveliness tokens go.
            tracing::warn!("supervisor: the bridge had exited during the run ({status})");
        } else {
            // It sends what it holds and its counts before it exits.
            crate::children::terminate(&mut self.child, BINARY);
            // Reaped by then: its status says whether it sent its end.
            if let Ok(Some(status)) = self.child.try_wait()
                && !status.success()
            {
                tracing::warn!(
                    "supervisor: the bridge ended with {status}; see {}",
                    out_dir.join("bridge.stderr").display()
                );
            }
        }
        // Its last line: what it sent per topic.
        if let Some(counts) = self.lines.try_iter().filter(|l| l.starts_with('{')).last()
            && let Err(e) = std::fs::write(out_dir.join(FILE), counts)
        {
            tracing::warn!("supervisor: writing {FILE}: {e}");
        }
    }
}
