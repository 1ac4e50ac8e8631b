//! A NaN or inf in an input sample never becomes a torque: a rogue publisher in the test injects
//! non-finite samples into a running stack over real shared memory; every one is rejected and
//! counted by each process that receives it, and the robot stands on.

use std::process::Stdio;
use std::time::{Duration, Instant};

use crate::common::*;
use runtime::iceoryx2::prelude::*;
use runtime::ports::Qos;
use runtime::{Domain, Inbox, Outbox, Received};
use shm_types::{
    Header, PlanSample, ProcessState, ProcessStatus, ProducerId, ProducerKind, SensorSample,
    StateEstimate, WireEnum,
};

const ESTIMATES: u64 = 3;
const SENSORS: u64 = 2;
const PLANS: u64 = 1;

#[test]
fn non_finite_samples_are_rejected_counted_and_never_become_torques() {
    let (mut cmd, domain_name, out) = run_command("configs/launch/stand.ron", "nan");
    let mut supervisor = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_until_the_run_answers(&domain_name, &mut supervisor);

    {
        let domain = Domain::new(&domain_name).unwrap();
        let names = domain.names();
        let node = domain.node("rogue").unwrap();
        let status = Inbox::<ProcessStatus>::new(&node, &names.status(), Qos::STATUS).unwrap();
        let waitset = runtime::waitset().unwrap();
        let _guard = runtime::attach(&waitset, &status).unwrap();
        let deadline = Instant::now() + Duration::from_secs(60);
        // Wait (on the status events, not on a clock) until the sim is cycling.
        let mut running = false;
        watch_status(&waitset, &status, deadline, |s| {
            running |= s.header.producer.kind == ProducerKind::Sim.to_wire()
                && s.state == ProcessState::Running.to_wire();
            running
                .then_some(())
                .ok_or("the stack never started".to_owned())
        });
        let me = ProducerId::new(ProducerKind::Unknown, 99);
        let estimates =
            Outbox::<StateEstimate>::new(&node, &names.estimate(), Qos::CONTROL, me).unwrap();
        let sensors =
            Outbox::<SensorSample>::new(&node, &names.sensors(), Qos::SENSORS, me).unwrap();
        let plans = Outbox::<PlanSample>::new(&node, &names.plan(), Qos::CONTROL, me).unwrap();
        for k in 0..ESTIMATES {
            let mut e = StateEstimate::default();
            e.joints.velocity_rad_s[k as usize] = f64::NAN;
            e.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
            estimates.publish(e).unwrap();
        }
        for _ in 0..SENSORS {
            let mut s = SensorSample::default();
            s.imu.angular_velocity_rad_s[2] = f64::INFINITY;
            sensors.publish(s).unwrap();
        }
        for _ in 0..PLANS {
            let p = PlanSample {
                forward_mps: f64::NAN,
                ..Default::default()
            };
            plans.publish(p).unwrap();
        }
        // Stay until every process has reported the rejections (its heartbeat carries the
        // counters): samples of a publisher that leaves may be dropped unread. Then leave before
        // the run ends, so the supervisor's clean-up sees only its own stack.
        let expected = [
            (ProducerKind::Estimator, SENSORS),
            (ProducerKind::Planner, ESTIMATES),
            (ProducerKind::Vmc, ESTIMATES + PLANS),
        ];
        let mut seen = [0u64; 3];
        watch_status(&waitset, &status, deadline, |s| {
            for (k, (kind, _)) in expected.iter().enumerate() {
                if s.header.producer.kind == kind.to_wire() {
                    seen[k] = seen[k].max(s.rejected_samples);
                }
            }
            let done = seen.iter().zip(&expected).all(|(s, (_, n))| s >= n);
            done.then_some(())
                .ok_or(format!("rejections reported so far: {seen:?}"))
        });
    }

    let result = supervisor.wait_with_output().unwrap();
    assert!(
        result.status.success(),
        "{}",
        String::from_utf8_lossy(&result.stderr)
    );
    let run = Run {
        domain: domain_name,
        out,
        output: result,
    };
    let s = run.summary();
    assert!(!s.fell);
    let rejected = |p: &str| s.process_counters[p].rejected_samples;
    assert_eq!(
        rejected("estimator"),
        SENSORS,
        "estimator: the inf sensor samples"
    );
    assert_eq!(rejected("planner"), ESTIMATES, "planner: the NaN estimates");
    assert_eq!(
        rejected("vmc"),
        ESTIMATES + PLANS,
        "vmc: the NaN estimates and plan"
    );
    assert_eq!(s.rejected_samples, SENSORS + 2 * ESTIMATES + PLANS);
    // Every applied torque of the run is finite.
    let trace = String::from_utf8(run.truth()).unwrap();
    let header: Vec<&str> = trace.lines().next().unwrap().split(',').collect();
    let tau: Vec<usize> = (0..header.len())
        .filter(|&i| header[i].starts_with("tau"))
        .collect();
    assert_eq!(tau.len(), 12);
    for line in trace.lines().skip(1) {
        let cols: Vec<&str> = line.split(',').collect();
        for &i in &tau {
            let v: f64 = cols[i].parse().unwrap();
            assert!(v.is_finite(), "non-finite torque in {line}");
        }
    }
    assert_clean(&run);
}

