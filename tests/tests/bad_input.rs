//! Bad input is refused before anything starts, naming the file, the place and the field.

use crate::common::*;

/// Runs the supervisor on `launch`; returns its exit code and stderr.
fn refuse(launch: &std::path::Path) -> (i32, String) {
    let (mut cmd, domain, out) = run_command(launch.to_str().expect("a UTF-8 path"), "bad");
    let o = cmd.output().unwrap();
    assert!(!out.join("summary.json").exists(), "nothing ran");
    assert!(processes_of(&domain).is_empty());
    assert!(leftover_files(&domain).is_empty());
    (
        o.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

fn configs() -> std::path::PathBuf {
    root().join("configs")
}

/// A launch file in a temp folder whose paths point into the repository's configs.
fn launch_with(body: &str) -> TempFile {
    let c = configs();
    let text = body
        .replace("ROBOT", &c.join("robots/a1.ron").display().to_string())
        .replace(
            "SCENARIO",
            &c.join("scenarios/stand.ron").display().to_string(),
        )
        .replace("CTRL", &c.join("controllers").display().to_string());
    temp_file("launch.ron", &text)
}

const GOOD: &str = r#"Launch(
    name: "t",
    robot: "ROBOT",
    scenario: "SCENARIO",
    mode: Lockstep,
    processes: [
        (name: "estimator", config: Some("CTRL/estimator.ron")),
        (name: "planner", config: Some("CTRL/planner.ron")),
        (name: "vmc", config: Some("CTRL/vmc.ron")),
        (name: "sim"),
    ],
)"#;

#[test]
fn malformed_launch_file_names_file_line_and_column() {
    let path = launch_with(&GOOD.replace("mode: Lockstep,", "mode: Lockstep\n    oops,"));
    let (code, err) = refuse(&path);
    assert_eq!(code, 2);
    assert!(err.contains(&format!("{}:", path.display())), "{err}");
    assert!(
        err.contains(":4:") || err.contains(":5:"),
        "line named: {err}"
    );
}

#[test]
fn incomplete_launch_file_names_the_missing_field() {
    let (code, err) = refuse(&launch_with(&GOOD.replace("    mode: Lockstep,\n", "")));
    assert_eq!(code, 2);
    assert!(err.contains("mode"), "{err}");
}

#[test]
fn a_process_named_after_no_role_and_given_none_is_refused() {
    let (code, err) = refuse(&launch_with(
        &GOOD.replace("(name: \"sim\")", "(name: \"simulator\")"),
    ));
    assert_eq!(code, 2);
    assert!(
        err.contains("processes[3].role") && err.contains("simulator"),
        "{err}"
    );
}

#[test]
fn dependencies_in_a_circle_are_refused() {
    let text = GOOD.replace(
        "(name: \"estimator\", config: Some(\"CTRL/estimator.ron\"))",
        "(name: \"estimator\", config: Some(\"CTRL/estimator.ron\"), after: [\"vmc\"])",
    );
    let (code, err) = refuse(&launch_with(&text));
    assert_eq!(code, 2);
    // The VMC waits for the estimator, which would wait for the VMC.
    assert!(
        err.contains("processes[0].after") && err.contains("circle"),
        "{err}"
    );
}

#[test]
fn missing_command_is_refused() {
    let text = GOOD.replace(
        "(name: \"sim\")",
        "(name: \"sim\", command: Some(\"no-such-program-qv\"))",
    );
    let (code, err) = refuse(&launch_with(&text));
    assert_eq!(code, 2);
    assert!(err.contains("no-such-program-qv"), "{err}");
}

/// A copy of a repository config with one replacement, and a launch file that uses it.
fn launch_with_changed(file: &str, from: &str, to: &str) -> (TempFile, TempFile) {
    let original = std::fs::read_to_string(configs().join(file)).unwrap();
    assert!(original.contains(from), "{file} contains {from}");
    let changed = temp_file("changed.ron", &original.replacen(from, to, 1));
    let c = configs();
    let launch = GOOD
        .replace(
            "ROBOT",
            &if file.starts_with("robots") {
                changed.to_path_buf()
            } else {
                c.join("robots/a1.ron")
            }
            .display()
            .to_string(),
        )
        .replace(
            "SCENARIO",
            &if file.starts_with("scenarios") {
                changed.to_path_buf()
            } else {
                c.join("scenarios/stand.ron")
            }
            .display()
            .to_string(),
        )
        .replace("CTRL", &c.join("controllers").display().to_string());
    (temp_file("launch.ron", &launch), changed)
}

#[test]
fn physically_invalid_values_are_refused_naming_the_field() {
    let cases = [
        (
            "robots/a1.ron",
            "mass_kg: 4.713",
            "mass_kg: 0.0",
            "trunk.mass_kg",
        ),
        (
            "robots/a1.ron",
            "calf_length_m: 0.2",
            "calf_length_m: 0.0",
            "legs.calf_length_m",
        ),
        (
            "robots/a1.ron",
            "hip_pitch: (torque_nm: 33.5",
            "hip_pitch: (torque_nm: -1.0",
            "joints.hip_pitch.torque_nm",
        ),
        (
            "scenarios/stand.ron",
            "dt_s: 0.001",
            "dt_s: 0.0",
            "sim.dt_s",
        ),
        // A robot file of the old form, one torque limit for all joints: refused, with the
        // per-joint form to write instead.
        (
            "robots/a1.ron",
            "hip_roll: (torque_nm: 33.5, speed_rad_s: 21.0, range_rad: (-0.803, 0.803)),",
            "torque_limit_nm: 33.5,",
            "joints.torque_limit_nm",
        ),
    ];
    for (file, from, to, field) in cases {
        let (launch, changed) = launch_with_changed(file, from, to);
        let (code, err) = refuse(&launch);
        assert_eq!(code, 2, "{file}: {err}");
        assert!(
            err.contains(&changed.display().to_string()),
            "names the file: {err}"
        );
        assert!(err.contains(&format!("`{field}`")), "names {field}: {err}");
    }
}

#[test]
fn malformed_robot_and_scenario_files_name_line_and_column() {
    for (file, from, to) in [
        (
            "robots/a1.ron",
            "foot_friction: 0.8,",
            "foot_friction: 0.8,,",
        ),
        ("scenarios/stand.ron", "terrain: Flat,", "terrain: Flatt,"),
    ] {
        let (launch, changed) = launch_with_changed(file, from, to);
        let (code, err) = refuse(&launch);
        assert_eq!(code, 2, "{file}: {err}");
        let named = format!("{}:", changed.display());
        assert!(err.contains(&named), "{file}: {err}");
        let after = &err[err.find(&named).unwrap() + named.len()..];
        let mut parts = after.split(':');
        let line: usize = parts.next().unwrap().parse().expect("a line number");
        let col: usize = parts.next().unwrap().parse().expect("a column number");
        assert!(line > 1 && col >= 1, "{err}");
    }
}

#[test]
fn deadline_restart_swap_and_fault_settings_that_cannot_apply_are_refused() {
    let est = "(name: \"estimator\", config: Some(\"CTRL/estimator.ron\"))";
    let sim = "(name: \"sim\")";
    let end = "    ],\n)";
    let cases: [(&str, &str, &str); 7] = [
        (
            est,
            "(name: \"estimator\", config: Some(\"CTRL/estimator.ron\"), deadline: Some((budget_us: 200, on_miss: HoldPlan)))",
            "processes[0].deadline.on_miss",
        ),
        (
            est,
            "(name: \"estimator\", config: Some(\"CTRL/estimator.ron\"), deadline: Some((budget_us: -5, on_miss: Count)))",
            "processes[0].deadline.budget_us",
        ),
        (
            sim,
            "(name: \"sim\", restart: Some((when: Always)))",
            "processes[3].restart.when",
        ),
        (
            sim,
            "(name: \"sim\", standby: true)",
            "processes[3].standby",
        ),
        (
            end,
            "    ],\n    swaps: [(at_s: 1.0, process: \"vmc\", config: \"CTRL/vmc.ron\")],\n)",
            "swaps[0].process",
        ),
        (
            end,
            "    ],\n    swaps: [(at_s: 1.0, process: \"planner\", config: \"CTRL/no-such-planner.ron\")],\n)",
            "swaps[0]",
        ),
        (
            end,
            "    ],\n    faults: [(at_s: 1.0, process: \"mapper\", fault: Kill())],\n)",
            "faults[0].process",
        ),
    ];
    for (from, to, field) in cases {
        assert!(GOOD.contains(from), "{from}");
        let (code, err) = refuse(&launch_with(&GOOD.replacen(from, to, 1)));
        assert_eq!(code, 2, "{field}: {err}");
        assert!(err.contains(field), "names {field}: {err}");
    }
}

#[test]
fn ctl_without_a_run_says_so() {
    let out = std::process::Command::new(supervisor())
        .args([
            "ctl",
            "--domain",
            "qv-no-such-run",
            "--timeout-s",
            "1",
            "status",
        ])
        .output()
        .expect("supervisor ctl runs");
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("no run is going on"), "{err}");
    assert!(leftover_files("qv-no-such-run").is_empty());
}

