//! The run's record of the ground truth: every sample into `truth.csv` ([`TruthCsv`]), and
//! the figures of `summary.json` computed from them ([`TruthMeter`]), apart.

pub use results::Stats;
use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::Path;

use anyhow::{Context, Result};
use serde::Serialize;
use shm_types::{GroundTruth, NUM_JOINTS, roll_pitch_yaw};

use crate::meters::{Locomotion, LocomotionMeter, SeriesRow};

/// The trunk over time, for `supervisor report`.
pub const SERIES_FILE: &str = "series.csv";
/// The scenario's reference path (a path-following scenario's), for the report's path panel.
pub const PATH_FILE: &str = "path.csv";
/// The reference path's sample spacing in [`PATH_FILE`], m.
const PATH_STEP_M: f64 = 0.05;

/// Beyond this |roll| or |pitch| the robot has fallen, rad.
const FALL_TILT_RAD: f64 = 0.8;

#[derive(Clone, Copy, Debug, Default)]
struct Accumulator {
    n: u64,
    sum: f64,
    min: f64,
    max: f64,
}

impl Accumulator {
    fn add(&mut self, v: f64) {
        if self.n == 0 {
            self.min = v;
            self.max = v;
        }
        self.n += 1;
        self.sum += v;
        self.min = self.min.min(v);
        self.max = self.max.max(v);
    }

    fn stats(&self) -> Option<Stats> {
        (self.n > 0).then(|| Stats {
            min: self.min,
            mean: self.sum / self.n as f64,
            max: self.max,
        })
    }
}

/// `truth.csv`: every ground-truth sample, one line each. Only writes: what the run measured
/// comes from [`TruthMeter`], so a failed write changes no figure and no verdict.
pub struct TruthCsv {
    csv: BufWriter<File>,
}

/// The file's name in the run folder.
pub const TRUTH_FILE: &str = "truth.csv";

impl TruthCsv {
    pub fn create(dir: &Path) -> Result<Self> {
        let path = dir.join(TRUTH_FILE);
        let file = File::create(&path).with_context(|| format!("creating {}", path.display()))?;
        let mut csv = BufWriter::new(file);
        write!(
            csv,
            "tick,sim_time_s,x_m,y_m,z_m,qw,qx,qy,qz,vx_mps,vy_mps,vz_mps,wx_rad_s,wy_rad_s,wz_rad_s"
        )?;
        for k in 0..NUM_JOINTS {
            write!(csv, ",q{k}_rad")?;
        }
        for k in 0..NUM_JOINTS {
            write!(csv, ",qd{k}_rad_s")?;
        }
        for k in 0..NUM_JOINTS {
            write!(csv, ",tau{k}_nm")?;
        }
        writeln!(csv, ",flags")?;
        Ok(Self { csv })
    }

    /// Writes one sample.
    pub fn add(&mut self, s: &GroundTruth) -> std::io::Result<()> {
        let p = s.trunk_position_m;
        let q = s.trunk_orientation_wxyz;
        let v = s.trunk_linear_velocity_mps;
        let w = s.trunk_angular_velocity_rad_s;
        // Every value in its shortest round-trip form (zmij: std's formatting of ~50 floats a
        // tick was a tenth of the in-process runner's time).
        write!(self.csv, "{}", s.header.tick)?;
        let mut buf = zmij::Buffer::new();
        for x in [s.header.sim_time_s]
            .iter()
            .chain(&p)
            .chain(&q)
            .chain(&v)
            .chain(&w)
            .chain(&s.joints.position_rad)
            .chain(&s.joints.velocity_rad_s)
            .chain(&s.joints.torque_nm)
        {
            self.csv.write_all(b",")?;
            self.csv.write_all(buf.format(*x).as_bytes())?;
        }
        writeln!(self.csv, ",{}", s.flags)
    }

    pub fn finish(mut self) -> std::io::Result<()> {
        self.csv.flush()
    }
}

/// What the ground truth says about a run: the fall verdict, the trunk's height, samples lost,
/// the locomotion figures.
pub struct TruthMeter {
    nominal_height_m: f64,
    settle_s: f64,
    height: Accumulator,
    fell: bool,
    fell_at_s: Option<f64>,
    samples: u64,
    lost: u64,
    last: Option<GroundTruth>,
    locomotion: LocomotionMeter,
}

