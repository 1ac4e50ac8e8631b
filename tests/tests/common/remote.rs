//! A planner on "another host" for the tests: `remote_planner` serving a run whose planner role
//! is `planner_proxy`, reached through the run's bridge (configs/remote/planner.ron's fields).

use std::process::{Child, Command};
use std::time::Duration;

use super::{TempFile, bin_dir, launch_file, root, temp_file};

/// A `planner_proxy` config (configs/remote/planner.ron's fields) reaching the remote through
/// `endpoint`, for the planner config `planner` (under configs/controllers/).
pub fn proxy_config(name: &str, endpoint: &str, planner: &str) -> TempFile {
    temp_file(
        &format!("{name}_proxy.ron"),
        &format!(
            r#"(endpoint: "{endpoint}", config: "{}", connect_timeout_s: 50.0)"#,
            root().join("configs/controllers").join(planner).display()
        ),
    )
}

/// A launch file of the project's stack on `scenario` in `mode` whose planner role is
/// `planner_proxy` connecting to `endpoint`, with a bridge listening on `listen`; and the
/// proxy's config (keep both while the run lasts).
pub fn remote_planned(
    name: &str,
    mode: &str,
    scenario: &str,
    endpoint: &str,
    listen: &[&str],
    planner_fields: &str,
    extra: &str,
) -> (TempFile, TempFile) {
    let planner = root().join("configs/controllers/planner.ron");
    let proxy = proxy_config(name, endpoint, "planner.ron");
    let listen = serde_json::to_string(listen).expect("JSON of strings");
    let local = launch_file(
        name,
        mode,
        scenario,
        &format!(r#"command: Some("planner_proxy"), {planner_fields}"#),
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
    /// Its stdout and stderr (files: a pipe nobody reads would block it once full); its
    /// stderr is told if the test fails.
    stdout: TempFile,
    stderr: TempFile,
}

impl RemotePlanner {
    /// Serves the planner of run `domain` in `mode` (`lockstep`, `realtime`) on `scenario`
    /// (under configs/scenarios/, or a path), through `endpoint`, with the project's planner
    /// config; `wrap`: a command it runs under (`ip netns exec NS`).
    pub fn start(wrap: &[&str], endpoint: &str, domain: &str, mode: &str, scenario: &str) -> Self {
        Self::start_with(wrap, endpoint, domain, mode, scenario, "planner.ron", &[])
    }

    /// With the planner config `config` (under configs/controllers/) and more of its
    /// arguments (`--lost-proxy-s 3`, `--instance 1`).
    pub fn start_with(
        wrap: &[&str],
        endpoint: &str,
        domain: &str,
        mode: &str,
        scenario: &str,
        config: &str,
        more: &[&str],
    ) -> Self {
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
        let (stdout, stderr) = (
            temp_file("remote_planner.stdout", ""),
            temp_file("remote_planner.stderr", ""),
        );
        let file = |f: &TempFile| std::fs::File::create(&**f).expect("a log file");
        let child = cmd
            .current_dir(root())
            .args(["--zenoh", endpoint, "--domain", domain, "--mode", mode])
            .arg("--robot")
            .arg(c.join("robots/a1.ron"))
            .arg("--scenario")
            .arg(c.join("scenarios").join(scenario))
            .arg("--config")
            .arg(c.join("controllers").join(config))
            .args(more)
            .stdout(file(&stdout))
            .stderr(file(&stderr))
            .spawn()
            .expect("remote_planner starts");
        Self {
            child: Some(child),
            stdout,
            stderr,
        }
    }

    /// Stops (SIGSTOP) or continues (SIGCONT) it: a remote that goes silent, its link up.
    pub fn pause(&self, paused: bool) {
        let pid = self.child.as_ref().expect("running").id() as i32;
        let signal = if paused { libc::SIGSTOP } else { libc::SIGCONT };
        // SAFETY: a signal to the child this test started.
        assert_eq!(
            unsafe { libc::kill(pid, signal) },
            0,
            "kill({pid}, {signal})"
        );
    }

    /// Its end once the run's proxy has gone (within 60 s): the counts it printed last.
    pub fn finish(mut self) -> serde_json::Value {
        let mut child = self.child.take().expect("a child");
        let pid = child.id();
        let (tx, rx) = std::sync::mpsc::channel();
        std::thread::spawn(move || tx.send(child.wait()));
        let status = match rx.recv_timeout(Duration::from_secs(60)) {
            Ok(status) => status.expect("remote_planner's exit"),
            Err(_) => {
                // SAFETY: a signal to the child this test started.
                unsafe { libc::kill(pid as i32, libc::SIGKILL) };
                panic!("remote_planner did not end within 60 s of the run");
            }
        };
        let stdout = std::fs::read_to_string(&*self.stdout).unwrap_or_default();
        assert!(status.success(), "remote_planner: {status:?}\n{stdout}");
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
        if std::thread::panicking() {
            let text = std::fs::read_to_string(&*self.stderr).unwrap_or_default();
            eprintln!("remote_planner's stderr:\n{text}");
        }
    }
}

/// A second host for the test: a network namespace of its own joined to this one by a veth
/// pair (`10.213.N.1` here, `10.213.N.2` there); gone when dropped. Needs root (CAP_NET_ADMIN)
/// and iproute2 (`.ci/run` installs it); its link's delay and loss, iptables.
///
/// Its link's faults are made where this machine's kernel can make them (it has no netem): a
/// cut by a queue of no packets on each end (tc), loss by netfilter's `statistic` match and delay
/// by NFQUEUE to `netdelay` (tests/src/bin/netdelay.rs), both in the namespace, both ways.
pub struct OtherHost {
    pub name: String,
    /// `netdelay` while the link is delayed (its stdin closed, it lets its packets go and ends).
    delayer: Option<Child>,
    /// The probability each packet is dropped with, while the link loses packets.
    loss: Option<f64>,
    here: String,
    there: String,
    pub here_ip: String,
    pub there_ip: String,
}

/// `ip ARGS`, or why it failed.
fn ip(args: &[&str]) -> Result<(), String> {
    let o = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e} (iproute2 is needed: .ci/run installs it)"))?;
    match o.status.success() {
        true => Ok(()),
        false => Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&o.stderr).trim()
        )),
    }
}

