//! The bridge (a launch file's `bridge` block): the run's services on Zenoh, read from another
//! process with eclipse-zenoh as a ROS 2 node on rmw_zenoh reads them, and `ctl --zenoh`.

use crate::common::*;
use serde_json::Value;

/// A free TCP port of the loopback (tests run side by side: each bridge listens on its own).
fn free_port() -> u16 {
    std::net::TcpListener::bind("127.0.0.1:0")
        .and_then(|l| l.local_addr())
        .expect("a free port")
        .port()
}

/// A stand (5 s) paced at real time with a bridge on `endpoint` and the launch file's `more`
/// bridge fields.
fn bridged(name: &str, endpoint: &str, more: &str) -> TempFile {
    stack_launch(
        name,
        "stand.ron",
        "",
        &format!(r#"pace: Some(1.0), bridge: Some((listen: ["{endpoint}"], {more})),"#),
    )
}

/// The contract's ros2msg schemas by wire type, as a JSON file for the Python reader.
fn schemas() -> TempFile {
    let all: serde_json::Map<String, Value> = shm_types::spec::layouts()
        .into_iter()
        .filter(|t| t.type_name.is_some())
        .filter_map(|t| Some((t.name.to_owned(), shm_types::spec::ros2msg(t.name)?.into())))
        .collect();
    temp_file("schemas.json", &Value::Object(all).to_string())
}

/// A liveliness token split as rmw_zenoh writes it (docs/design.md, "Graph Cache"):
/// `@ros2_lv/<domain>/<zid>/<node id>/<entity id>/<kind>/<enclave>/<namespace>/<node>` and,
/// for a publisher, `/<topic>/<type>/<type hash>/<qos>`, every name's `/` as `%`.
fn parse_token(token: &str) -> Result<Vec<&str>, String> {
    let p: Vec<&str> = token.split('/').collect();
    let why = |w: &str| Err(format!("{token}: {w}"));
    if p[0] != "@ros2_lv" {
        return why("not in @ros2_lv");
    }
    if p[1].parse::<u32>().is_err() {
        return why("the domain id is no number");
    }
    if p[2].is_empty() || !p[2].chars().all(|c| c.is_ascii_hexdigit()) || p[2].len() > 32 {
        return why("the session id is not a Zenoh id (hex, ≤ 32)");
    }
    if p[3].parse::<u32>().is_err() || p[4].parse::<u32>().is_err() {
        return why("node and entity ids are numbers");
    }
    match (p[5], p.len()) {
        ("NN", 9) => {}
        ("MP", 13) => {
            if !p[9].starts_with('%') || p[9].contains('/') {
                return why("the topic is mangled (`/` as `%`)");
            }
            if !(p[10].starts_with("qv_msgs::msg::dds_::") && p[10].ends_with('_')) {
                return why("the type is DDS-style (`pkg::msg::dds_::Type_`)");
            }
            let hash = p[11].strip_prefix("RIHS01_").unwrap_or("");
            if hash.len() != 64 || !hash.chars().all(|c| c.is_ascii_hexdigit()) {
                return why("the type hash is RIHS01_ and 64 hex digits");
            }
            if p[12].split(':').count() != 6 {
                return why("the QoS has its six fields");
            }
        }
        _ => return why("neither a node (NN, 9 parts) nor a publisher (MP, 13 parts)"),
    }
    if p[6] != "%" || p[7] != "%" {
        return why("enclave and namespace are empty (`%`)");
    }
    Ok(p)
}

/// A run of `launch` to its end with the remote planner `start` starts for its domain; the
/// run and the counts the remote printed once the run's proxy was gone.
fn run_with_remote(
    launch: &TempFile,
    label: &str,
    start: impl FnOnce(&str) -> RemotePlanner,
) -> (Run, Value) {
    let (mut cmd, domain, out) = run_command(launch.to_str().expect("utf-8"), label);
    let remote = start(&domain);
    let output = cmd.output().expect("supervisor runs");
    let run = Run {
        domain,
        out,
        output,
    };
    (run, remote.finish())
}

#[test]
fn a_python_zenoh_reader_gets_every_stream_through_the_bridge_as_the_summary_counts_it() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    // The stack starts once the reader subscribes: it sees the first tick.
    // The ground truth thinned to 50 Hz of sim time, the rest at their full rate.
    let launch = bridged(
        "zenoh_read",
        &endpoint,
        r#"wait_for_subscriber_s: Some(60.0), rates_hz: {"/sim/ground_truth": 50.0},"#,
    );
    let schemas = schemas();
    let mut bg = Background::start(launch.to_str().expect("utf-8"), "zread");
    let reader = std::process::Command::new(python())
        .args([
            &fixture("zenoh_subscriber.py"),
            &endpoint,
            schemas.to_str().expect("utf-8"),
            "120",
        ])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .expect("python runs");
    // A reader behind at the run's end (stopped 1.5 s across it): it still gets every message
    // and the end, which the bridge closing its session would lose (seen: the end and the
    // last status samples).
    bg.wait_for_sim_time(4.0);
    let signal = |sig| {
        // SAFETY: kill(2) on this test's own child.
        assert_eq!(unsafe { libc::kill(reader.id() as libc::pid_t, sig) }, 0);
    };
    signal(libc::SIGSTOP);
    std::thread::sleep(std::time::Duration::from_millis(1500));
    signal(libc::SIGCONT);
    let out = reader.wait_with_output().expect("the reader exits");
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let report: Value = serde_json::from_slice(&out.stdout).expect("a JSON report");
    let run = bg.finish();
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert!(
        report["ended"].as_bool().unwrap(),
        "the bridge's end never came: {report}\nbridge.json: {:?}\nbridge.stderr: {}\n{}",
        std::fs::read_to_string(run.out.join("bridge.json")),
        std::fs::read_to_string(run.out.join("bridge.stderr")).unwrap_or_default(),
        run.stderr()
    );
    assert_eq!(report["decode_failures"], Value::Array(vec![]), "{report}");
    assert_eq!(
        report["attachment_errors"],
        Value::Array(vec![]),
        "{report}"
    );
    // Every message the run recorded of a contract service reached the remote reader, from
    // the first tick; the 1 kHz streams among them.
    let counts = report["counts"].as_object().expect("counts");
    for topic in [
        "/sim/sensors",
        "/estimator/estimate",
        "/vmc/command",
        "/planner/plan",
        "/sim/terrain_patch",
        "/status",
    ] {
        let recorded = s.mcap.messages[topic];
        assert_eq!(counts[topic].as_u64(), Some(recorded), "{topic}: {report}");
        assert_eq!(
            report["bridge_sent"][topic].as_u64(),
            Some(recorded),
            "{topic}"
        );
        if topic != "/status" && topic != "/sim/terrain_patch" && topic != "/planner/plan" {
            assert_eq!(recorded, s.ticks + 1, "{topic}: one a tick");
        }
        assert_eq!(report["first_tick"][topic], 0, "{topic}");
    }
    // The thinned one: every 20th tick's (5 s of sim time at 50 Hz, both ends).
    let truth = counts["/sim/ground_truth"]
        .as_u64()
        .expect("the truth's count");
    assert!(
        (250..=252).contains(&truth),
        "{truth} truth samples at 50 Hz"
    );
    assert_eq!(
        report["bridge_sent"]["/sim/ground_truth"].as_u64(),
        Some(truth)
    );
    // The node and a publisher per topic, in rmw_zenoh's format; each publisher's type and
    // hash are those of its topic's key.
    let tokens: Vec<&str> = report["tokens"]
        .as_array()
        .expect("tokens")
        .iter()
        .filter_map(Value::as_str)
        .collect();
    let parsed: Vec<Vec<&str>> = tokens
        .iter()
        .map(|t| parse_token(t).unwrap_or_else(|e| panic!("{e}")))
        .collect();
    assert_eq!(
        parsed.iter().filter(|p| p[5] == "NN").count(),
        1,
        "{tokens:?}"
    );
    for (topic, key) in report["keys"].as_object().expect("keys") {
        let key = key.as_str().expect("a key");
        let k: Vec<&str> = key.split('/').collect();
        assert_eq!(k[0], "0", "{key}: ROS domain 0");
        assert_eq!(format!("/{}", k[1..k.len() - 2].join("/")), *topic, "{key}");
        let token = parsed
            .iter()
            .find(|p| p[5] == "MP" && p[9] == topic.replace('/', "%"))
            .unwrap_or_else(|| panic!("no publisher token for {topic}: {tokens:?}"));
        assert_eq!(
            (token[10], token[11]),
            (k[k.len() - 2], k[k.len() - 1]),
            "{topic}"
        );
    }
    // Shared memory to the remote reader, a stand paced at real time (figures for the note).
    eprintln!("zenoh latency: {}", report["latency"]);
    let bridged: Value = serde_json::from_str(
        &std::fs::read_to_string(run.out.join("bridge.json")).expect("bridge.json"),
    )
    .expect("JSON");
    for (topic, c) in bridged.as_object().expect("per topic") {
        assert_eq!(c["gaps"], 0, "{topic}: {c}");
        assert_eq!(c["rejected"], 0, "{topic}: {c}");
    }
    assert_clean(&run);
}

