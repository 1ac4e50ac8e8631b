//! Watching a run in the tools people use: a live Foxglove WebSocket client during a run, and
//! the record read back by an independent MCAP reader. Both clients are Python programs
//! written from the protocols' specs (`tests/fixtures/foxglove_client.py`, `read_mcap.py`) on
//! the `websockets`, `mcap`, `mcap-ros2-support` and `protobuf` packages (`.ci/run` installs
//! them), not on this project's code but for the contract's ctypes structs.

use std::io::{BufRead, BufReader};
use std::process::Stdio;

use crate::common::*;
use serde_json::Value;

/// The contract's channels of a record: (topic, schema).
const CONTRACT: [(&str, &str); 9] = [
    ("/sim/sensors", "qv_msgs/msg/SensorSample"),
    ("/sim/ground_truth", "qv_msgs/msg/GroundTruth"),
    ("/sim/terrain_patch", "qv_msgs/msg/TerrainPatch"),
    ("/estimator/estimate", "qv_msgs/msg/StateEstimate"),
    ("/planner/plan", "qv_msgs/msg/PlanSample"),
    ("/vmc/command", "qv_msgs/msg/JointCommand"),
    ("/status", "qv_msgs/msg/ProcessStatus"),
    ("/supervisor/control", "qv_msgs/msg/Control"),
    ("/events", "foxglove.Log"),
];

/// The link frames of the robot's tree, as the URDF names them.
fn link_frames() -> Vec<String> {
    let mut frames = vec!["trunk".to_owned()];
    for leg in ["RF", "LF", "RH", "LH"] {
        for link in ["hip", "thigh", "calf", "foot"] {
            frames.push(format!("{leg}_{link}"));
        }
    }
    frames.sort();
    frames
}

#[test]
fn a_recorded_run_reads_back_in_an_independent_mcap_reader_sample_for_sample() {
    let run = shared_run("configs/launch/trot_forward_0_3.ron");
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    // The run ends by saying how it went and where to look.
    let said = String::from_utf8_lossy(&run.output.stdout);
    for words in [
        "completed",
        "stayed up",
        "walked",
        "command 0.300",
        // Each command stretch, asked against done; a run without deadlines says so.
        "scenario: trot 0.30 m/s fwd",
        "no deadlines set",
    ] {
        assert!(said.contains(words), "`{words}` not in:\n{said}");
    }
    for file in ["replay.html", "run.mcap", "summary.json"] {
        assert!(
            said.contains(&run.out.join(file).display().to_string()),
            "{said}"
        );
    }
    let report = python_json(&[
        &fixture("read_mcap.py"),
        &run.out.join("run.mcap").display().to_string(),
    ]);
    let channels = &report["channels"];
    for (topic, schema) in CONTRACT {
        let c = &channels[topic];
        assert_eq!(c["schema_name"], schema, "{topic}: {c}");
        let (schema_encoding, encoding) = if schema.starts_with("qv_msgs/") {
            ("ros2msg", "cdr")
        } else {
            ("protobuf", "protobuf")
        };
        assert_eq!(c["schema_encoding"], schema_encoding, "{topic}");
        assert_eq!(c["message_encoding"], encoding, "{topic}");
        assert_eq!(c["count"], s.mcap.messages[topic], "{topic}");
    }
    for (topic, schema) in [
        ("/tf", "foxglove.FrameTransforms"),
        ("/viz/scene", "foxglove.SceneUpdate"),
        ("/viz/terrain", "foxglove.SceneUpdate"),
    ] {
        assert_eq!(channels[topic]["schema_name"], schema, "{topic}");
        assert_eq!(channels[topic]["message_encoding"], "protobuf", "{topic}");
    }
    // Every tick's ground truth, the last one decoded by mcap_ros2 from the ros2msg schema,
    // bit for bit the last row of truth.csv.
    assert_eq!(channels["/sim/ground_truth"]["count"], s.ticks + 1);
    let last = &report["last"]["/sim/ground_truth"];
    assert_eq!(last["tick"], s.ticks);
    let truth = String::from_utf8(run.truth()).expect("UTF-8");
    let row: Vec<&str> = truth.lines().last().expect("a row").split(',').collect();
    let position: Vec<f64> = row[2..5]
        .iter()
        .map(|v| v.parse().expect("a number"))
        .collect();
    let decoded: Vec<f64> = last["position_bits"]
        .as_array()
        .expect("a position")
        .iter()
        .map(|v| f64::from_bits(v.as_u64().expect("the bits of a double")))
        .collect();
    assert_eq!(decoded, position);
    // The frame tree names every link, and the robot walked in it.
    let tf = &report["last"]["/tf"];
    let mut frames: Vec<String> = tf["frames"]
        .as_array()
        .expect("frames")
        .iter()
        .map(|f| f.as_str().expect("a name").to_owned())
        .collect();
    frames.sort();
    assert_eq!(frames, link_frames());
    let x = tf["trunk_m"][0].as_f64().expect("x");
    assert!(
        (x - position[0]).abs() < 0.05,
        "trunk frame at {x}, truth {}",
        position[0]
    );
    let scene = report["last"]["/viz/scene"]["entities"].to_string();
    for id in [
        "trunk",
        "LF_thigh",
        "foot_forces",
        "footholds",
        "commanded_path",
    ] {
        assert!(scene.contains(id), "{id} not in the scene: {scene}");
    }
    // The run's last event, as a foxglove.Log.
    let event = &report["last"]["/events"];
    assert!(
        event["message"]
            .as_str()
            .is_some_and(|m| m.contains("run_ended")),
        "{event}"
    );
    assert_clean(&run);
}