fn tc(netns: Option<&str>, args: &[&str]) {
    let mut cmd = match netns {
        Some(ns) => {
            let mut c = Command::new("ip");
            c.args(["netns", "exec", ns, "tc"]);
            c
        }
        None => Command::new("tc"),
    };
    let o = cmd.args(args).output().expect("tc runs");
    assert!(
        o.status.success(),
        "tc {args:?}: {}",
        String::from_utf8_lossy(&o.stderr)
    );
}

impl OtherHost {
    /// The namespace, or why this machine gives none (not root: no CAP_SYS_ADMIN or
    /// CAP_NET_ADMIN).
    pub fn new() -> Result<Self, String> {
        // Interface names are at most 15 bytes; the subnet and names from the test's pid.
        let n = std::process::id() % 250 + 1;
        let name = format!("qvhost{}", std::process::id());
        let _ = Command::new("ip").args(["netns", "del", &name]).output();
        ip(&["netns", "add", &name])?;
        // From here a failure drops the host, and the namespace with it.
        let host = Self {
            name,
            delayer: None,
            loss: None,
            here: format!("qvh{n}"),
            there: format!("qvt{n}"),
            here_ip: format!("10.213.{n}.1"),
            there_ip: format!("10.213.{n}.2"),
        };
        let (ns, here, there) = (host.name.as_str(), host.here.as_str(), host.there.as_str());
        let here_cidr = format!("{}/24", host.here_ip);
        let there_cidr = format!("{}/24", host.there_ip);
        let inside = |args: &[&str]| ip(&[&["netns", "exec", ns, "ip"], args].concat());
        ip(&[
            "link", "add", here, "type", "veth", "peer", "name", there, "netns", ns,
        ])?;
        ip(&["addr", "add", &here_cidr, "dev", here])?;
        ip(&["link", "set", here, "up"])?;
        inside(&["addr", "add", &there_cidr, "dev", there])?;
        inside(&["link", "set", there, "up"])?;
        inside(&["link", "set", "lo", "up"])?;
        Ok(host)
    }

    /// The command prefix that runs a program there.
    pub fn wrap(&self) -> [&str; 4] {
        ["ip", "netns", "exec", &self.name]
    }

    /// Cuts the link both ways (every packet dropped: a queue of no packets on each end; this
    /// machine's kernel has no netem) or restores it.
    pub fn cut(&self, cut: bool) {
        for (netns, iface) in [(None, &self.here), (Some(self.name.as_str()), &self.there)] {
            match cut {
                true => tc(
                    netns,
                    &[
                        "qdisc", "replace", "dev", iface, "root", "pfifo", "limit", "0",
                    ],
                ),
                false => tc(netns, &["qdisc", "del", "dev", iface, "root"]),
            }
        }
    }