#[test]
fn ctl_over_zenoh_answers_status_list_echo_and_hz_and_refuses_a_stop_the_launch_file_does_not_allow()
 {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let launch = bridged("zenoh_ctl", &endpoint, "");
    let mut bg = Background::start(launch.to_str().expect("utf-8"), "zctl");
    bg.wait_for_sim_time(1.0);
    let remote = |args: &[&str]| ctl_output(&[&["--zenoh", endpoint.as_str()], args].concat());
    let (code, out, err) = remote(&["status"]);
    assert_eq!(code, Some(0), "{out}{err}");
    let status: Value = serde_json::from_str(&out).expect("the status as JSON");
    assert_eq!(status["domain"], bg.domain.as_str(), "{status}");
    assert!(status["sim_time_s"].as_f64().unwrap() >= 1.0, "{status}");
    // The runs behind the endpoint, and a service's samples and rate, as `ctl list`, `echo` and
    // `hz` print them on the run's host.
    let (code, out, err) = remote(&["list"]);
    assert_eq!(code, Some(0), "{err}");
    let row = out.lines().nth(1).unwrap_or("");
    assert!(
        row.starts_with(bg.domain.as_str()) && row.contains("lockstep"),
        "{out}"
    );
    let (code, out, err) = remote(&["echo", "/estimator/estimate", "--count", "2"]);
    assert_eq!(code, Some(0), "{err}");
    let echoed: Vec<Value> = out
        .lines()
        .map(|l| serde_json::from_str(l).expect("a JSON line"))
        .collect();
    assert_eq!(echoed.len(), 2, "{out}");
    let tick = |v: &Value| v["header"]["tick"].as_u64().expect("a tick");
    assert!(tick(&echoed[1]) > tick(&echoed[0]), "{out}");
    assert_eq!(
        echoed[0]["header"]["producer"]["kind"],
        shm_types::ProducerKind::Estimator as u32,
        "the estimator's: {out}"
    );
    let (code, out, err) = remote(&["hz", "sim/sensors", "--window", "0.5", "--count", "1"]);
    assert_eq!(code, Some(0), "{err}");
    assert!(
        out.starts_with("sim/sensors: ") && out.contains(" Hz over "),
        "{out}"
    );
    // No remote writes unless the launch file allows them.
    let (code, _, err) = remote(&["stop"]);
    assert_eq!(code, Some(1), "{err}");
    assert!(err.contains("bridge.remote_writes"), "{err}");
    let (ok, text) = bg.ctl(&["status"]);
    assert!(ok, "{text}");
    // An endpoint where no bridge listens: said, exit code 2.
    let nobody = format!("tcp/127.0.0.1:{}", free_port());
    let o = std::process::Command::new(supervisor())
        .args(["ctl", "--zenoh", &nobody, "status"])
        .output()
        .expect("supervisor ctl runs");
    assert_eq!(o.status.code(), Some(2));
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    assert_eq!(run.summary().outcome, Outcome::Stopped, "{}", run.stderr());
    assert_clean(&run);
}