/// A run served live on a port of the kernel's choosing (tests run in parallel): the
/// supervisor says which; the rest of its stderr is drained so it never blocks on a full pipe.
struct LiveRun {
    supervisor: std::process::Child,
    url: String,
    drain: std::thread::JoinHandle<Vec<String>>,
    domain: String,
    out: std::path::PathBuf,
}

impl LiveRun {
    fn start(launch: &str, label: &str, args: &[&str]) -> Self {
        let (mut cmd, domain, out) = run_command(launch, label);
        let mut supervisor = cmd
            .args(["--foxglove", "127.0.0.1:0", "--foxglove-wait"])
            .args(args)
            .env("RUST_LOG", "info")
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .expect("supervisor starts");
        let stderr = supervisor.stderr.take().expect("stderr");
        let mut lines = BufReader::new(stderr).lines();
        let url = lines
            .by_ref()
            .map_while(Result::ok)
            .find_map(|l| {
                l.split_once("live view on ")
                    .and_then(|(_, rest)| rest.split_whitespace().next().map(str::to_owned))
            })
            .expect("the supervisor names the live view's address");
        let drain = std::thread::spawn(move || lines.map_while(Result::ok).collect::<Vec<_>>());
        Self {
            supervisor,
            url,
            drain,
            domain,
            out,
        }
    }

    /// Waits for the run's end; it must have succeeded.
    fn finish(mut self) -> Run {
        let status = self.supervisor.wait().expect("the supervisor ends");
        let log = self.drain.join().expect("stderr").join("\n");
        assert!(status.success(), "{log}");
        Run {
            domain: self.domain,
            out: self.out,
            output: std::process::Output {
                status,
                stdout: Vec::new(),
                stderr: log.into_bytes(),
            },
        }
    }
}