#[test]
fn a_leg_test_without_a_held_trunk_is_refused() {
    let from = "(name: \"vmc\", config: Some(\"CTRL/vmc.ron\"))";
    let to = "(name: \"vmc\", config: Some(\"CTRL/leg_vmc_vs_id.ron\"), args: [\"--leg-test\"])";
    assert!(GOOD.contains(from));
    // stand.ron stands on the ground: the leg test needs the trunk on a test stand.
    let (code, err) = refuse(&launch_with(&GOOD.replacen(from, to, 1)));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("trunk_held"), "{err}");
    // And the VMC's own config is not a leg test's.
    let to = "(name: \"vmc\", config: Some(\"CTRL/vmc.ron\"), args: [\"--leg-test\"])";
    let (code, err) = refuse(&launch_with(&GOOD.replacen(from, to, 1)));
    assert_eq!(code, 2, "{err}");
    assert!(err.contains("vmc.ron") && err.contains("LegTest"), "{err}");
}

#[test]
fn a_domain_longer_than_iceoryx2_can_hold_is_refused_up_front_with_the_limit() {
    // 39 characters run (a listener's socket path, its id at the longest, is 107 bytes); 40
    // are refused before the run's folder or any file exists.
    let out = std::env::temp_dir().join(format!("qv-test-{}", unique("longdomain")));
    let stand_in = |domain: &str| {
        std::process::Command::new(supervisor())
            .current_dir(root())
            .args([
                "run",
                "configs/launch/stand.ron",
                "--domain",
                domain,
                "--out",
            ])
            .arg(&out)
            .output()
            .unwrap()
    };
    let long = "d".repeat(runtime::MAX_DOMAIN_LEN + 1);
    let o = stand_in(&long);
    let err = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(2), "{err}");
    assert!(err.contains("--domain") && err.contains("1–39"), "{err}");
    assert!(!out.exists(), "the run's folder was made");
    assert!(leftover_files(&long).is_empty());
    let longest = format!("t{}", unique("max"));
    let longest = format!(
        "{longest}{}",
        "x".repeat(runtime::MAX_DOMAIN_LEN - longest.len())
    );
    let o = stand_in(&longest);
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    assert!(leftover_files(&longest).is_empty());
    assert!(processes_of(&longest).is_empty());
    let _ = std::fs::remove_dir_all(out);
}