#[test]
fn a_remote_drive_through_the_bridge_changes_the_trots_speed_where_the_launch_file_allows_it() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let launch = stack_launch(
        "zenoh_drive",
        "trot_forward_0_3.ron",
        "",
        &format!(
            r#"operator: Some(Resume), bridge: Some((listen: ["{endpoint}"], remote_writes: true)),"#
        ),
    );
    // Paced, so the test can drive it while it goes on (the trace does not depend on it).
    let mut bg =
        Background::start_with(launch.to_str().expect("utf-8"), "zdrive", &["--pace", "3"]);
    bg.wait_for_sim_time(4.0);
    let (code, answer, err) = ctl_output(&[
        "--zenoh",
        &endpoint,
        "drive",
        "--forward",
        "0.6",
        "--for",
        "6",
    ]);
    assert_eq!(code, Some(0), "{answer}{err}");
    let from_s = driven_from_s(&answer);
    let run = bg.finish();
    assert_eq!(run.output.status.code(), Some(0), "{}", run.stderr());
    assert!(
        from_s < 12.0,
        "the drive came late for the test: {from_s} s"
    );
    let driven = mean_forward_mps(&run, from_s + 2.5, from_s + 6.0);
    println!("remote drive: {driven:.3} m/s for 0.6 from {from_s} s");
    assert!(
        (driven - 0.6).abs() <= 0.06,
        "driven at 0.6 m/s from {from_s} s: {driven} m/s"
    );
    assert_clean(&run);
}