#[test]
fn a_live_foxglove_client_sees_the_estimate_the_frames_and_the_scene_as_the_robot_walks() {
    let live = LiveRun::start("configs/launch/trot_forward_0_3.ron", "live", &[]);
    let url = live.url.clone();
    // 90 frames at 30 Hz: 3 s of the run, the trot under way. Three clients at once, one per
    // offer: the SDK's name, the classic clients' name alone (refused with HTTP 400 by the SDK
    // on its own), and both.
    let want = 90;
    let offers = [
        "foxglove.sdk.v1",
        "foxglove.websocket.v1",
        "foxglove.websocket.v1,foxglove.sdk.v1",
    ];
    let clients: Vec<_> = offers
        .iter()
        .enumerate()
        .map(|(i, offer)| {
            let url = url.clone();
            // The first client takes every channel besides (counted, not decoded): at real
            // time it loses nothing.
            let mut offer_args = vec!["--offer", *offer];
            if i == 0 {
                offer_args.insert(0, "--every");
            }
            std::thread::spawn(move || {
                let fixture = fixture("foxglove_client.py");
                let want = want.to_string();
                let mut args = vec![fixture.as_str()];
                args.extend(offer_args);
                args.extend([
                    url.as_str(),
                    &want,
                    "/estimator/estimate",
                    "/viz/scene",
                    "/tf",
                ]);
                python_json(&args)
            })
        })
        .collect();
    let reports: Vec<Value> = clients
        .into_iter()
        .map(|c| c.join().expect("a client's report"))
        .collect();
    let run = live.finish();
    for (report, offer) in reports.iter().zip(offers) {
        // The classic name is answered with the classic name; an offer with the SDK's gets it.
        let chosen = if offer.contains("foxglove.sdk.v1") {
            "foxglove.sdk.v1"
        } else {
            "foxglove.websocket.v1"
        };
        assert_eq!(report["_subprotocol"], chosen, "offer {offer}");
        for (topic, schema) in [
            ("/estimator/estimate", "qv_msgs/msg/StateEstimate"),
            ("/viz/scene", "foxglove.SceneUpdate"),
            ("/tf", "foxglove.FrameTransforms"),
        ] {
            let r = &report[topic];
            assert_eq!(r["schema_name"], schema, "{topic}: {r}");
            assert!(r["count"].as_u64() >= Some(want), "{topic}: {r}");
            // Received in the order of the run's time.
            assert!(
                r["last"]["log_time_ns"].as_u64() > r["first"]["log_time_ns"].as_u64(),
                "{topic}: {r}"
            );
        }
        let estimate = &report["/estimator/estimate"];
        assert!(estimate["last"]["tick"].as_u64() > estimate["first"]["tick"].as_u64());
        // The trunk frame moved forward: the robot trots in what the client saw.
        let tf = &report["/tf"];
        let x = |m: &Value| m["trunk_m"][0].as_f64().expect("the trunk frame's x");
        let (first, last) = (x(&tf["first"]), x(&tf["last"]));
        assert!(last > first + 0.01, "trunk frame from {first} to {last} m");
        let advertised = report["_advertised"].to_string();
        for (topic, _) in CONTRACT {
            assert!(
                advertised.contains(topic),
                "{topic} not advertised: {advertised}"
            );
        }
    }
    let summary = run.summary();
    assert!(!summary.fell);
    // Nothing lost at real time, and said so: every client's messages were sent.
    let live = summary.foxglove.as_ref().expect("summary.json's foxglove");
    assert_eq!(live.clients, 3, "{live:?}");
    assert_eq!(live.dropped, 0, "{live:?}");
    let every = &reports[0]["_counts"];
    for (topic, _) in &CONTRACT[..7] {
        let got = every[topic].as_u64().unwrap_or(0);
        assert!(got > 0, "{topic}: {every}");
        assert!(live.topics[*topic].sent >= got, "{topic}: {live:?}");
    }
    assert_clean(&run);
}

/// An unpaced lockstep run sends faster than a client that reads nothing for 3 s can take:
/// the front drops the oldest messages beyond its buffer, counts them per topic in
/// summary.json, says so in a `warning` event and to the client in a `status` message; the
/// record keeps every sample.
#[test]
fn a_slow_live_client_of_an_unpaced_run_is_told_of_its_losses_and_they_are_counted() {
    // A buffer of 0.25 MB (the default is 8): the 3 s the client stalls take it over at any
    // speed of the machine (a flat trot sends 2.6 MB of every channel per second of sim time).
    let launch = stack_launch(
        "trot_slow_client",
        "trot_forward_0_3.ron",
        "",
        "visualization: (live_buffer_mb: 0.25),",
    );
    let launch = launch.display().to_string();
    let live = LiveRun::start(&launch, "liveslow", &["--pace", "max"]);
    let report = python_json(&[
        &fixture("foxglove_client.py"),
        "--every",
        "--stall",
        "3",
        &live.url,
        "0",
        "/tf",
    ]);
    let run = live.finish();
    let summary = run.summary();
    let live = summary.foxglove.as_ref().expect("summary.json's foxglove");
    eprintln!("slow client: sent {}, dropped {}", live.sent, live.dropped);
    assert_eq!(live.clients, 1, "{live:?}");
    assert!(live.dropped > 0, "{live:?}");
    let sensors = live.topics["/sim/sensors"];
    assert!(sensors.dropped > 0, "{live:?}");
    // What the client counted is what the front says it sent.
    assert_eq!(
        report["_counts"]["/sim/sensors"].as_u64(),
        Some(sensors.sent),
        "{live:?}"
    );
    // Said to the client, as a warning of the protocol, and in the run's events.
    let notices = report["_status"].as_array().expect("status messages");
    assert!(
        notices.iter().any(|n| n["level"] == 1
            && n["message"]
                .as_str()
                .is_some_and(|m| m.contains("/sim/sensors"))),
        "{notices:?}"
    );
    assert!(run.events().iter().any(|e| matches!(
        &e.event,
        results::Event::Warning { message } if message.contains("reads slower")
    )));
    // The record lost nothing.
    assert!(
        summary.mcap.lost.values().all(|&n| n == 0),
        "{:?}",
        summary.mcap.lost
    );
    // Ticks 0 to the last, each one sensor sample.
    assert_eq!(summary.mcap.messages["/sim/sensors"], summary.ticks + 1);
    assert_clean(&run);
}