    /// `iptables ARGS` in the namespace, or why it failed.
    fn try_iptables(&self, args: &[&str]) -> Result<(), String> {
        ip(&[&["netns", "exec", &self.name, "iptables", "-w"][..], args].concat())
            .map_err(|e| format!("{e} (iptables is needed: .ci/run installs it)"))
    }

    fn iptables(&self, args: &[&str]) {
        if let Err(e) = self.try_iptables(args) {
            panic!("{e}");
        }
    }

    /// Whether this machine can delay and lose the link's packets (iptables, and netfilter's
    /// NFQUEUE and `statistic` in its kernel), or why not: a rule of each added and removed (the
    /// loss one dropping nothing).
    pub fn can_delay_and_lose(&self) -> Result<(), String> {
        for rule in [&QUEUE[..], &loss_rule("0")] {
            let rule = [&["-o", self.there.as_str()][..], rule].concat();
            self.try_iptables(&[&["-A", "OUTPUT"][..], &rule].concat())?;
            self.try_iptables(&[&["-D", "OUTPUT"][..], &rule].concat())?;
        }
        Ok(())
    }

    /// The namespace's two rules matching its link's packets both ways, with `then` appended
    /// (`-A`) or removed (`-D`).
    fn both_ways(&self, action: &str, then: &[&str]) {
        self.iptables(&[&[action, "INPUT", "-i", &self.there], then].concat());
        self.iptables(&[&[action, "OUTPUT", "-o", &self.there], then].concat());
    }

    /// Every packet of the link, both ways, held `delay` (so the round trip is twice it), or
    /// none. A packet still held when the delay ends goes then.
    pub fn delay(&mut self, delay: Option<Duration>) {
        match delay {
            Some(d) => {
                assert!(self.delayer.is_none(), "the link is delayed already");
                let mut child = Command::new("ip")
                    .args(["netns", "exec", &self.name])
                    .arg(bin_dir().join("netdelay"))
                    .args(["--queue", "0", "--delay-ms", &d.as_millis().to_string()])
                    .stdin(std::process::Stdio::piped())
                    .stdout(std::process::Stdio::piped())
                    .spawn()
                    .expect("netdelay starts (cargo build --release --workspace --bins)");
                let mut line = String::new();
                let stdout = child.stdout.take().expect("netdelay's stdout");
                std::io::BufRead::read_line(&mut std::io::BufReader::new(stdout), &mut line)
                    .expect("netdelay's first line");
                assert_eq!(line.trim(), "netdelay ready", "netdelay did not start");
                self.delayer = Some(child);
                self.both_ways("-A", &QUEUE);
            }
            None => {
                self.both_ways("-D", &QUEUE);
                if let Some(status) = self.stop_delayer() {
                    let status = status.expect("netdelay exits");
                    assert!(status.success(), "netdelay: {status}");
                }
            }
        }
    }

    /// Ends `netdelay` if it runs (its stdin closed, it lets its packets go) and reaps it.
    fn stop_delayer(&mut self) -> Option<std::io::Result<std::process::ExitStatus>> {
        let mut child = self.delayer.take()?;
        drop(child.stdin.take());
        Some(child.wait())
    }

    /// Each packet of the link, each way, dropped with probability `p`, or none.
    pub fn lose(&mut self, p: Option<f64>) {
        match (p, self.loss) {
            (Some(p), None) => self.both_ways("-A", &loss_rule(&p.to_string())),
            (None, Some(was)) => self.both_ways("-D", &loss_rule(&was.to_string())),
            (p, was) => panic!("the loss is {was:?} already, not to be made {p:?}"),
        }
        self.loss = p;
    }
}

/// The rule's end that queues a packet to `netdelay` (queue 0; let through while nothing
/// listens on it).
const QUEUE: [&str; 5] = ["-j", "NFQUEUE", "--queue-num", "0", "--queue-bypass"];

/// The rule's end that drops a packet with probability `p`.
fn loss_rule(p: &str) -> [&str; 8] {
    [
        "-m",
        "statistic",
        "--mode",
        "random",
        "--probability",
        p,
        "-j",
        "DROP",
    ]
}

impl Drop for OtherHost {
    fn drop(&mut self) {
        let _ = self.stop_delayer();
        // The veth pair goes with the namespace.
        let _ = Command::new("ip")
            .args(["netns", "del", &self.name])
            .output();
    }
}
