//! The replay executor: one stage of a recorded lockstep run driven again from its record.
//! A [`Task`] gets its recorded inputs in order, and before the input of tick k the recorded
//! side inputs, controls and fault orders of ticks up to k (in lockstep nothing of a later
//! tick can have reached it: that needs the sim to have stepped past k, which needs this
//! stage's output of k); a wait of the task is served from the record, never from a clock.
//! Its outputs are then compared, bit for bit, with the ones the record holds of that
//! instance — its own stamp and compute time aside, which are the transport's and the
//! machine's. Unchanged, a stage reproduces its outputs exactly; changed (another config,
//! another build), the first difference says where it departs.

use std::collections::BTreeMap;
use std::path::Path;
use std::time::Instant;

use anyhow::{Context, Result, bail};
use node::commands::CommandPicker;
use node::{Driver, DriverSetup, Output, Received, SideInput, SideSample, Source, Task};
use shm_types::spec::WireType;
use shm_types::{
    Control, ControlLatch, FaultOrder, GroundTruth, Header, JointCommand, OperatorCommand,
    PlanSample, ProducerId, ProducerKind, Sample, SensorSample, ServiceNames, StateEstimate,
    TerrainPatch, WireBytes, WireEnum,
};

/// CDR's encapsulation header the recorder writes before a sample's bytes.
const CDR_LE: [u8; 4] = [0x00, 0x01, 0x00, 0x00];

/// A run's record: every message of the contract's topics, in file order.
pub struct Record {
    by_topic: BTreeMap<String, Vec<Vec<u8>>>,
}

/// The topic of a contract service in a record: its service name without the domain.
pub fn topic(names: &ServiceNames, service: &str) -> String {
    let prefix = names.service("");
    format!("/{}", service.strip_prefix(&prefix).unwrap_or(service))
}

impl Record {
    /// Reads `path` (an MCAP file the supervisor wrote; a run cut short reads up to its cut).
    pub fn open(path: &Path) -> Result<Self> {
        let bytes = std::fs::read(path).with_context(|| format!("reading {}", path.display()))?;
        let options = enumset::enum_set!(mcap::read::Options::IgnoreEndMagic);
        let stream = mcap::MessageStream::new_with_options(&bytes, options)
            .with_context(|| format!("{}: not an MCAP file", path.display()))?;
        let mut by_topic: BTreeMap<String, Vec<Vec<u8>>> = BTreeMap::new();
        for m in stream {
            let m = m.with_context(|| format!("{}: a damaged record", path.display()))?;
            by_topic
                .entry(m.channel.topic.clone())
                .or_default()
                .push(m.data.into_owned());
        }
        Ok(Self { by_topic })
    }

    /// The samples of `T` on `topic`, in file order: each checked as a port checks it (its
    /// size, its contract version, finite values), a refused one kept as the port's verdict.
    pub fn samples<T: WireBytes>(&self, topic: &str) -> Result<Vec<Received<T>>> {
        let Some(messages) = self.by_topic.get(topic) else {
            return Ok(Vec::new());
        };
        messages
            .iter()
            .enumerate()
            .map(|(i, m)| {
                let sample = m
                    .strip_prefix(&CDR_LE)
                    .and_then(T::from_wire_bytes)
                    .with_context(|| {
                        format!(
                            "{topic}: message {i} is not a {}",
                            std::any::type_name::<T>()
                        )
                    })?;
                Ok(Received::of(sample, None))
            })
            .collect()
    }

    /// The valid samples of `T` on `topic` from `producer`.
    pub fn valid_from<T: WireBytes>(&self, topic: &str, producer: ProducerId) -> Result<Vec<T>> {
        Ok(self
            .samples::<T>(topic)?
            .into_iter()
            .filter_map(Received::valid)
            .filter(|s| s.header().producer == producer)
            .collect())
    }
}

