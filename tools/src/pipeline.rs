//! `supervisor bench-pipeline`: the latency of the stack set against what the machine can do at
//! best, in one run —
//! 1. the raw iceoryx2 hop between two bare processes, woken the way the stack's processes are
//!    (a WaitSet on the event companion of a sample service), paced at the control rate;
//! 2. the full stack's hops in real time (a `supervisor run` of the benchmark launch file);
//! 3. the same pipeline in one process over crossbeam channels (no IPC): the simulator, the
//!    estimator and the VMC libraries on three threads.
//!
//! Printed as a table with ratios; not a test (wall-clock figures of a noisy machine).

use std::path::PathBuf;
use std::process::Command;
use std::time::{Duration, Instant};

use anyhow::{Context, Result, anyhow};
use hdrhistogram::Histogram;
use runtime::iceoryx2::prelude::*;
use runtime::ports::Qos;
use runtime::{Domain, Inbox, Outbox, Received};
use shm_types::{ProducerId, ProducerKind, Provenance, SensorSample, monotonic_ns};

use crate::{BenchArgs, EchoArgs};
use supervisor::RunArgs;

/// Priority and CPUs of the raw hop's two processes (as the stack's control chain).
const RT_PRIORITY: u8 = 80;

fn hist() -> Histogram<u64> {
    Histogram::new_with_bounds(1, 10_000_000_000, 3).expect("valid histogram bounds")
}

fn us(h: &Histogram<u64>, q: f64) -> f64 {
    h.value_at_quantile(q) as f64 / 1e3
}

fn realtime(cpu: usize) {
    let args = runtime::ProcessArgs {
        domain: String::new(),
        robot: PathBuf::new(),
        scenario: PathBuf::new(),
        mode: runtime::ClockMode::Realtime,
        instance: 0,
        rt_priority: Some(RT_PRIORITY),
        cpu: Some(cpu),
        lock_memory: true,
    };
    for w in runtime::realtime::apply(&args) {
        eprintln!("bench-pipeline: {w}");
    }
}

/// The echo end of the raw hop: every ping is published back as a pong at once.
pub fn run_echo(args: &EchoArgs) -> Result<()> {
    realtime(1);
    let domain = Domain::new(&args.domain)?;
    let node = domain.node("echo")?;
    let names = domain.names();
    let me = ProducerId::new(ProducerKind::Estimator, 0);
    let ping =
        Inbox::<SensorSample>::new(&node, &format!("{}/ping", names.domain()), Qos::CONTROL)?;
    let pong =
        Outbox::<SensorSample>::new(&node, &format!("{}/pong", names.domain()), Qos::CONTROL, me)?;
    let waitset = runtime::waitset()?;
    let _g = runtime::attach(&waitset, &ping)?;
    let mut n = 0;
    while n < args.count {
        let r = waitset
            .wait_and_process_once_with_timeout(
                |_| CallbackProgression::Continue,
                runtime::WAIT_SLICE,
            )
            .map_err(|e| anyhow!("{e:?}"))?;
        if matches!(
            r,
            runtime::iceoryx2::waitset::WaitSetRunResult::TerminationRequest
        ) {
            break;
        }
        ping.clear_events();
        while let Some(Received::Valid(mut s)) = ping.receive()? {
            s.header.inputs.sensor_stamp_ns = s.header.stamp_ns;
            pong.publish(s)?;
            n += 1;
        }
    }
    Ok(())
}

