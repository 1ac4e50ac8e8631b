//! Trust nothing from outside the run: another user, a planted link loop, a second supervisor.

use crate::common::*;

/// Whether this test process runs as root (the suite does on CI and the project's machines;
/// what needs root says so when it is not).
fn root_user() -> bool {
    // SAFETY: geteuid only reads the process's effective user id.
    unsafe { libc::geteuid() == 0 }
}

/// Every file and folder under `dir` (links not followed).
fn tree(dir: &std::path::Path, out: &mut Vec<std::path::PathBuf>) {
    let Ok(entries) = std::fs::read_dir(dir) else {
        return;
    };
    for e in entries.flatten() {
        out.push(e.path());
        if e.file_type().is_ok_and(|t| t.is_dir()) {
            tree(&e.path(), out);
        }
    }
}

#[test]
fn another_user_can_neither_read_nor_alter_any_file_of_a_run() {
    if !root_user() {
        eprintln!("skipped: needs root to act as the user nobody");
        return;
    }
    let mut run =
        Background::start_with("configs/launch/trot_ctl.ron", "nobody", &["--pace", "max"]);
    run.wait_for_sim_time(1.0);
    // The run's shared memory, iceoryx2's sockets and service files, and its folder.
    let mut files = leftover_files(&run.domain);
    let folder = run.out.clone();
    let mut in_folder = Vec::new();
    tree(&folder, &mut in_folder);
    // The test made the folder (and the supervisor's stdout/stderr files): the supervisor made
    // the rest.
    in_folder.retain(|p| !p.to_string_lossy().contains("supervisor.std"));
    files.extend(in_folder);
    assert!(files.len() > 50, "the run's files: {files:?}");
    // As nobody (uid and gid 65534): test -r / -w ask the kernel with that user's rights.
    let o = std::process::Command::new("/bin/sh")
        .arg("-c")
        .arg(r#"for f; do [ -r "$f" ] && echo "readable $f"; [ -w "$f" ] && echo "writable $f"; done; true"#)
        .arg("sh")
        .args(&files)
        .uid(65534)
        .gid(65534)
        .output()
        .unwrap();
    let open = String::from_utf8_lossy(&o.stdout).into_owned();
    let (ok, _) = run.ctl(&["stop"]);
    assert!(ok);
    let done = run.finish();
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    // A folder nobody may list but not enter is no leak: only files and their folders count.
    assert!(
        open.is_empty(),
        "files of the run another user can open:\n{open}"
    );
    assert_clean(&done);
}

use std::os::unix::process::CommandExt;

/// Runs `script` with `sh` from the workspace root in a private mount namespace of its own
/// (its mounts vanish with it), within 120 s.
fn in_a_mount_namespace(script: &str) -> std::process::Output {
    std::process::Command::new("timeout")
        .args([
            "120",
            "unshare",
            "--mount",
            "--propagation",
            "private",
            "sh",
            "-c",
        ])
        .arg(script)
        .current_dir(root())
        .output()
        .unwrap()
}

#[test]
fn a_link_loop_under_dev_shm_neither_hangs_a_run_nor_ctl() {
    if !root_user() {
        eprintln!("skipped: needs root for a mount namespace of its own");
        return;
    }
    // A /dev/shm of the test's own (a private mount namespace), with the loop any user can
    // make there; the run and a ctl that scans for runs, inside it.
    let (_, domain, out) = run_command("configs/launch/stand.ron", "linkloop");
    let script = format!(
        "mount -t tmpfs none /dev/shm && mkdir /dev/shm/x && ln -s . /dev/shm/x/a && \
         ln -s . /dev/shm/x/b && {sup} run configs/launch/stand.ron --out {out} --domain {domain} \
         && {sup} ctl status; echo \"ctl: $?\"",
        sup = supervisor().display(),
        out = out.display(),
    );
    let o = in_a_mount_namespace(&script);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert!(o.status.success(), "{stdout}\n{stderr}");
    // The run completed; ctl found no run going on and said so (exit 2), at once.
    assert!(out.join("summary.json").is_file(), "{stderr}");
    assert!(stdout.contains("ctl: 2"), "{stdout}\n{stderr}");
    assert!(stderr.contains("no run is going on"), "{stderr}");
    let _ = std::fs::remove_dir_all(&out);
}

/// `supervisor run LAUNCH --domain DOMAIN`, and what it printed on stderr.
fn run_on_domain(launch: &str, domain: &str, out: &std::path::Path) -> (Option<i32>, String) {
    let o = std::process::Command::new(supervisor())
        .current_dir(root())
        .args(["run", launch, "--domain", domain, "--out"])
        .arg(out)
        .output()
        .unwrap();
    (
        o.status.code(),
        String::from_utf8_lossy(&o.stderr).into_owned(),
    )
}

#[test]
fn a_second_supervisor_on_a_busy_domain_is_refused_and_touches_nothing() {
    let mut first =
        Background::start_with("configs/launch/trot_ctl.ron", "busy", &["--pace", "max"]);
    first.wait_for_sim_time(1.0);
    let before = leftover_files(&first.domain);
    let out = std::env::temp_dir().join(unique("busy-second"));
    let (code, stderr) = run_on_domain("configs/launch/stand.ron", &first.domain, &out);
    // The first run still answers ctl: its owner file is its own.
    let status = first.status().expect("the first run answers");
    let (ok, _) = first.ctl(&["stop"]);
    assert!(ok);
    let done = first.finish();
    assert_eq!(code, Some(2), "{stderr}");
    assert!(stderr.contains("is in use"), "{stderr}");
    assert!(!out.exists(), "the refused run made its folder");
    assert!(
        status["sim_time_s"].as_f64().is_some_and(|t| t >= 1.0),
        "{status}"
    );
    assert!(!before.is_empty());
    assert!(done.output.status.code().is_some());
    assert_clean(&done);
}

#[test]
fn a_stray_process_holding_a_node_of_the_domain_is_refused_before_the_run_starts() {
    let name = unique("stray");
    let domain = runtime::Domain::new(&name).unwrap();
    // A process of this user that opened the domain first (the caps leave it the slots of
    // the services it opens): here, this test's own node.
    let node = domain.node("stray").unwrap();
    let out = std::env::temp_dir().join(unique("stray-run"));
    let (code, stderr) = run_on_domain("configs/launch/stand.ron", &name, &out);
    drop(node);
    domain.remove_dead_nodes();
    let _ = domain.remove_global_segment();
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains("processes of no run hold its nodes") && stderr.contains("stray"),
        "{stderr}"
    );
    assert!(!out.exists(), "the refused run made its folder");
    assert!(
        leftover_files(&name).is_empty(),
        "{:?}",
        leftover_files(&name)
    );
}