/// Feeds every status sample to `check` until it says done (`Ok`); fails with its last message
/// after `deadline`.
fn watch_status(
    waitset: &WaitSet<ipc::Service>,
    status: &Inbox<ProcessStatus>,
    deadline: Instant,
    mut check: impl FnMut(&ProcessStatus) -> Result<(), String>,
) {
    let mut last = "no status yet".to_owned();
    loop {
        assert!(Instant::now() < deadline, "{last}");
        waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                Duration::from_secs(1),
            )
            .unwrap();
        status.clear_events();
        while let Some(r) = status.receive().unwrap() {
            if let Received::Valid(s) = r {
                match check(&s) {
                    Ok(()) => return,
                    Err(why) => last = why,
                }
            }
        }
    }
}

/// Publishes forged samples of every service the stack reads, each claiming the producer that
/// service trusts (the right kind, instance 0 or another), in bursts while the sim goes from 1 s
/// to 15 s; returns the bursts sent.
fn forge_until(domain_name: &str, until_s: f64) -> u32 {
    use shm_types::{Control, FaultOrder, JointCommand, LockstepRelease, Provenance};
    let domain = Domain::new(domain_name).unwrap();
    let names = domain.names();
    let node = domain.node("rogue").unwrap();
    let status = Inbox::<ProcessStatus>::new(&node, &names.status(), Qos::STATUS).unwrap();
    let waitset = runtime::waitset().unwrap();
    let _guard = runtime::attach(&waitset, &status).unwrap();
    let id = |kind, instance| ProducerId::new(kind, instance);
    let commands = Outbox::<JointCommand>::new(
        &node,
        &names.command(),
        Qos::CONTROL,
        id(ProducerKind::Vmc, 0),
    )
    .unwrap();
    let standby_commands = Outbox::<JointCommand>::new(
        &node,
        &names.command(),
        Qos::CONTROL,
        id(ProducerKind::Vmc, 7),
    )
    .unwrap();
    let plans = Outbox::<PlanSample>::new(
        &node,
        &names.plan(),
        Qos::CONTROL,
        id(ProducerKind::Planner, 0),
    )
    .unwrap();
    let sensors = Outbox::<SensorSample>::new(
        &node,
        &names.sensors(),
        Qos::SENSORS,
        id(ProducerKind::Sim, 0),
    )
    .unwrap();

    let statuses = Outbox::<ProcessStatus>::new(
        &node,
        &names.status(),
        Qos::STATUS,
        id(ProducerKind::Sim, 0),
    )
    .unwrap();
    let deadline = Instant::now() + Duration::from_secs(120);
    let (mut next_s, mut bursts) = (1.0, 0);
    watch_status(&waitset, &status, deadline, |s| {
        let t = s.header.sim_time_s;
        if s.header.producer.kind != ProducerKind::Sim.to_wire() || t < next_s {
            return Err(format!("the sim at {t} s"));
        }
        if bursts == 0 {
            // The supervisor's own services take one publisher, the supervisor's (open once
            // the run is under way): a stray process cannot even open one more (the
            // contract's QoS caps each service at what the graph needs).
            let sup = id(ProducerKind::Supervisor, 0);
            let capped = [
                Outbox::<Control>::new(&node, &names.control(), Qos::CONTROL, sup).map(drop),
                Outbox::<FaultOrder>::new(&node, &names.fault(), Qos::CONTROL, sup).map(drop),
                Outbox::<LockstepRelease>::new(&node, &names.lockstep(), Qos::CONTROL, sup)
                    .map(drop),
            ];
            for opened in capped {
                let e = format!(
                    "{:#}",
                    opened.expect_err("a stray supervisor publisher opened")
                );
                assert!(e.contains("ExceedsMaxSupportedPublishers"), "{e}");
            }
        }
        next_s = t + 1.0;
        bursts += 1;
        let tick = s.header.tick;
        let header = |k: u64| {
            Header::new(
                k,
                k as f64 * 0.001,
                ProducerId::default(),
                Provenance::default(),
            )
        };
        for k in tick + 1..tick + 20 {
            let mut c = JointCommand {
                header: header(k),
                mode: shm_types::ControlMode::Vmc.to_wire(),
                ..Default::default()
            };
            c.torque_nm = [
                33.0, -33.0, 33.0, -33.0, 33.0, -33.0, 33.0, -33.0, 33.0, -33.0, 33.0, -33.0,
            ];
            commands.publish(c).unwrap();
            standby_commands.publish(c).unwrap();
            plans
                .publish(PlanSample {
                    header: Header {
                        next_tick: k + 5,
                        ..header(k)
                    },
                    gait: shm_types::Gait::Trot.to_wire(),
                    forward_mps: 1.0,
                    height_m: 0.27,
                    step_height_m: 0.06,
                    stance_s: 0.25,
                    swing_s: 0.25,
                    valid_for_s: 10.0,
                    ..Default::default()
                })
                .unwrap();
        }
        let mut ahead = SensorSample {
            header: header(tick + 1000),
            ..Default::default()
        };
        ahead.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
        sensors.publish(ahead).unwrap();
        statuses
            .publish(ProcessStatus {
                header: header(tick),
                state: ProcessState::Finished.to_wire(),
                rejected_samples: 11_000_000_000_000,
                ..Default::default()
            })
            .unwrap();
        (t >= until_s)
            .then_some(())
            .ok_or(format!("the sim at {t} s"))
    });
    bursts
}