#[test]
fn a_long_run_may_keep_every_tenth_tick_and_no_truth_csv_with_the_same_figures() {
    // Every sample (the default) against `record: (every_ticks: 10, truth_csv: false)`: the
    // figures come from the samples, not from what the folder keeps.
    let full = shared_run("configs/launch/trot_forward_0_3.ron");
    let launch = stack_launch(
        "trot_lean_record",
        "trot_forward_0_3.ron",
        "",
        "record: (every_ticks: 10, truth_csv: false),",
    );
    let lean = run_launch(&launch.display().to_string(), "reclean", &[]);
    assert!(lean.output.status.success(), "{}", lean.stderr());
    let (a, b) = (full.summary(), lean.summary());
    assert!(!lean.out.join("truth.csv").exists());
    assert_eq!(b.mcap.every_ticks, 10);
    assert_eq!(b.mcap.messages["/sim/ground_truth"], b.ticks / 10 + 1);
    assert_eq!(a.mcap.messages["/vmc/command"], a.ticks + 1);
    assert_eq!(b.mcap.messages["/vmc/command"], b.ticks / 10 + 1);
    assert_eq!(b.mcap.lost["/sim/ground_truth"], 0, "{:?}", b.mcap);
    // Plans, status and control are all kept.
    assert_eq!(
        b.mcap.messages["/planner/plan"],
        a.mcap.messages["/planner/plan"]
    );
    assert_eq!(
        locomotion(&b).velocity.mean_forward_mps,
        locomotion(&a).velocity.mean_forward_mps
    );
    assert_eq!(b.fell, a.fell);
    // The lean record is within a quarter of a megabyte per second of run.
    let bytes = std::fs::metadata(lean.out.join("run.mcap"))
        .expect("run.mcap")
        .len();
    let per_s = bytes as f64 / b.sim_time_s;
    assert!(per_s <= 0.25e6, "{per_s} B/s");
    assert_clean(&full);
    assert_clean(&lean);
}

#[test]
fn foxglove_teleop_on_cmd_vel_drives_the_trot_and_runs_out_with_its_deadman() {
    // A launch that takes operator commands, paced so a client can drive it as it goes (the
    // commands are recorded: the trace is a function of them).
    let launch = stack_launch(
        "teleop",
        "trot_forward_0_3.ron",
        "",
        "operator: Some(Resume),",
    );
    let launch = launch.display().to_string();
    let live = LiveRun::start(&launch, "liveteleop", &["--pace", "2"]);
    // The Teleop panel's Twist at 0.6 m/s, ten a second for 3 s of wall time from 4 s of sim.
    let report = python_json(&[&fixture("foxglove_teleop.py"), &live.url, "4", "3", "0.6"]);
    let run = live.finish();
    let caps = report["capabilities"].as_array().expect("capabilities");
    assert!(caps.iter().any(|c| c == "clientPublish"), "{report}");
    assert!(report["sent"].as_u64().is_some_and(|n| n >= 20), "{report}");
    let driven: Vec<_> = run
        .events()
        .into_iter()
        .filter_map(|e| match e.event {
            results::Event::OperatorCommand {
                at_tick,
                forward_mps,
                valid_for_s,
                ..
            } => Some((at_tick, forward_mps, valid_for_s)),
            _ => None,
        })
        .collect();
    // One command (its repeats keep the deadman alive and are no events), held 0.5 s each.
    assert_eq!(driven.len(), 1, "{driven:?}");
    let (at_tick, forward, valid_for_s) = driven[0];
    assert_eq!((forward, valid_for_s), (0.6, 0.5));
    let from_s = at_tick as f64 * 0.001;
    let last_s = report["last_sim_s"].as_f64().expect("last_sim_s");
    assert!(
        last_s - from_s > 3.0,
        "driven {from_s}–{last_s} s: too short to measure"
    );
    let speed = mean_forward_mps(&run, from_s + 2.0, last_s);
    assert!(
        (speed - 0.6).abs() <= 0.06,
        "driven at 0.6 from {from_s} s: {speed} m/s"
    );
    // Released: the deadman runs out and the scenario's 0.3 resumes.
    let after = mean_forward_mps(&run, last_s + 4.0, 22.0);
    assert!((after - 0.3).abs() <= 0.03, "after the teleop: {after} m/s");
    println!("foxglove teleop: {speed:.3} m/s for 0.6 from {from_s:.3} s, then {after:.3} for 0.3");
    assert_clean(&run);
}