/// (1): pings at `rate_hz`, one-way hop from the stamps (ping publish → pong publish, the echo
/// publishing at once on its wake-up).
fn raw_hop(args: &BenchArgs) -> Result<Histogram<u64>> {
    let name = format!("bench{}", std::process::id());
    let domain = Domain::new(&name)?;
    let node = domain.node("bench")?;
    let me = ProducerId::new(ProducerKind::Sim, 0);
    let ping = Outbox::<SensorSample>::new(&node, &format!("{name}/ping"), Qos::CONTROL, me)?;
    let pong = Inbox::<SensorSample>::new(&node, &format!("{name}/pong"), Qos::CONTROL)?;
    let mut child = Command::new(std::env::current_exe()?)
        .args(["bench-echo", "--domain", &name, "--count"])
        .arg(args.samples.to_string())
        .spawn()
        .context("starting the echo process")?;
    let waitset = runtime::waitset()?;
    let _g = runtime::attach(&waitset, &pong)?;
    realtime(0);
    let period = Duration::from_secs_f64(1.0 / args.rate_hz);
    let mut h = hist();
    let mut next = Instant::now() + Duration::from_millis(200);
    let mut sent = 0;
    let deadline = Instant::now() + Duration::from_secs(30) + period * args.samples as u32;
    let mut sample = SensorSample::default();
    sample.imu.orientation_wxyz = [1.0, 0.0, 0.0, 0.0];
    while (h.len() as usize) < args.samples && Instant::now() < deadline {
        if sent < args.samples && Instant::now() >= next {
            sample.header = ping.header(sent as u64, 0.0, Provenance::default());
            ping.publish(sample)?;
            sent += 1;
            next += period;
        }
        let wait = next
            .saturating_duration_since(Instant::now())
            .min(runtime::WAIT_SLICE);
        waitset
            .wait_and_process_once_with_timeout(|_| CallbackProgression::Continue, wait)
            .map_err(|e| anyhow!("{e:?}"))?;
        pong.clear_events();
        while let Some(Received::Valid(p)) = pong.receive()? {
            let hop = p
                .header
                .stamp_ns
                .saturating_sub(p.header.inputs.sensor_stamp_ns);
            h.saturating_record(hop.max(1));
        }
    }
    let _ = child.kill();
    let _ = child.wait();
    drop(_g);
    drop(waitset);
    drop((ping, pong, node));
    domain.remove_dead_nodes();
    let _ = domain.remove_global_segment();
    Ok(h)
}

/// (3): the sim, estimator and VMC libraries on three threads over crossbeam channels, the sim
/// paced at the scenario's rate: sensor → estimate → command hops.
fn in_process(
    args: &BenchArgs,
    launch: &supervisor::launch::Launch,
) -> Result<[Histogram<u64>; 3]> {
    use crossbeam::channel::bounded;
    let scenario = launch.scenario.clone();
    let robot = launch.robot.clone();
    let cfg = |name: &str| {
        launch
            .processes
            .iter()
            .find(|p| p.spec.name == name)
            .and_then(|p| p.config.clone())
            .with_context(|| format!("the benchmark launch file has no {name} config"))
    };
    let est_cfg = estimator::EstimatorConfig::load(&cfg("estimator")?)?;
    let vmc_cfg = vmc::VmcConfig::load(&cfg("vmc")?)?;
    let plan_cfg = planner::PlannerConfig::load(&cfg("planner")?)?;
    let ticks = args.samples as u64;
    let (to_est, est_in) = bounded::<(SensorSample, u64)>(16);
    let (to_vmc, vmc_in) = bounded::<(shm_types::StateEstimate, u64, u64)>(16);
    let (to_sim, sim_in) = bounded::<([f64; shm_types::NUM_JOINTS], u64, u64, u64)>(16);
    let est_robot = robot.clone();
    let start_xy = scenario.initial.xy_m;
    let estimator = std::thread::spawn(move || {
        realtime(1);
        let mut est = estimator::Estimator::new(est_cfg, &est_robot, start_xy);
        for (s, sensor_ns) in est_in {
            let e = est.update(&s);
            if to_vmc.send((e, sensor_ns, monotonic_ns())).is_err() {
                break;
            }
        }
    });
    let vmc_robot = robot.clone();
    let vmc_scenario = scenario.clone();
    let controller = std::thread::spawn(move || {
        realtime(1);
        let mut c = vmc::Controller::new(vmc_cfg, &vmc_robot);
        let mut planner = planner::Planner::new(plan_cfg, &vmc_scenario);
        let mut plan = None;
        for (e, sensor_ns, est_ns) in vmc_in {
            if plan.is_none() || e.header.tick.is_multiple_of(5) {
                plan = Some(planner.plan(&vmc_scenario, &e, e.header.sim_time_s));
            }
            let (_, tau) = c.update(&e, plan.as_ref());
            if to_sim
                .send((tau, sensor_ns, est_ns, monotonic_ns()))
                .is_err()
            {
                break;
            }
        }
    });
    realtime(0);
    let mut sim = sim::Simulation::new(&robot, &scenario);
    let mut hops = [hist(), hist(), hist()];
    let period = Duration::from_secs_f64(scenario.sim.dt_s);
    let mut next = Instant::now();
    let mut torques = None;
    for k in 0..ticks {
        let truth = sim.ground_truth();
        let mut s = sim.sensors(&truth);
        s.header.tick = k;
        s.header.sim_time_s = sim.time_s();
        to_est.send((s, monotonic_ns()))?;
        next += period;
        std::thread::sleep(next.saturating_duration_since(Instant::now()));
        while let Ok((tau, sensor_ns, est_ns, cmd_ns)) = sim_in.try_recv() {
            hops[0].saturating_record(est_ns.saturating_sub(sensor_ns).max(1));
            hops[1].saturating_record(cmd_ns.saturating_sub(est_ns).max(1));
            hops[2].saturating_record(cmd_ns.saturating_sub(sensor_ns).max(1));
            torques = Some(tau);
        }
        let input = torques.map_or(sim::StepInput::Watchdog, sim::StepInput::Torques);
        sim.step(input, false);
    }
    drop(to_est);
    let _ = estimator.join();
    let _ = controller.join();
    Ok(hops)
}

