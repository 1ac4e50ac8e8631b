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

/// The derived channels for plots and the robot for Foxglove's 3D panel: (topic, schema).
const DERIVED: [(&str, &str); 2] = [
    ("/viz/motion", "qv.Motion"),
    ("/robot_description", "std_msgs/msg/String"),
];

#[test]
fn the_mcap_log_holds_every_service_with_its_messages() {
    let run = run_launch("configs/launch/stand.ron", "mcap", &[]);
    assert!(run.output.status.success(), "{}", run.stderr());
    let s = run.summary();
    let bytes = std::fs::read(run.out.join("run.mcap")).expect("run.mcap");
    let mut counts: BTreeMap<String, u64> = BTreeMap::new();
    let mut last_log_time: BTreeMap<String, u64> = BTreeMap::new();
    // Per topic: the first message's JSON (the plots' channel), or its schema's text.
    let mut fields: BTreeMap<String, serde_json::Value> = BTreeMap::new();
    let mut schemas: BTreeMap<String, String> = BTreeMap::new();
    for message in mcap::MessageStream::new(&bytes).expect("an MCAP file") {
        let m = message.expect("a readable message");
        let topic = m.channel.topic.clone();
        let schema = m.channel.schema.as_ref().expect("a schema");
        *counts.entry(topic.clone()).or_default() += 1;
        schemas
            .entry(topic.clone())
            .or_insert_with(|| String::from_utf8_lossy(&schema.data).into_owned());
        if WELL_KNOWN.contains(&(topic.as_str(), schema.name.as_str())) {
            assert_eq!(m.channel.message_encoding, "protobuf", "{topic}");
            assert_eq!(schema.encoding, "protobuf", "{topic}");
            continue;
        }
        if topic == DERIVED[0].0 {
            assert_eq!(
                (m.channel.message_encoding.as_str(), schema.name.as_str()),
                ("json", DERIVED[0].1)
            );
            let json: serde_json::Value = serde_json::from_slice(&m.data).expect("JSON");
            let t = json["sim_time_s"].as_f64().expect("sim_time_s");
            assert_eq!(m.log_time, (t * 1e9).round() as u64, "{topic}");
            assert!(json["forward_mps"].as_f64().is_some_and(f64::is_finite));
            fields.entry(topic).or_insert(json);
            continue;
        }
        if topic == DERIVED[1].0 {
            assert_eq!(
                (m.channel.message_encoding.as_str(), schema.name.as_str()),
                ("cdr", DERIVED[1].1)
            );
            // CDR: the header, the string's length with its NUL, the URDF.
            let n = u32::from_le_bytes(m.data[4..8].try_into().expect("a length")) as usize;
            assert_eq!(m.data.len(), 8 + n, "{topic}");
            let urdf = std::str::from_utf8(&m.data[8..8 + n - 1]).expect("UTF-8");
            assert!(
                urdf.contains("<robot name=") && urdf.contains("RF_foot"),
                "{urdf:.300}"
            );
            continue;
        }
        // A contract sample: its own bytes as a CDR message, under its ros2msg schema.
        assert_eq!(m.channel.message_encoding, "cdr", "{topic}");
        assert_eq!(schema.encoding, "ros2msg", "{topic}");
        assert!(
            schema.name.starts_with("qv_msgs/msg/"),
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
    for (topic, _) in WELL_KNOWN.iter().chain(&DERIVED) {
        assert!(counts.contains_key(*topic), "no {topic}");
    }
    layout_names_what_the_record_has(&counts, &fields, &schemas);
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

/// The Foxglove layout in the box (`docs/foxglove/quadvmc.json`) shows what a record has: every
/// topic it names is in the record, and every field a plot draws is in its message (the plots'
/// JSON channel) or its schema (the contract's ros2msg).
fn layout_names_what_the_record_has(
    counts: &BTreeMap<String, u64>,
    fields: &BTreeMap<String, serde_json::Value>,
    schemas: &BTreeMap<String, String>,
) {
    let path = root().join("docs/foxglove/quadvmc.json");
    let text = std::fs::read_to_string(&path).expect("the layout");
    let layout: serde_json::Value = serde_json::from_str(&text).expect("the layout is JSON");
    let panels = layout["configById"].as_object().expect("configById");
    let mut named = Vec::new();
    let mut plotted = Vec::new();
    for (id, config) in panels {
        let kind = id.split('!').next().unwrap_or_default();
        match kind {
            "3D" => named.extend(
                config["topics"]
                    .as_object()
                    .expect("topics")
                    .keys()
                    .cloned(),
            ),
            "RosOut" => named.push(config["topicToRender"].as_str().expect("topic").to_owned()),
            "Plot" => {
                for p in config["paths"].as_array().expect("paths") {
                    plotted.push(p["value"].as_str().expect("a path").to_owned());
                }
            }
            // Foxglove's Teleop panel drives the robot on the supervisor's teleop topic, often
            // enough that its commands' deadman (0.5 s) never runs out while a key is held.
            "Teleop" => {
                assert_eq!(config["topic"], "/cmd_vel", "{id}");
                let rate = config["publishRate"].as_f64().expect("publishRate");
                assert!(rate * 0.5 >= 2.0, "{id}: {rate} Hz");
            }
            other => panic!("{id}: a {other} panel is not checked here"),
        }
    }
    assert!(plotted.len() >= 10, "{plotted:?}");
    for topic in &named {
        assert!(
            counts.contains_key(topic),
            "the layout's {topic} is not recorded"
        );
    }
    for p in &plotted {
        let (topic, field) = p.split_once('.').expect("topic.field");
        let field = field.split('[').next().unwrap_or(field);
        assert!(counts.contains_key(topic), "{p}: {topic} is not recorded");
        match fields.get(topic) {
            Some(json) => assert!(json.get(field).is_some(), "{p}: no {field} in {json}"),
            None => {
                let schema = &schemas[topic];
                assert!(
                    schema
                        .lines()
                        .any(|l| l.split_whitespace().nth(1) == Some(field)),
                    "{p}: no field {field} in {topic}'s schema"
                );
            }
        }
    }
    // Every panel the layout places is configured, and every configured one placed.
    let placed: Vec<&str> = text
        .split('"')
        .filter(|s| panels.contains_key(*s))
        .collect();
    for id in panels.keys() {
        assert!(
            placed.iter().filter(|p| *p == id).count() >= 2,
            "{id} is not placed"
        );
    }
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

/// The page's DOM after its script ran, opened at `query` (`t=…`).
fn replay_dom(page: &std::path::Path, query: &str, label: &str) -> String {
    let profile = std::env::temp_dir().join(format!("qv-test-{}", unique(label)));
    let dom = headless(&profile)
        .arg("--dump-dom")
        .arg(format!("file://{}?{query}", page.display()))
        .output()
        .expect("chromium runs");
    let _ = std::fs::remove_dir_all(&profile);
    let dom = String::from_utf8_lossy(&dom.stdout).into_owned();
    assert!(
        dom.contains("data-ready=\"1\""),
        "page not ready:\n{dom:.2000}"
    );
    dom
}

/// The value of `attribute="…"` in `dom`.
fn attribute<'a>(dom: &'a str, attribute: &str) -> &'a str {
    dom.split(&format!("{attribute}=\""))
        .nth(1)
        .and_then(|r| r.split('"').next())
        .unwrap_or_else(|| panic!("no {attribute} in the page:\n{dom:.2000}"))
}

#[test]
fn the_replay_of_a_shoved_stand_marks_the_push_draws_it_and_says_the_fall() {
    let (_scenario, launch) = shoved_stand();
    let run = run_launch(launch.to_str().unwrap(), "replayfall", &[]);
    let s = run.summary();
    let fell_at = s.fell_at_s.expect("the shove fells the robot");
    let page = run.out.join("replay.html");
    // Before the push: no fall said, the push and the fall are on the slider.
    let before = replay_dom(&page, "t=1", "chromefall1");
    let marks = attribute(&before, "data-marks");
    assert!(marks.starts_with("push@2.00;"), "{marks}");
    assert!(marks.contains(&format!("fall@{fell_at:.2}")), "{marks}");
    assert_eq!(attribute(&before, "data-shown"), "0", "no fall said at 1 s");
    assert!(before.contains("push 400 N for 0.20 s"), "the push's label");
    // After the fall: said on screen, with the push that did it.
    let after = replay_dom(&page, &format!("t={:.2}", fell_at + 0.5), "chromefall2");
    assert_eq!(attribute(&after, "data-shown"), "1");
    let said = format!("The robot fell at {fell_at:.2} s");
    assert!(after.contains(&said), "{said}:\n{after:.3000}");
    assert!(
        after.contains("after: push 400 N"),
        "the cause:\n{after:.3000}"
    );
    // While the push acts, its arrow is drawn (violet pixels beside the robot).
    let shot = replay_screenshot(&page, "t=2.1", "chromepush");
    let violet = count(&shot, |r, g, b| r > 80 && b > 140 && g < 90 && b > r + 30);
    assert!(violet > 200, "{violet} pixels of the push's arrow");
    assert_clean(&run);
}

/// The page's screenshot, opened at `query`: every pixel's (r, g, b).
fn replay_screenshot(page: &std::path::Path, query: &str, label: &str) -> Vec<[i32; 3]> {
    let profile = std::env::temp_dir().join(format!("qv-test-{}", unique(label)));
    let shot = profile.join("replay.png");
    let o = headless(&profile)
        .arg(format!("--screenshot={}", shot.display()))
        .arg(format!("file://{}?{query}", page.display()))
        .output()
        .expect("chromium runs");
    assert!(shot.is_file(), "{}", String::from_utf8_lossy(&o.stderr));
    let decoder = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(&shot).unwrap()));
    let mut reader = decoder.read_info().expect("a PNG");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("a frame");
    let channels = info.color_type.samples();
    let pixels = buf[..info.buffer_size()]
        .chunks(channels)
        .map(|p| [0, 1, 2].map(|i| i32::from(p[i])))
        .collect();
    let _ = std::fs::remove_dir_all(&profile);
    pixels
}