/// A recorded run's operator commands, in order (`supervisor run --operator-from`): `run` is the
/// run's folder or its run.mcap. One the ports would refuse is an error naming it.
pub fn operator_commands(run: &Path) -> Result<Vec<OperatorCommand>> {
    let path = if run.is_dir() {
        run.join("run.mcap")
    } else {
        run.to_owned()
    };
    let names = ServiceNames::new("replay");
    let topic = topic(&names, &names.operator());
    let record = Record::open(&path)?;
    record
        .samples::<OperatorCommand>(&topic)?
        .into_iter()
        .enumerate()
        .map(|(k, r)| match r {
            Received::Valid(c) if c.header.producer.kind == ProducerKind::Supervisor.to_wire() => {
                Ok(c)
            }
            _ => bail!(
                "{}: {topic}: message {k} is not a valid operator command",
                path.display()
            ),
        })
        .collect()
}

/// Where a replayed output first departs from the recorded one.
#[derive(Clone, Debug, PartialEq)]
pub struct Difference {
    /// The index of the output in the instance's stream, and its tick.
    pub index: usize,
    pub tick: u64,
    /// The first field that differs (`header.tick`, `position_m`), or what is missing.
    pub field: String,
}

/// What a replay found.
#[derive(Debug)]
pub struct Replayed<O> {
    /// The outputs the task made, in order (stamped with the recorded stamps where matched).
    pub outputs: Vec<O>,
    /// The instance's outputs in the record, in order.
    pub recorded: Vec<O>,
    /// `None`: every output equals the recorded one, bit for bit, and as many.
    pub first_difference: Option<Difference>,
}

/// Side samples of a record, delivered by tick.
struct Sides {
    truth: Vec<Received<GroundTruth>>,
    patches: Vec<Received<TerrainPatch>>,
    plans: Vec<Received<PlanSample>>,
    peers: Vec<Received<StateEstimate>>,
    controls: Vec<Received<Control>>,
    faults: Vec<Received<FaultOrder>>,
    operator: Vec<Received<OperatorCommand>>,
    /// The next of each not yet delivered.
    next: [usize; 7],
}

/// A sample's tick, if its header can be trusted.
fn tick_of<T: Sample>(r: &Received<T>) -> Option<u64> {
    r.done_tick()
}

impl Sides {
    fn load(record: &Record, names: &ServiceNames) -> Result<Self> {
        let t = |s: SideInput| topic(names, &s.service(names));
        Ok(Self {
            truth: record.samples(&t(SideInput::GroundTruth))?,
            patches: record.samples(&t(SideInput::TerrainPatch))?,
            plans: record.samples(&t(SideInput::Plans))?,
            peers: record.samples(&t(SideInput::PeerEstimates))?,
            controls: record.samples(&topic(names, &names.control()))?,
            faults: record.samples(&topic(names, &names.fault()))?,
            operator: record.samples(&t(SideInput::Operator))?,
            next: [0; 7],
        })
    }

    /// Delivers to `driver` what came up to tick `through` (all of it: `None`), or (`one`)
    /// just the next sample of the side inputs the task wants; whether anything was.
    fn deliver<T: Task>(
        &mut self,
        driver: &mut Driver<T>,
        through: Option<u64>,
        one: bool,
    ) -> bool {
        let due = |r: Option<u64>| through.is_none_or(|k| r.is_some_and(|t| t <= k));
        let mut any = false;
        macro_rules! each {
            ($i:expr, $list:expr, $wanted:expr, |$r:ident| $offer:expr) => {
                while $wanted && self.next[$i] < $list.len() && due(tick_of(&$list[self.next[$i]]))
                {
                    let $r = &$list[self.next[$i]];
                    self.next[$i] += 1;
                    $offer;
                    any = true;
                    if one {
                        return true;
                    }
                }
            };
        }
        each!(4, self.controls, true, |r| if let Received::Valid(c) = r {
            driver.offer_control(*c)
        });
        each!(5, self.faults, true, |r| if let Received::Valid(o) = r {
            driver.offer_fault(*o)
        });
        each!(0, self.truth, driver.wants(SideInput::GroundTruth), |r| {
            if let Received::Valid(t) = r {
                driver.offer_side(SideSample::GroundTruth(t))
            }
        });
        each!(
            1,
            self.patches,
            driver.wants(SideInput::TerrainPatch),
            |r| {
                if let Received::Valid(p) = r {
                    driver.offer_side(SideSample::TerrainPatch(p))
                }
            }
        );
        each!(2, self.plans, driver.wants(SideInput::Plans), |r| driver
            .offer_side(SideSample::Plan(r)));
        each!(3, self.peers, driver.wants(SideInput::PeerEstimates), |r| {
            if let Received::Valid(e) = r {
                driver.offer_side(SideSample::PeerEstimate(e))
            }
        });
        each!(6, self.operator, driver.wants(SideInput::Operator), |r| {
            if let Received::Valid(c) = r {
                driver.offer_side(SideSample::Operator(c))
            }
        });
        any
    }
}