#[test]
fn a_remote_planner_through_the_bridge_leaves_the_lockstep_trace_as_the_local_planners() {
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let (launch, _proxy) = remote_planned(
        "remote_lockstep",
        "Lockstep",
        "trot_forward_0_3.ron",
        &endpoint,
        &[&endpoint],
        "",
        "",
    );
    let (run, counts) = run_with_remote(&launch, "zremote", |domain| {
        RemotePlanner::start(&[], &endpoint, domain, "lockstep", "trot_forward_0_3.ron")
    });
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    // Every plan was the remote's: one step a due estimate, every one answered and taken.
    assert_eq!(
        counts["steps"].as_u64(),
        Some(s.mcap.messages["/planner/plan"]),
        "{counts}"
    );
    assert_eq!(counts["rejected"], 0, "{counts}");
    assert_eq!(s.rejected_samples, 0);
    // The sim waited for the network, the trace did not change.
    let local = shared_run("configs/launch/trot_forward_0_3.ron");
    assert!(
        run.truth() == local.truth(),
        "the remote planner's truth.csv differs from the local planner's"
    );
    assert_clean(&run);
}

#[test]
fn a_hot_swap_to_a_remote_planner_gives_the_trace_of_the_same_swap_to_a_local_one() {
    // hot_swap.ron's swap at 10 s to planner_slow.ron, the new planner a remote one.
    let endpoint = format!("tcp/127.0.0.1:{}", free_port());
    let proxy = proxy_config("remote_swap", &endpoint, "planner_slow.ron");
    let launch = launch_file(
        "remote_swap",
        "Lockstep",
        "trot_30s.ron",
        "",
        "",
        &format!(
            r#"ready_timeout_s: 60.0, bridge: Some((listen: ["{endpoint}"])),
            swaps: [(at_s: 10.0, process: "planner", command: Some("planner_proxy"), config: "{}")],"#,
            proxy.display()
        ),
    );
    // The swap's new planner is the stage's instance 1.
    let (run, counts) = run_with_remote(&launch, "zswap", |domain| {
        RemotePlanner::start_with(
            &[],
            &endpoint,
            domain,
            "lockstep",
            "trot_30s.ron",
            "planner_slow.ron",
            &["--instance", "1"],
        )
    });
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    assert_eq!(s.supervisor.swaps.len(), 1, "{:?}", s.supervisor.swaps);
    assert_eq!(s.supervisor.swaps[0].outcome, SwapOutcome::Completed);
    assert!(counts["steps"].as_u64().expect("steps") > 0, "{counts}");
    assert_eq!(counts["rejected"], 0, "{counts}");
    let local = run_as_it_stands("configs/launch/hot_swap.ron", "zswaplocal");
    assert!(
        run.truth() == local.truth(),
        "the swap to a remote planner's truth.csv differs from the swap to a local one's"
    );
    assert_clean(&run);
}

/// A certificate authority and the bridge's certificate it signed (for `127.0.0.1` and
/// `localhost`), made with openssl in a folder of the test's own: `ca.crt`, `server.key` and
/// `server.crt` beside the returned file.
fn certificates() -> TempFile {
    let ext = temp_file("ext.cnf", "subjectAltName=IP:127.0.0.1,DNS:localhost\n");
    let dir = ext.parent().expect("the folder").to_owned();
    let openssl = |args: &[&str]| {
        let o = std::process::Command::new("openssl")
            .current_dir(&dir)
            .args(args)
            .output()
            .expect("openssl runs (.ci/run installs it)");
        assert!(
            o.status.success(),
            "openssl {args:?}: {}",
            String::from_utf8_lossy(&o.stderr)
        );
    };
    fn new_key<'a>(key: &'a str, subject: &'a str) -> [&'a str; 7] {
        [
            "-newkey", "rsa:2048", "-nodes", "-keyout", key, "-subj", subject,
        ]
    }
    let ca = new_key("ca.key", "/CN=qv-test-ca");
    openssl(
        &[
            &["req", "-x509", "-days", "1"][..],
            &ca,
            &["-out", "ca.crt"],
        ]
        .concat(),
    );
    // A request: its days are the signature's.
    let server = new_key("server.key", "/CN=localhost");
    openssl(&[&["req"][..], &server, &["-out", "server.csr"]].concat());
    openssl(&[
        "x509",
        "-req",
        "-in",
        "server.csr",
        "-CA",
        "ca.crt",
        "-CAkey",
        "ca.key",
        "-CAcreateserial",
        "-out",
        "server.crt",
        "-days",
        "1",
        "-extfile",
        "ext.cnf",
    ]);
    ext
}