/// The launch of the every-numeric-field test: every numeric field of the launch file written
/// out (restart, deadline, rt, faults of each kind, a swap, visualization, record).
const EVERY_FIELD_LAUNCH: &str = r#"Launch(
    name: "every_field",
    robot: "../robots/a1.ron",
    scenario: "../scenarios/SCENARIO",
    mode: Realtime,
    processes: [
        (
            name: "estimator",
            config: Some("../controllers/estimator.ron"),
            rt: (priority: Some(80), cpu: Some(1), lock_memory: false),
            deadline: Some((budget_us: 400.0, on_miss: SafeStand(after: 20), recover_after: 50)),
            restart: Some((when: Always, max_restarts: 5, window_s: 60.0, backoff_ms: 20.0, max_backoff_ms: 2000.0)),
        ),
        (name: "planner", config: Some("../controllers/planner.ron"), after: ["estimator"]),
        (name: "vmc", config: Some("../controllers/vmc.ron"), after: ["estimator", "planner"]),
        (name: "sim", after: ["estimator", "planner", "vmc"]),
    ],
    ready_timeout_s: 10.0,
    wall_timeout_s: Some(500.0),
    swap_warmup_s: 0.2,
    cpu_latency_us: Some(0),
    swaps: [(at_s: 1.0, process: "planner", config: "../controllers/planner.ron")],
    faults: [
        (at_s: 1.0, process: "estimator", fault: Delay(delay_ms: 5.0, ticks: 10)),
        (at_s: 1.5, process: "planner", fault: Drop(ticks: 5)),
        (at_s: 2.0, process: "vmc", fault: Corrupt(ticks: 3, value: Nan)),
        (at_s: 2.5, process: "planner", fault: Stall(duration_ms: 150.0)),
        (at_s: 3.0, process: "sim", fault: Rogue(samples: 5)),
    ],
    visualization: (rate_hz: 30.0, force_m_per_n: 0.004, footholds: 16, path_horizon_s: 2.0, terrain_rate_hz: 2.0),
    record: (every_ticks: 1, truth_csv: true),
)"#;

