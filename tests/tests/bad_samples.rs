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
    PlanSample, ProcessState, ProcessStatus, ProducerId, ProducerKind, SensorSample, StateEstimate,
    WireEnum,
};

const ESTIMATES: u64 = 3;
const SENSORS: u64 = 2;
const PLANS: u64 = 1;

#[test]
fn non_finite_samples_are_rejected_counted_and_never_become_torques() {
    let (mut cmd, domain_name, out) = run_command("configs/launch/stand.ron", "nan");
    let supervisor = cmd
        .stdout(Stdio::null())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();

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