impl TruthMeter {
    /// Heights are judged against `nominal_height_m`, figures are taken after `settle_s`.
    pub fn new(nominal_height_m: f64, settle_s: f64, locomotion: LocomotionMeter) -> Self {
        Self {
            nominal_height_m,
            settle_s,
            height: Accumulator::default(),
            fell: false,
            fell_at_s: None,
            samples: 0,
            lost: 0,
            last: None,
            locomotion,
        }
    }

    /// Adds one sample (in tick order); a gap in ticks is counted as lost samples. `false`
    /// for a sample of a tick already seen (not to be recorded again).
    pub fn add(&mut self, s: &GroundTruth) -> bool {
        let tick = s.header.tick;
        if let Some(last) = self.last.map(|l| l.header.tick) {
            if tick <= last {
                return false;
            }
            self.lost += tick - last - 1;
        }
        self.samples += 1;
        let t = s.header.sim_time_s;
        let height = s.trunk_position_m[2] - s.terrain_height_m;
        let [roll, pitch, _] = roll_pitch_yaw(&s.trunk_orientation_wxyz);
        if (height < self.nominal_height_m / 2.0
            || roll.abs() > FALL_TILT_RAD
            || pitch.abs() > FALL_TILT_RAD)
            && !self.fell
        {
            self.fell = true;
            self.fell_at_s = Some(t);
        }
        if t >= self.settle_s {
            self.height.add(height);
        }
        self.last = Some(*s);
        self.locomotion.add(s);
        true
    }

    /// The trunk over time (every [`crate::meters::SERIES_PERIOD_S`]) as `series.csv`.
    pub fn write_series(&self, dir: &Path) -> Result<()> {
        let path = dir.join(SERIES_FILE);
        let mut series = BufWriter::new(
            File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        writeln!(series, "{}", SeriesRow::CSV_HEADER)?;
        for row in self.locomotion.series() {
            writeln!(series, "{}", row.csv())?;
        }
        series
            .flush()
            .with_context(|| format!("writing {}", path.display()))
    }

    /// The scenario's reference path as `path.csv` (x, y every [`PATH_STEP_M`]); nothing for
    /// a scenario without one.
    pub fn write_path(&self, dir: &Path) -> Result<()> {
        let Some(spec) = self.locomotion.scenario().path.as_ref() else {
            return Ok(());
        };
        let reference = scenario::Path::new(spec);
        let path = dir.join(PATH_FILE);
        let mut out = BufWriter::new(
            File::create(&path).with_context(|| format!("creating {}", path.display()))?,
        );
        writeln!(out, "arc_m,x_m,y_m")?;
        let n = (reference.length_m() / PATH_STEP_M).ceil() as usize;
        for k in 0..=n {
            let arc = (k as f64 * PATH_STEP_M).min(reference.length_m());
            let [x, y] = reference.at(arc).position_m;
            writeln!(out, "{arc:.3},{x:.5},{y:.5}")?;
        }
        out.flush()
            .with_context(|| format!("writing {}", path.display()))
    }

    pub fn finish(self) -> RecordFigures {
        RecordFigures {
            fell: self.fell,
            fell_at_s: self.fell_at_s,
            trunk_height_m: self.height.stats(),
            truth_samples: self.samples,
            truth_samples_lost: self.lost,
            late_commands: self.last.map_or(0, |l| l.late_commands),
            watchdog_ticks: self.last.map_or(0, |l| l.watchdog_ticks),
            locomotion: self.locomotion.finish(),
        }
    }
}

/// What the ground truth says about a run.
#[derive(Clone, Debug, Serialize)]
pub struct RecordFigures {
    pub fell: bool,
    pub fell_at_s: Option<f64>,
    /// Trunk height above the terrain after settling, m.
    pub trunk_height_m: Option<Stats>,
    pub truth_samples: u64,
    pub truth_samples_lost: u64,
    pub late_commands: u64,
    pub watchdog_ticks: u64,
    pub locomotion: Option<Locomotion>,
}
