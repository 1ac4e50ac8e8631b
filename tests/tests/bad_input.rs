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