#[test]
fn a_bridge_behind_tls_and_a_password_answers_only_a_client_that_has_both() {
    let certs = certificates();
    let dir = certs.parent().expect("the folder");
    let path = |f: &str| dir.join(f).display().to_string();
    std::fs::write(dir.join("users.txt"), "operator:s3cret\n").expect("the users");
    let json5 = |name: &str, text: String| {
        std::fs::write(dir.join(name), text).expect("a Zenoh config");
        dir.join(name)
    };
    // The bridge: TLS with its certificate, and a user and password from its dictionary.
    let server = json5(
        "server.json5",
        format!(
            r#"{{ transport: {{ link: {{ tls: {{ listen_private_key: "{}", listen_certificate: "{}" }} }},
               auth: {{ usrpwd: {{ dictionary_file: "{}" }} }} }} }}"#,
            path("server.key"),
            path("server.crt"),
            path("users.txt")
        ),
    );
    let client = |name: &str, tls: bool, password: Option<&str>| {
        let tls = match tls {
            true => format!(
                r#"link: {{ tls: {{ root_ca_certificate: "{}" }} }},"#,
                path("ca.crt")
            ),
            false => String::new(),
        };
        let auth = password.map_or(String::new(), |p| {
            format!(r#"auth: {{ usrpwd: {{ user: "operator", password: "{p}" }} }},"#)
        });
        json5(name, format!("{{ transport: {{ {tls} {auth} }} }}"))
    };
    let port = free_port();
    let endpoint = format!("tls/127.0.0.1:{port}");
    let launch = stack_launch(
        "zenoh_tls",
        "stand.ron",
        "",
        &format!(
            r#"pace: Some(1.0), bridge: Some((listen: ["{endpoint}"], zenoh_config: Some("{}"))),"#,
            server.display()
        ),
    );
    let mut bg = Background::start(launch.to_str().expect("utf-8"), "ztls");
    bg.wait_for_sim_time(1.0);
    let status = |endpoint: &str, config: Option<&std::path::Path>| {
        let mut args = vec!["--zenoh", endpoint, "--timeout-s", "3"];
        let config = config.map(|c| c.to_str().expect("utf-8").to_owned());
        if let Some(c) = &config {
            args.extend(["--zenoh-config", c.as_str()]);
        }
        args.push("status");
        ctl_output(&args)
    };
    // Both: answered.
    let (code, out, err) = status(&endpoint, Some(&client("good.json5", true, Some("s3cret"))));
    assert_eq!(code, Some(0), "{err}");
    let answer: Value = serde_json::from_str(&out).expect("the status as JSON");
    assert_eq!(answer["domain"], bg.domain.as_str(), "{answer}");
    // A wrong password, none, a certificate it cannot check, no TLS: no session (exit code 2).
    for (what, config) in [
        (
            "a wrong password",
            Some(client("wrong.json5", true, Some("guess"))),
        ),
        ("no password", Some(client("nopw.json5", true, None))),
        (
            "no CA to check the bridge by",
            Some(client("noca.json5", false, Some("s3cret"))),
        ),
    ] {
        let (code, out, err) = status(&endpoint, config.as_deref());
        assert_eq!(code, Some(2), "{what}: {out}{err}");
    }
    let plain = format!("tcp/127.0.0.1:{port}");
    let (code, out, err) = status(&plain, Some(&client("plain.json5", false, Some("s3cret"))));
    assert_eq!(code, Some(2), "plain TCP: {out}{err}");
    let (ok, text) = bg.ctl(&["stop"]);
    assert!(ok, "{text}");
    let run = bg.finish();
    assert_eq!(run.summary().outcome, Outcome::Stopped, "{}", run.stderr());
    assert_clean(&run);
}