/// `supervisor bench-pipeline`.
pub fn run(args: &BenchArgs) -> Result<()> {
    let bin_dir = std::env::current_exe()?
        .parent()
        .map(PathBuf::from)
        .context("the supervisor's folder")?;
    let launch = supervisor::launch::Launch::load(&args.launch, &bin_dir)?;
    eprintln!(
        "bench-pipeline: (1) raw iceoryx2 hop, {} pings at {} Hz",
        args.samples, args.rate_hz
    );
    let raw = raw_hop(args)?;
    eprintln!(
        "bench-pipeline: (3) in-process crossbeam pipeline, {} ticks",
        args.samples
    );
    let inproc = in_process(args, &launch)?;
    eprintln!("bench-pipeline: (2) the stack, {}", args.launch.display());
    let out = std::env::temp_dir().join(format!("qv-bench-pipeline-{}", std::process::id()));
    let code = crate::run(RunArgs {
        launch: args.launch.clone(),
        out: Some(out.clone()),
        mode: Some(runtime::ClockMode::Realtime),
        domain: None,
        bin_dir: None,
        in_process: false,
        foxglove: None,
        foxglove_wait: false,
        pace: None,
        operator_from: None,
        check: false,
    });
    let text = std::fs::read_to_string(out.join("summary.json"))
        .with_context(|| format!("the stack's run wrote no summary ({code:?})"))?;
    let s: serde_json::Value = serde_json::from_str(&text)?;
    let stack = |hop: &str, q: &str| s["latency_us"][hop][q].as_f64().unwrap_or(f64::NAN);
    println!("| | p50 µs | p99 µs | p99.9 µs | max µs |");
    println!("| --- | --- | --- | --- | --- |");
    let row = |name: &str, h: &Histogram<u64>| {
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} | {:.1} |",
            us(h, 0.5),
            us(h, 0.99),
            us(h, 0.999),
            h.max() as f64 / 1e3
        );
    };
    row("(1) raw iceoryx2 hop, two bare processes", &raw);
    for (name, hop) in [
        ("(2) stack sensor → estimate", "sensor_to_estimate"),
        ("(2) stack estimate → command", "estimate_to_command"),
        ("(2) stack sensor → command", "sensor_to_command"),
        (
            "(2) stack command → applied (waits for the next period)",
            "command_to_applied",
        ),
    ] {
        println!(
            "| {name} | {:.1} | {:.1} | {:.1} | {:.1} |",
            stack(hop, "p50"),
            stack(hop, "p99"),
            stack(hop, "p999"),
            stack(hop, "max")
        );
    }
    row("(3) in-process sensor → estimate", &inproc[0]);
    row("(3) in-process estimate → command", &inproc[1]);
    row("(3) in-process sensor → command", &inproc[2]);
    let e2e = stack("sensor_to_command", "p99");
    let floor2 = 2.0 * us(&raw, 0.99);
    let floor3 = 3.0 * us(&raw, 0.99);
    println!();
    println!(
        "stack sensor → command p99 {e2e:.1} µs = {:.2} × two raw hops' p99 ({floor2:.1} µs), {:.2} × three ({floor3:.1} µs); {:.2} × the in-process pipeline's p99 ({:.1} µs)",
        e2e / floor2,
        e2e / floor3,
        e2e / us(&inproc[2], 0.99),
        us(&inproc[2], 0.99)
    );
    println!("stack run: {}", out.join("summary.json").display());
    Ok(())
}