/// Drives `task` (instance `instance` of its stage) from `record` and compares its outputs with
/// the recorded ones.
pub fn replay_task<T: Task>(record: &Record, task: T, instance: u32) -> Result<Replayed<T::Output>>
where
    T::Input: WireBytes,
    T::Output: WireBytes + WireType,
{
    let names = ServiceNames::new("replay");
    let (input_service, from) = names.input_of(T::KIND);
    let me = ProducerId::new(T::KIND, instance);
    let inputs: Vec<Received<T::Input>> = record
        .samples::<T::Input>(&topic(&names, &input_service))?
        .into_iter()
        .filter(|r| r.producer().is_none_or(|p| p.kind == from as u32))
        .collect();
    let output_topic = topic(&names, &names.output_of(T::KIND));
    let recorded: Vec<T::Output> = record.valid_from(&output_topic, me)?;
    let mut sides = Sides::load(record, &names)?;
    let setup = DriverSetup {
        me,
        standby: false,
        mode: node::ClockMode::Lockstep,
    };
    let mut driver = Driver::new(task, setup, Instant::now());
    let mut outputs = Vec::new();
    for input in inputs {
        if let Some(k) = input.done_tick() {
            sides.deliver(&mut driver, Some(k), false);
        }
        driver.offer_input(input);
        loop {
            let turn = driver.turn(Instant::now());
            outputs.extend(turn.sends.into_iter().filter_map(|s| match s.output {
                Output::Sample(o) => Some(o),
                Output::Withheld(_) => None,
            }));
            if !turn.blocked {
                break;
            }
            // A wait the record answers: the next sample it holds of what the task reads.
            if !sides.deliver(&mut driver, None, true) {
                let (awaits, tick) = turn.awaits;
                bail!(
                    "the {} waits for {} at tick {tick}, which the record does not hold",
                    T::KIND.process_name(),
                    awaits.service()
                );
            }
        }
    }
    let first_difference = compare(&mut outputs, &recorded);
    Ok(Replayed {
        outputs,
        recorded,
        first_difference,
    })
}

/// Compares `replayed` with `recorded` in order (each replayed output takes the recorded one's
/// stamp and compute time, the transport's and the machine's); the first difference.
pub fn compare<O: WireBytes + WireType>(replayed: &mut [O], recorded: &[O]) -> Option<Difference> {
    compare_with(replayed, recorded, |_, _| {})
}

/// [`compare`], `machine` copying the other fields that are the machine's, not the stage's
/// (the ground truth's `applied_at_ns`: when the step began).
pub fn compare_with<O: WireBytes + WireType>(
    replayed: &mut [O],
    recorded: &[O],
    machine: impl Fn(&mut O, &O),
) -> Option<Difference> {
    for (i, (r, o)) in replayed.iter_mut().zip(recorded).enumerate() {
        let h: &mut Header = r.header_mut();
        h.stamp_ns = o.header().stamp_ns;
        h.compute_ns = o.header().compute_ns;
        machine(r, o);
        if r.wire_bytes() != o.wire_bytes() {
            return Some(Difference {
                index: i,
                tick: o.header().tick,
                field: first_field(r.wire_bytes(), o.wire_bytes(), &O::layout()),
            });
        }
    }
    match replayed.len().cmp(&recorded.len()) {
        std::cmp::Ordering::Equal => None,
        std::cmp::Ordering::Less => Some(Difference {
            index: replayed.len(),
            tick: recorded[replayed.len()].header().tick,
            field: "(the replay made no more outputs)".into(),
        }),
        std::cmp::Ordering::Greater => Some(Difference {
            index: recorded.len(),
            tick: replayed[recorded.len()].header().tick,
            field: "(the record holds no more outputs)".into(),
        }),
    }
}