/// The pixels that `class` (r, g, b) takes.
fn count(pixels: &[[i32; 3]], class: fn(i32, i32, i32) -> bool) -> usize {
    pixels.iter().filter(|[r, g, b]| class(*r, *g, *b)).count()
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
    // The page's script ran, found every frame, and rendered the trunk alone to check where
    // each hip joint's projected point falls: on the trunk's silhouette.
    let dom = replay_dom(&page, "t=10&check", "chromium");
    assert!(
        dom.contains(&format!("data-frames=\"{frames}\"")),
        "frames in the page:\n{dom:.2000}"
    );
    assert!(
        dom.contains("t = 10.00 s"),
        "opened at t = 10 s:\n{dom:.2000}"
    );
    let hips = attribute(&dom, "data-hips");
    let on_trunk = hips.split(';').filter(|h| h.starts_with("trunk@")).count();
    assert_eq!(on_trunk, 4, "hips against the trunk's silhouette: {hips}");
    // And the picture: shaded trunk, orange links and the terrain are on the screenshot.
    let shot = replay_screenshot(&page, "t=10", "chromiumshot");
    let count = |class: fn(i32, i32, i32) -> bool| count(&shot, class);
    // Shading varies a material's colour: classify by hue and brightness.
    let trunk = count(|r, g, b| r < 90 && g < 100 && b < 110 && b >= r);
    let links = count(|r, g, b| r > 140 && (60..190).contains(&g) && b < 100 && r - g > 40);
    let terrain = count(|r, g, b| g > r && g > b + 10 && g > 90);
    assert!(
        trunk > 400 && links > 200 && terrain > 10_000,
        "trunk {trunk}, link {links}, terrain {terrain} pixels"
    );
    assert_clean(&run);
}