#[test]
fn a_rogue_publisher_of_every_service_changes_nothing_and_is_counted() {
    // The adversary, in the test's own process (not the supervisor's child): commands
    // of ±33 N·m as the VMC (instance 0 and 7), plans at 1 m/s as the planner, sensors 1 000
    // ticks ahead as the sim, and a sim's status saying Finished with 1.1e13 rejected samples;
    // a Control, a FaultOrder and a clock gate it cannot even open (checked in forge_until).
    // Lockstep: the trace is the clean run's, byte for byte.
    let launch = "configs/launch/trot_forward_0_1.ron";
    let (reference, (run, bursts)) = std::thread::scope(|s| {
        let reference = s.spawn(|| run_launch(launch, "clean", &[]));
        let (mut cmd, domain, out) = run_command(launch, "forged");
        let mut supervisor = cmd
            .stdout(Stdio::null())
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_until_the_run_answers(&domain, &mut supervisor);
        let bursts = forge_until(&domain, 15.0);
        let output = supervisor.wait_with_output().unwrap();
        (
            reference.join().unwrap(),
            (
                Run {
                    domain,
                    out,
                    output,
                },
                bursts,
            ),
        )
    });
    assert!(bursts >= 10, "{bursts} bursts");
    for r in [&reference, &run] {
        assert!(r.output.status.success(), "{}", r.stderr());
    }
    assert!(
        reference.truth() == run.truth(),
        "the forged samples changed the trace"
    );
    let s = run.summary();
    assert!(!s.fell);
    assert_eq!(s.supervisor.commands_seen, s.ticks + 1);
    assert!(s.supervisor.faults.is_empty(), "{:?}", s.supervisor.faults);
    assert!(
        s.rejected_samples < 1_000_000,
        "a forged status counted: {}",
        s.rejected_samples
    );
    let rogue = &s.supervisor.rogue_samples;
    for service in ["vmc/command", "planner/plan", "sim/sensors", "status"] {
        assert!(
            rogue.get(service).is_some_and(|n| *n > 0),
            "{service}: {rogue:?}"
        );
    }
    assert_eq!(
        rogue["vmc/command"],
        2 * 19 * u64::from(bursts),
        "{rogue:?}"
    );
    let said: Vec<_> = run
        .events()
        .into_iter()
        .filter_map(|e| match e.event {
            Event::RogueSample {
                service, injected, ..
            } => Some((service, injected)),
            _ => None,
        })
        .collect();
    // One line per rogue port: two of commands, one of each other service watched.
    assert_eq!(
        said.iter().filter(|(s, _)| s == "vmc/command").count(),
        2,
        "{said:?}"
    );
    assert!(said.iter().all(|(_, injected)| !injected), "{said:?}");
    assert_clean(&run);
}