/// A numeric literal of a RON text: its byte span, its line, the field it is a value of (the
/// nearest `key:` before it) and whether it is written as an integer.
struct NumberAt {
    span: std::ops::Range<usize>,
    line: usize,
    key: String,
    integer: bool,
}

/// Every numeric literal of `text` outside comments and strings.
fn numbers_of(text: &str) -> Vec<NumberAt> {
    let b = text.as_bytes();
    let (mut found, mut i, mut line, mut key) = (Vec::new(), 0, 1, String::new());
    let word = |c: u8| c.is_ascii_alphanumeric() || c == b'_';
    while i < b.len() {
        let c = b[i];
        if c == b'\n' {
            line += 1;
            i += 1;
        } else if c == b'/' && b.get(i + 1) == Some(&b'/') {
            while i < b.len() && b[i] != b'\n' {
                i += 1;
            }
        } else if c == b'"' {
            i += 1;
            while i < b.len() && b[i] != b'"' {
                i += 1 + usize::from(b[i] == b'\\');
            }
            i += 1;
        } else if word(c) && !c.is_ascii_digit() {
            let start = i;
            while i < b.len() && word(b[i]) {
                i += 1;
            }
            let rest = text[i..].trim_start();
            if rest.starts_with(':') {
                key = text[start..i].to_owned();
            }
        } else if c.is_ascii_digit() || (c == b'-' && b.get(i + 1).is_some_and(u8::is_ascii_digit))
        {
            let start = i;
            i += 1;
            while i < b.len()
                && (b[i].is_ascii_digit()
                    || matches!(b[i], b'.' | b'_' | b'e' | b'E')
                    || (matches!(b[i], b'+' | b'-') && matches!(b[i - 1], b'e' | b'E')))
            {
                i += 1;
            }
            let literal = &text[start..i];
            found.push(NumberAt {
                span: start..i,
                line,
                key: key.clone(),
                integer: !literal.contains(['.', 'e', 'E']),
            });
        } else {
            i += 1;
        }
    }
    found
}

#[test]
fn the_number_scanner_finds_values_not_comments_strings_or_names() {
    let n = numbers_of("// 1 2\n(a1: 3, b: \"x7\", c: [-0.5, 1e3], d: Some(4))");
    let seen: Vec<_> = n
        .iter()
        .map(|n| (n.key.as_str(), n.integer, n.line))
        .collect();
    assert_eq!(
        seen,
        [
            ("a1", true, 2),
            ("c", false, 2),
            ("c", false, 2),
            ("d", true, 2)
        ]
    );
}

/// Values no field may take: every one must be refused before anything starts.
const NEVER: [&str; 6] = [
    "NaN",
    "inf",
    "-inf",
    "1e300",
    "-1e300",
    "1.7976931348623157e308",
];
/// Fields every value of whose type is valid: a seed is any 64-bit number.
const ANY_VALUE: [&str; 1] = ["seed"];
/// Values a field may take or refuse; neither may crash anything.
const MAYBE: [&str; 2] = ["-1", "0"];

