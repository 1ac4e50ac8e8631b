//! What a run leaves for people to look at: the MCAP log of every sample (read back with the
//! `mcap` crate) and the 3-D replay page (rendered in headless Chromium).

use std::collections::BTreeMap;
use std::process::Command;

use crate::common::*;

/// The well-known Foxglove channels of a record, with their schemas.
const WELL_KNOWN: [(&str, &str); 5] = [
    ("/tf", "foxglove.FrameTransforms"),
    ("/tf_estimate", "foxglove.FrameTransforms"),
    ("/viz/scene", "foxglove.SceneUpdate"),
    ("/viz/terrain", "foxglove.SceneUpdate"),
    ("/events", "foxglove.Log"),
];

#[test]
fn the_mcap_log_holds_every_service_with_its_messages() {
    let run = run_launch("configs/launch/stand.ron", "mcap", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let bytes = std::fs::read(run.out.join("run.mcap")).expect("run.mcap");
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_log_time: BTreeMap<String, u64> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = message.expect("a readable message");
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema.as_ref().expect("a schema");
        *counts.entry(topic.clone()).or_default() += 1;
        if WELL_KNOWN.contains(&(topic.as_str(), schema.name.as_str())) {
            assert_eq!(m.channel.message_encoding, "protobuf", "{topic}");
            assert_eq!(schema.encoding, "protobuf", "{topic}");
            continue;
        }
        // A contract sample: its own bytes as a CDR message, under its ros2msg schema.
        assert_eq!(m.channel.message_encoding, "cdr", "{topic}");
        assert_eq!(schema.encoding, "ros2msg", "{topic}");
        assert!(
            schema.name.starts_with("qv/msg/"),
            "{topic}: {}",
            schema.name
        );
        assert_eq!(
            m.data[..4],
            [0, 1, 0, 0],
            "{topic}: little-endian plain CDR"
        );
        let word =
            |at: usize| u64::from_le_bytes(m.data[4 + at..12 + at].try_into().expect("8 bytes"));
        // Header: tick (u64), then sim_time_s (f64).
        let sim_ns = (f64::from_bits(word(8)) * 1e9).round() as u64;
        // Log time is the sample's sim time, or the topic's last log time when that is later
        // (the statuses of several processes): it never goes back within a topic.
        let last = last_log_time.entry(topic.clone()).or_insert(0);
        assert_eq!(m.log_time, sim_ns.max(*last), "{topic}: tick {}", word(0));
        *last = m.log_time;
    }
    for (topic, _) in WELL_KNOWN {
        assert!(counts.contains_key(topic), "no {topic}");
    }
    // Every service of the stack, with as many messages as the summary says.
    assert_eq!(counts, s.mcap.messages);
    let ticks = s.ticks;
    for (topic, at_least) in [
        ("/sim/ground_truth", ticks + 1),
        ("/sim/sensors", ticks),
        ("/estimator/estimate", ticks),
        ("/vmc/command", ticks),
        ("/planner/plan", ticks / 5),
        ("/sim/terrain_patch", ticks / 100),
        ("/status", 4),
        ("/supervisor/control", 1),
    ] {
        let n = counts.get(topic).copied().unwrap_or(0);
        assert!(
            n >= at_least,
            "{topic}: {n} messages, expected at least {at_least}"
        );
    }
    assert_eq!(counts["/vmc/command"], s.supervisor.commands_seen);
    // Nothing fell out of the supervisor's buffers: every tick's sensors and truth are there.
    assert_eq!(s.mcap.lost["/sim/sensors"], 0, "{:?}", s.mcap);
    assert_eq!(s.mcap.lost["/sim/ground_truth"], 0, "{:?}", s.mcap);
    assert_clean(&run);
}

/// Debian's Chromium (`.ci/run` installs it).
fn chromium() -> std::path::PathBuf {
    let path = std::path::PathBuf::from("/usr/bin/chromium");
    assert!(
        path.is_file(),
        "the replay test needs Chromium at {} (`.ci/run` installs Debian's chromium)",
        path.display()
    );
    path
}

fn headless(profile: &std::path::Path) -> Command {
    let mut c = Command::new(chromium());
    c.args([
        "--headless",
        "--no-sandbox",
        // WebGL on the CPU (SwiftShader): the machine has no GPU.
        "--use-angle=swiftshader",
        "--enable-unsafe-swiftshader",
        "--disable-quic",
        "--no-first-run",
        "--disable-background-networking",
        "--disable-component-update",
        "--disable-sync",
        "--hide-scrollbars",
        "--window-size=900,600",
    ])
    .arg(format!("--user-data-dir={}", profile.display()));
    c
}

#[test]
fn the_replay_page_draws_the_robot_in_headless_chromium() {
    let run = run_launch("configs/launch/trot_in_place.ron", "replay", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let frames = s.replay.frames;
    // 50 frames per second of the measured window.
    assert!(frames >= 50 * 15, "{frames} frames");
    let page = run.out.join("replay.html");
    let url = format!("file://{}?t=10&check", page.display());
    let profile = std::env::temp_dir().join(format!("qv-test-{}", unique("chromium")));
    // The page's script ran, found every frame, and rendered the trunk alone to check where
    // each hip joint's projected point falls: on the trunk's silhouette.
    let dom = headless(&profile)
        .arg("--dump-dom")
        .arg(&url)
        .output()
        .expect("chromium runs");
    let dom = String::from_utf8_lossy(&dom.stdout);
    assert!(
        dom.contains("data-ready=\"1\""),
        "page not ready:\n{dom:.2000}"
    );
    assert!(
        dom.contains(&format!("data-frames=\"{frames}\"")),
        "frames in the page:\n{dom:.2000}"
    );
    assert!(
        dom.contains("t = 10.00 s"),
        "opened at t = 10 s:\n{dom:.2000}"
    );
    let hips = dom
        .split("data-hips=\"")
        .nth(1)
        .and_then(|r| r.split('"').next())
        .unwrap_or_else(|| panic!("no hip check in the page:\n{dom:.2000}"));
    let on_trunk = hips.split(';').filter(|h| h.starts_with("trunk@")).count();
    assert_eq!(on_trunk, 4, "hips against the trunk's silhouette: {hips}");
    // And the picture: shaded trunk, orange links and the terrain are on the screenshot.
    let shot = profile.join("replay.png");
    let o = headless(&profile)
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}?t=10", page.display()))
        .output()
        .expect("chromium runs");
    assert!(shot.is_file(), "{}", String::from_utf8_lossy(&o.stderr));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a frame");
    let channels = info.color_type.samples();
    let count = |class: fn(i32, i32, i32) -> bool| {
        buf[..info.buffer_size()]
            .chunks(channels)
            .filter(|p| class(i32::from(p[0]), i32::from(p[1]), i32::from(p[2])))
            .count()
    };
    // Shading varies a material's colour: classify by hue and brightness.
    let trunk = count(|r, g, b| r < 90 && g < 100 && b < 110 && b >= r);
    let links = count(|r, g, b| r > 140 && (60..190).contains(&g) && b < 100 && r - g > 40);
    let terrain = count(|r, g, b| g > r && g > b + 10 && g > 90);
    assert!(
        trunk > 400 && links > 200 && terrain > 10_000,
        "trunk {trunk}, link {links}, terrain {terrain} pixels"
    );
    let _ = std::fs::remove_dir_all(&profile);
    assert_clean(&run);
}