#[test]
fn a_file_another_user_planted_in_the_domain_is_refused_before_the_run_starts() {
    if !root_user() {
        eprintln!("skipped: needs root to make a file of the user nobody");
        return;
    }
    let name = unique("planted");
    let planted = std::path::PathBuf::from(format!("/dev/shm/iox2_qv_{name}_planted"));
    std::fs::write(&planted, b"").unwrap();
    std::os::unix::fs::chown(&planted, Some(65534), Some(65534)).unwrap();
    let out = std::env::temp_dir().join(unique("planted-run"));
    let (code, stderr) = run_on_domain("configs/launch/stand.ron", &name, &out);
    std::fs::remove_file(&planted).unwrap();
    assert_eq!(code, Some(2), "{stderr}");
    assert!(
        stderr.contains(&planted.display().to_string())
            && stderr.contains("belongs to the user 65534"),
        "{stderr}"
    );
    assert!(!out.exists(), "the refused run made its folder");
}

#[test]
fn a_full_disk_ends_the_record_cleanly_and_the_run_says_what_was_not_written() {
    if !root_user() {
        eprintln!("skipped: needs root for a mount namespace of its own");
        return;
    }
    // The run's folder on a 5 MB tmpfs of the test's own (a private mount namespace): the
    // record fills it within seconds of the demo.
    let (_, domain, out) = run_command("configs/launch/demo.ron", "fulldisk");
    std::fs::create_dir_all(&out).unwrap();
    let script = format!(
        "mount -t tmpfs -o size=5m none {out} && {sup} run configs/launch/demo.ron --out {out}/run \
         --domain {domain} && {sup} repair {out}/run/run.mcap --out {out}.repaired.mcap",
        sup = supervisor().display(),
        out = out.display(),
    );
    let o = in_a_mount_namespace(&script);
    let stdout = String::from_utf8_lossy(&o.stdout);
    let stderr = String::from_utf8_lossy(&o.stderr);
    // The run completed through it; nothing panicked; the final lines say what is missing.
    assert!(o.status.success(), "{stdout}\n{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert!(stderr.contains("No space left on device"), "{stderr}");
    assert!(stdout.contains("completed"), "{stdout}");
    assert!(stdout.contains("run.mcap is incomplete"), "{stdout}");
    // The messages up to the last complete chunk are kept, in a file an indexed reader reads.
    assert!(
        stdout.contains("messages up to the last complete record"),
        "{stdout}"
    );
    let repaired = out.with_extension("repaired.mcap");
    let bytes = std::fs::read(&repaired).expect("the repaired file");
    let summary = mcap::Summary::read(&bytes)
        .expect("indexed")
        .expect("a summary");
    assert!(summary.stats.expect("statistics").message_count > 1000);
    let _ = std::fs::remove_file(&repaired);
    assert!(processes_of(&domain).is_empty());
    assert!(leftover_files(&domain).is_empty());
    let _ = std::fs::remove_dir_all(&out);
}

#[test]
fn a_file_size_limit_fails_the_run_at_its_start_and_the_next_run_removes_what_it_left() {
    // prlimit --fsize reaches the shared-memory segments: the sim's sensor segment cannot
    // grow, it exits while starting, and iceoryx2 leaves the segment it began, 0 bytes.
    let (_, domain, out) = run_command("configs/launch/stand.ron", "fsize");
    let o = std::process::Command::new("prlimit")
        .arg("--fsize=2000000")
        .arg(supervisor())
        .args([
            "run",
            "configs/launch/stand.ron",
            "--domain",
            &domain,
            "--out",
        ])
        .arg(&out)
        .current_dir(root())
        .output()
        .unwrap();
    let stderr = String::from_utf8_lossy(&o.stderr);
    assert_eq!(o.status.code(), Some(1), "{stderr}");
    assert!(stderr.contains("exited while starting"), "{stderr}");
    assert!(processes_of(&domain).is_empty());
    // The run's own account of what it left (read from its summary: another test's run may
    // already have swept the domain).
    let summary: serde_json::Value =
        serde_json::from_slice(&std::fs::read(out.join("summary.json")).expect("summary.json"))
            .expect("JSON");
    let left = summary["leftover_files"]
        .as_array()
        .expect("leftover_files");
    assert!(
        left.iter()
            .any(|f| f.as_str().is_some_and(|f| f.ends_with(".data"))),
        "the unfinished segment this test is about: {left:?}"
    );
    // What it left (a segment never finished, of no owner) is an abandoned domain's.
    assert_the_next_run_removes_what_was_left(&domain);
    let _ = std::fs::remove_dir_all(&out);
}