/// The name of the field holding the first byte where `a` and `b` differ, nested fields
/// dotted (`header.tick`).
fn first_field(a: &[u8], b: &[u8], layout: &shm_types::spec::TypeLayout) -> String {
    let Some(at) = a.iter().zip(b).position(|(x, y)| x != y) else {
        return "(their sizes)".into();
    };
    let layouts = shm_types::spec::layouts();
    let mut name = String::new();
    let (mut layout, mut offset) = (layout.clone(), 0);
    loop {
        let Some(f) = layout
            .fields
            .iter()
            .find(|f| at >= offset + f.offset && at < offset + f.offset + f.size)
        else {
            return name;
        };
        if !name.is_empty() {
            name.push('.');
        }
        name.push_str(f.name);
        match layouts.iter().find(|t| t.name == f.rust_type) {
            Some(nested) => {
                offset += f.offset;
                layout = nested.clone();
            }
            None => return name,
        }
    }
}

/// What a replayed source made, each stream against the record.
#[derive(Debug)]
pub struct ReplayedSource {
    pub truth: Replayed<GroundTruth>,
    pub sensors: Replayed<SensorSample>,
    pub patches: Replayed<TerrainPatch>,
}

/// Steps `source` (the sim) through the record's commands, tick by tick, as its process's
/// lockstep does (each tick's command picked as the process picks it, from the VMC instance
/// the recorded controls name), and compares what it sent with the record.
pub fn replay_source<S: Source>(record: &Record, mut source: S) -> Result<ReplayedSource> {
    let names = ServiceNames::new("replay");
    let me = ProducerId::new(ProducerKind::Sim, 0);
    let commands: Vec<Received<JointCommand>> = record
        .samples::<JointCommand>(&topic(&names, &names.command()))?
        .into_iter()
        .filter(|r| {
            r.producer()
                .is_none_or(|p| p.kind == ProducerKind::Vmc as u32)
        })
        .collect();
    let controls: Vec<Control> = record.valid_from(
        &topic(&names, &names.control()),
        ProducerId::new(ProducerKind::Supervisor, 0),
    )?;
    let mut picker = CommandPicker::new(source.torque_limits_nm());
    let mut latch = ControlLatch::default();
    let (mut next_command, mut next_control) = (0, 0);
    let (mut truth, mut sensors, mut patches) = (Vec::new(), Vec::new(), Vec::new());
    loop {
        let k = source.tick();
        let samples = source.samples()?;
        truth.push(samples.truth);
        sensors.push(samples.sensors);
        patches.extend(samples.patch.map(|p| *p));
        if k >= source.last_tick() {
            break;
        }
        while next_control < controls.len() && controls[next_control].header.tick <= k {
            latch.offer(controls[next_control]);
            next_control += 1;
        }
        let from = next_command;
        while next_command < commands.len()
            && commands[next_command].done_tick().is_none_or(|t| t <= k)
        {
            next_command += 1;
        }
        let active = latch.for_tick(k).active_vmc;
        let fresh = picker
            .for_tick(k, active, commands[from..next_command].iter().copied())
            .command;
        source.step(node::Command {
            fresh,
            late: None,
            step_at_ns: shm_types::monotonic_ns(),
        });
    }
    let t = |service: String| topic(&names, &service);
    let recorded_truth: Vec<GroundTruth> = record.valid_from(&t(names.ground_truth()), me)?;
    let recorded_sensors: Vec<SensorSample> = record.valid_from(&t(names.sensors()), me)?;
    let recorded_patches: Vec<TerrainPatch> = record.valid_from(&t(names.terrain_patch()), me)?;
    let truth_difference = compare_with(&mut truth, &recorded_truth, |r, o| {
        r.applied_at_ns = o.applied_at_ns;
    });
    Ok(ReplayedSource {
        truth: Replayed {
            first_difference: truth_difference,
            outputs: truth,
            recorded: recorded_truth,
        },
        sensors: Replayed {
            first_difference: compare(&mut sensors, &recorded_sensors),
            outputs: sensors,
            recorded: recorded_sensors,
        },
        patches: Replayed {
            first_difference: compare(&mut patches, &recorded_patches),
            outputs: patches,
            recorded: recorded_patches,
        },
    })
}