/// Every numeric field of the launch file, the robot, the scenarios (with pushes, terrain, a
/// path) and the controllers' configs, set in turn to NaN, ±inf, ±1e300, its type's largest
/// value, -1 and 0, then checked as `supervisor run --check` checks before a run: nothing
/// panics, and every non-finite or absurd value is refused with an error naming the file and
/// the field (or, for an integer, the place the literal does not parse).
#[test]
fn every_numeric_field_has_a_range_and_no_value_crashes_the_check() {
    let dir = std::env::temp_dir().join(unique("every_field"));
    let configs = configs();
    let mut files = Vec::new();
    for (sub, name) in [
        ("robots", "a1.ron"),
        ("scenarios", "hits.ron"),
        ("scenarios", "rough.ron"),
        ("scenarios", "sine.ron"),
        ("scenarios", "slope.ron"),
        ("controllers", "estimator.ron"),
        ("controllers", "planner.ron"),
        ("controllers", "vmc.ron"),
    ] {
        std::fs::create_dir_all(dir.join(sub)).unwrap();
        let text = std::fs::read_to_string(configs.join(sub).join(name)).unwrap();
        std::fs::write(dir.join(sub).join(name), &text).unwrap();
        files.push((format!("{sub}/{name}"), text));
    }
    std::fs::create_dir_all(dir.join("launch")).unwrap();
    let launches: Vec<(String, String)> = ["hits.ron", "rough.ron", "sine.ron", "slope.ron"]
        .iter()
        .map(|s| {
            let path = format!("launch/{}", s.replace(".ron", "_launch.ron"));
            let text = EVERY_FIELD_LAUNCH.replace("SCENARIO", s);
            std::fs::write(dir.join(&path), &text).unwrap();
            (path, text)
        })
        .collect();
    files.push(launches[0].clone());
    // Which launch checks a mutated file: the one of its scenario, else the first.
    let launch_for = |file: &str| {
        launches
            .iter()
            .find(|(l, _)| file.starts_with("scenarios/") && l.contains(&file[10..file.len() - 4]))
            .unwrap_or(&launches[0])
            .0
            .clone()
    };
    let check = |launch: &str| {
        let o = std::process::Command::new(supervisor())
            .args(["run", "--check"])
            .arg(dir.join(launch))
            .output()
            .unwrap();
        (
            o.status.code(),
            String::from_utf8_lossy(&o.stderr).into_owned(),
        )
    };
    for (launch, _) in &launches {
        assert_eq!(check(launch).0, Some(0), "{launch}: {}", check(launch).1);
    }
    let mut cases = Vec::new();
    for (file, text) in &files {
        for n in numbers_of(text) {
            let max = if n.integer {
                "18446744073709551615"
            } else {
                NEVER[5]
            };
            for v in NEVER[..5].iter().chain(&[max]).chain(&MAYBE) {
                cases.push((file.clone(), n.span.clone(), n.line, n.key.clone(), *v));
            }
        }
    }
    let failures = std::sync::Mutex::new(Vec::new());
    let next = std::sync::atomic::AtomicUsize::new(0);
    // Each worker its own copy of the folder: a mutated file is written in place.
    std::thread::scope(|s| {
        for w in 0..2 {
            let (dir, files, cases, failures, next) = (&dir, &files, &cases, &failures, &next);
            let launch_for = &launch_for;
            s.spawn(move || {
                let mine = dir.with_extension(format!("w{w}"));
                copy_tree(dir, &mine);
                loop {
                    let i = next.fetch_add(1, std::sync::atomic::Ordering::Relaxed);
                    let Some((file, span, line, key, value)) = cases.get(i) else {
                        break;
                    };
                    let text = &files.iter().find(|(f, _)| f == file).unwrap().1;
                    let mutated = format!("{}{value}{}", &text[..span.start], &text[span.end..]);
                    std::fs::write(mine.join(file), &mutated).unwrap();
                    let launch = launch_for(file);
                    let o = std::process::Command::new(supervisor())
                        .args(["run", "--check"])
                        .arg(mine.join(&launch))
                        .output()
                        .unwrap();
                    std::fs::write(mine.join(file), text).unwrap();
                    let (code, stderr) = (
                        o.status.code(),
                        String::from_utf8_lossy(&o.stderr).into_owned(),
                    );
                    let name = file.rsplit('/').next().unwrap();
                    let case = format!("{file}:{line} {key}: {value}");
                    let named = stderr.contains(name)
                        && (stderr.contains(&format!("`{key}"))
                            || stderr.contains(&format!(".{key}"))
                            || stderr.contains(&format!("{name}:{line}:")));
                    let bad = if stderr.contains("panicked") || !matches!(code, Some(0 | 2)) {
                        Some(format!("{case}: crashed ({code:?}): {stderr}"))
                    } else if (NEVER.contains(value) || *value == "18446744073709551615")
                        && !ANY_VALUE.contains(&key.as_str())
                    {
                        match (code, named) {
                            (Some(2), true) => None,
                            (Some(2), false) => {
                                Some(format!("{case}: refused without naming it: {stderr}"))
                            }
                            _ => Some(format!("{case}: accepted")),
                        }
                    } else {
                        None
                    };
                    failures.lock().unwrap().extend(bad);
                }
                let _ = std::fs::remove_dir_all(&mine);
            });
        }
    });
    let _ = std::fs::remove_dir_all(&dir);
    let failures = failures.into_inner().unwrap();
    assert!(
        failures.is_empty(),
        "{} of {} cases:\n{}",
        failures.len(),
        cases.len(),
        failures.join("\n")
    );
}

/// Copies the folder `from` (files and folders only) to `to`.
fn copy_tree(from: &std::path::Path, to: &std::path::Path) {
    std::fs::create_dir_all(to).unwrap();
    for e in std::fs::read_dir(from).unwrap() {
        let e = e.unwrap();
        if e.file_type().unwrap().is_dir() {
            copy_tree(&e.path(), &to.join(e.file_name()));
        } else {
            std::fs::copy(e.path(), to.join(e.file_name())).unwrap();
        }
    }
}