/// Node.js for the test in Foxglove's own client libraries (`.ci/run` installs it and them).
fn node() -> std::path::PathBuf {
    let node = std::path::PathBuf::from("/usr/bin/node");
    let modules = root().join("tests/fixtures/node/node_modules/@foxglove/ws-protocol");
    assert!(
        node.is_file() && modules.is_dir(),
        "this test needs Node.js at {} and the packages of tests/fixtures/node (`.ci/run` \
         installs Debian's nodejs and runs `npm ci` there)",
        node.display()
    );
    node
}

#[test]
fn foxgloves_own_client_on_each_subprotocol_decodes_every_channel_and_loses_nothing() {
    let live = LiveRun::start("configs/launch/stand.ron", "livenode", &[]);
    let out = std::process::Command::new(node())
        .arg(root().join("tests/fixtures/node/foxglove_client.cjs"))
        .arg(&live.url)
        .args(["foxglove.websocket.v1", "foxglove.sdk.v1"])
        .output()
        .expect("node runs");
    let run = live.finish();
    assert!(
        out.status.success(),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let reports: Vec<Value> = serde_json::from_slice(&out.stdout).expect("the client's report");
    let summary = run.summary();
    let served = summary.foxglove.as_ref().expect("summary.json's foxglove");
    assert_eq!((served.clients, served.dropped), (2, 0), "{served:?}");
    for r in &reports {
        // The server answers with the name each client offered, and every message decodes.
        assert_eq!(r["chosen"], r["offered"], "{r}");
        assert_eq!(r["failures"], serde_json::json!({}), "{r}");
        assert_eq!(r["errors"], serde_json::json!([]), "{r}");
    }
    for (topic, count) in &served.topics {
        let got: u64 = reports
            .iter()
            .map(|r| r["counts"][topic.as_str()].as_u64().unwrap_or(0))
            .sum();
        assert_eq!(got, count.sent, "{topic}: received against sent");
        // A channel with steady traffic reaches each client, whichever subscribed first.
        if count.sent >= 100 {
            for r in &reports {
                assert!(
                    r["counts"][topic.as_str()].as_u64().unwrap_or(0) > 0,
                    "{topic}: {r}"
                );
            }
        }
    }
    for topic in [
        "/sim/sensors",
        "/estimator/estimate",
        "/tf",
        "/viz/scene",
        "/viz/motion",
    ] {
        assert!(
            served.topics.get(topic).is_some_and(|c| c.sent >= 100),
            "{topic}: {served:?}"
        );
    }
    assert_clean(&run);
}

/// The supervisor's resident memory, bytes.
fn rss_bytes(pid: u32) -> u64 {
    let status = std::fs::read_to_string(format!("/proc/{pid}/status")).expect("its status");
    let kb: u64 = status
        .lines()
        .find_map(|l| l.strip_prefix("VmRSS:"))
        .and_then(|v| v.split_whitespace().next()?.parse().ok())
        .expect("VmRSS");
    kb * 1024
}

#[test]
fn a_subscribe_flood_from_a_live_client_leaves_the_supervisors_memory_bounded() {
    // Lockstep paced at real time (the launch file's): the flood lasts its 30 s of wall clock
    // beside the run, and what is measured is memory, not time, so it needs no machine alone.
    let mut run = Background::start_with(
        "configs/launch/trot_ctl.ron",
        "flood",
        &["--foxglove", "127.0.0.1:0"],
    );
    run.wait_for_sim_time(2.0);
    let url = std::fs::read_to_string(run.out.join("supervisor.stderr"))
        .unwrap()
        .lines()
        .find_map(|l| {
            l.split_once("live view on ")
                .and_then(|(_, r)| r.split_whitespace().next().map(str::to_owned))
        })
        .expect("the live view's address");
    let before = rss_bytes(run.pid());
    let report = python_json(&[&fixture("foxglove_flood.py"), &url, "30"]);
    let after = rss_bytes(run.pid());
    let (ok, _) = run.ctl(&["stop"]);
    assert!(ok);
    let done = run.finish();
    assert!(done.output.status.code().is_some(), "{}", done.stderr());
    let pairs = report["pairs"].as_u64().expect("pairs");
    eprintln!("flood: {pairs} pairs, RSS {before} → {after} bytes");
    assert!(pairs > 100_000, "{report}");
    // ~70 B were kept per subscribe: 12.6 M pairs took it from 20 MB to 817 MB, and this
    // client's ~570 000 added 40 MB.
    assert!(
        after < before + 16 * 1024 * 1024,
        "{pairs} subscribe/unsubscribe pairs: RSS {before} → {after} bytes"
    );
    assert_clean(&done);
}
