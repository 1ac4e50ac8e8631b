//! Paths the planner follows: a line, a circular arc, the paper's sine y = A sin(2π x / λ), or
//! waypoints; all become one polyline with arc length, heading and curvature.

use serde::Deserialize;

/// Polyline resolution, m.
const STEP_M: f64 = 0.01;

/// A path's shape.
#[derive(Clone, Debug, Deserialize, PartialEq)]
pub enum Curve {
    Line {
        from_m: [f64; 2],
        to_m: [f64; 2],
    },
    /// Counter-clockwise for `end_angle_rad` > `start_angle_rad`.
    Arc {
        center_m: [f64; 2],
        radius_m: f64,
        start_angle_rad: f64,
        end_angle_rad: f64,
    },
    /// y = y0 + A sin(2π (x − x0) / λ) from x0 to `x_end_m`.
    Sine {
        origin_m: [f64; 2],
        amplitude_m: f64,
        wavelength_m: f64,
        x_end_m: f64,
    },
    Waypoints(Vec<[f64; 2]>),
}

impl Curve {
    /// An upper bound of the curve's length, m: the path is sampled every centimetre, so a
    /// scenario's path is bounded by it before it is made.
    pub fn length_bound_m(&self) -> f64 {
        let dist =
            |a: [f64; 2], b: [f64; 2]| ((a[0] - b[0]).powi(2) + (a[1] - b[1]).powi(2)).sqrt();
        match self {
            Curve::Line { from_m, to_m } => dist(*from_m, *to_m),
            Curve::Arc {
                radius_m,
                start_angle_rad,
                end_angle_rad,
                ..
            } => radius_m * (end_angle_rad - start_angle_rad).abs(),
            // Each wavelength climbs and falls the amplitude twice.
            Curve::Sine {
                origin_m,
                amplitude_m,
                wavelength_m,
                x_end_m,
            } => (x_end_m - origin_m[0]).abs() * (1.0 + 4.0 * amplitude_m.abs() / wavelength_m),
            Curve::Waypoints(w) => w.windows(2).map(|p| dist(p[0], p[1])).sum(),
        }
    }
}

/// How the desired point moves along the path.
#[derive(Clone, Copy, Debug, Deserialize, PartialEq, Eq, Default)]
pub enum TimeLaw {
    /// At `speed_mps` along the path.
    #[default]
    AlongPath,
    /// At `speed_mps` along world x (the paper's x = 0.1 (t − 6)).
    AlongX,
}

/// A path to follow from a time on.
#[derive(Clone, Debug, Deserialize, PartialEq)]
#[serde(deny_unknown_fields)]
pub struct PathSpec {
    /// When the desired point starts moving, s.
    pub start_s: f64,
    pub speed_mps: f64,
    #[serde(default)]
    pub time_law: TimeLaw,
    pub curve: Curve,
}

/// A sampled path.
#[derive(Clone, Debug)]
pub struct Path {
    points: Vec<[f64; 2]>,
    /// Arc length at each point, m.
    s: Vec<f64>,
    /// The largest x of the points up to each one (non-decreasing, for the `AlongX` law), m.
    x_reach_m: Vec<f64>,
    spec: PathSpec,
}

/// A point of the path with its heading and curvature.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct PathPoint {
    pub position_m: [f64; 2],
    pub heading_rad: f64,
    /// Signed curvature (left turn positive), 1/m.
    pub curvature_per_m: f64,
    pub arc_length_m: f64,
}

impl Path {
    pub fn new(spec: &PathSpec) -> Self {
        let mut points = Vec::new();
        match &spec.curve {
            Curve::Line { from_m, to_m } => {
                let len = ((to_m[0] - from_m[0]).powi(2) + (to_m[1] - from_m[1]).powi(2)).sqrt();
                let n = (len / STEP_M).ceil().max(1.0) as usize;
                for k in 0..=n {
                    let t = k as f64 / n as f64;
                    points.push([
                        from_m[0] + t * (to_m[0] - from_m[0]),
                        from_m[1] + t * (to_m[1] - from_m[1]),
                    ]);
                }
            }
            Curve::Arc {
                center_m,
                radius_m,
                start_angle_rad,
                end_angle_rad,
            } => {
                let len = radius_m * (end_angle_rad - start_angle_rad).abs();
                let n = (len / STEP_M).ceil().max(1.0) as usize;
                for k in 0..=n {
                    let a =
                        start_angle_rad + (end_angle_rad - start_angle_rad) * k as f64 / n as f64;
                    points.push([
                        center_m[0] + radius_m * a.cos(),
                        center_m[1] + radius_m * a.sin(),
                    ]);
                }
            }
            Curve::Sine {
                origin_m,
                amplitude_m,
                wavelength_m,
                x_end_m,
            } => {
                let n = ((x_end_m - origin_m[0]) / (STEP_M / 4.0)).ceil().max(1.0) as usize;
                for k in 0..=n {
                    let x = origin_m[0] + (x_end_m - origin_m[0]) * k as f64 / n as f64;
                    let y = origin_m[1]
                        + amplitude_m
                            * (std::f64::consts::TAU * (x - origin_m[0]) / wavelength_m).sin();
                    points.push([x, y]);
                }
            }
            Curve::Waypoints(w) => {
                for pair in w.windows(2) {
                    let (a, b) = (pair[0], pair[1]);
                    let len = ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
                    let n = (len / STEP_M).ceil().max(1.0) as usize;
                    for k in 0..n {
                        let t = k as f64 / n as f64;
                        points.push([a[0] + t * (b[0] - a[0]), a[1] + t * (b[1] - a[1])]);
                    }
                }
                if let Some(last) = w.last() {
                    points.push(*last);
                }
            }
        }
        let mut s = vec![0.0; points.len()];
        for k in 1..points.len() {
            let (a, b) = (points[k - 1], points[k]);
            s[k] = s[k - 1] + ((b[0] - a[0]).powi(2) + (b[1] - a[1]).powi(2)).sqrt();
        }
        let x_reach_m = points
            .iter()
            .scan(f64::NEG_INFINITY, |r, p| {
                *r = r.max(p[0]);
                Some(*r)
            })
            .collect();
        Self {
            points,
            s,
            x_reach_m,
            spec: spec.clone(),
        }
    }

    pub fn spec(&self) -> &PathSpec {
        &self.spec
    }

    pub fn length_m(&self) -> f64 {
        self.s.last().copied().unwrap_or(0.0)
    }

    pub fn end(&self) -> [f64; 2] {
        self.points.last().copied().unwrap_or([0.0; 2])
    }

    /// The segment `(a, a + 1)` that holds arc length `arc_m` (within the path).
    fn segment_at(&self, arc_m: f64) -> usize {
        let n = self.points.len();
        self.s
            .partition_point(|&v| v <= arc_m)
            .saturating_sub(1)
            .min(n.saturating_sub(2))
    }

    /// The point at arc length `arc_m` (clamped to the path), interpolated between the samples:
    /// a desired point that stepped from sample to sample would add a saw-tooth of up to one
    /// sample spacing to every tracking error.
    pub fn at(&self, arc_m: f64) -> PathPoint {
        let n = self.points.len();
        if n < 2 {
            return PathPoint {
                position_m: self.points.first().copied().unwrap_or([0.0; 2]),
                heading_rad: 0.0,
                curvature_per_m: 0.0,
                arc_length_m: 0.0,
            };
        }
        let arc = arc_m.clamp(0.0, self.length_m());
        let a = self.segment_at(arc);
        let b = a + 1;
        let ds = self.s[b] - self.s[a];
        let f = if ds > 0.0 {
            (arc - self.s[a]) / ds
        } else {
            0.0
        };
        let (pa, pb) = (self.points[a], self.points[b]);
        let heading = |a: usize, b: usize| {
            (self.points[b][1] - self.points[a][1]).atan2(self.points[b][0] - self.points[a][0])
        };
        // Curvature from the heading change over ±10 cm.
        let span = (0.1 / STEP_M) as usize;
        let (ia, ib) = (a.saturating_sub(span), (b + span).min(n - 1));
        let curvature = if ib > ia + 1 {
            let h0 = heading(ia, ia + 1);
            let h1 = heading(ib - 1, ib);
            let d = (h1 - h0 + std::f64::consts::PI).rem_euclid(std::f64::consts::TAU)
                - std::f64::consts::PI;
            // Between the midpoints of the two segments.
            let between = (self.s[ib - 1] + self.s[ib]) / 2.0 - (self.s[ia] + self.s[ia + 1]) / 2.0;
            d / between.max(1e-9)
        } else {
            0.0
        };
        PathPoint {
            position_m: [pa[0] + f * (pb[0] - pa[0]), pa[1] + f * (pb[1] - pa[1])],
            heading_rad: heading(a, b),
            curvature_per_m: curvature,
            arc_length_m: arc,
        }
    }

    /// Where the desired point is at time `t_s`.
    pub fn desired_at(&self, t_s: f64) -> PathPoint {
        let dt = (t_s - self.spec.start_s).max(0.0);
        match self.spec.time_law {
            TimeLaw::AlongPath => self.at(self.spec.speed_mps * dt),
            TimeLaw::AlongX => {
                let x = self.points.first().map_or(0.0, |p| p[0]) + self.spec.speed_mps * dt;
                // The first sample at or beyond x, then x interpolated within its segment.
                let k = self.x_reach_m.partition_point(|&r| r < x);
                if k == 0 || k >= self.points.len() {
                    return self.at(if k == 0 { 0.0 } else { self.length_m() });
                }
                let (pa, pb) = (self.points[k - 1], self.points[k]);
                let dx = pb[0] - pa[0];
                let f = if dx > 0.0 {
                    ((x - pa[0]) / dx).clamp(0.0, 1.0)
                } else {
                    1.0
                };
                self.at(self.s[k - 1] + f * (self.s[k] - self.s[k - 1]))
            }
        }
    }

    /// The closest point of the path to `p` (its arc length and signed lateral offset, left
    /// positive).
    pub fn closest(&self, p: [f64; 2]) -> (PathPoint, f64) {
        let (i, _) = self
            .points
            .iter()
            .enumerate()
            .map(|(i, q)| (i, (q[0] - p[0]).powi(2) + (q[1] - p[1]).powi(2)))
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap_or((0, 0.0));
        let pt = self.at(self.s[i]);
        let (sh, ch) = pt.heading_rad.sin_cos();
        let lateral = -sh * (p[0] - pt.position_m[0]) + ch * (p[1] - pt.position_m[1]);
        (pt, lateral)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The paper's y = 0.5 sin(πx/2), x = 0.1 (t − 6), to x = 4 m.
    fn paper_sine() -> PathSpec {
        PathSpec {
            start_s: 6.0,
            speed_mps: 0.1,
            time_law: TimeLaw::AlongX,
            curve: Curve::Sine {
                origin_m: [0.0, 0.0],
                amplitude_m: 0.5,
                wavelength_m: 4.0,
                x_end_m: 4.0,
            },
        }
    }

    #[test]
    fn sine_path_has_the_papers_shape() {
        let spec = paper_sine();
        let p = Path::new(&spec);
        let d = p.desired_at(16.0);
        // x = 0.1 (16 − 6) = 1: y = 0.5 sin(π/2) = 0.5, heading 0, curving right.
        assert!((d.position_m[0] - 1.0).abs() < 0.01 && (d.position_m[1] - 0.5).abs() < 0.001);
        assert!(d.heading_rad.abs() < 0.01);
        let expected = -0.5 * (std::f64::consts::PI / 2.0).powi(2);
        assert!(
            (d.curvature_per_m - expected).abs() < 0.1,
            "{}",
            d.curvature_per_m
        );
        let (c, lateral) = p.closest([1.0, 0.6]);
        assert!((c.position_m[0] - 1.0).abs() < 0.02 && (lateral - 0.1).abs() < 0.005);
    }

    #[test]
    fn arc_curvature_is_one_over_radius() {
        let spec = PathSpec {
            start_s: 0.0,
            speed_mps: 0.2,
            time_law: TimeLaw::AlongPath,
            curve: Curve::Arc {
                center_m: [0.0, 1.0],
                radius_m: 1.0,
                start_angle_rad: -std::f64::consts::FRAC_PI_2,
                end_angle_rad: 0.0,
            },
        };
        let p = Path::new(&spec);
        assert!((p.length_m() - std::f64::consts::FRAC_PI_2).abs() < 1e-3);
        assert!((p.at(0.5).curvature_per_m - 1.0).abs() < 0.02);
    }

    #[test]
    fn the_desired_point_moves_smoothly_between_the_samples() {
        let spec = paper_sine();
        let p = Path::new(&spec);
        // Every millisecond of the paper's law x = 0.1 (t − 6): x exact, y on the sine to
        // within the chord of one sample.
        for k in 0..40_000 {
            let t = 6.0 + k as f64 * 0.001;
            let d = p.desired_at(t);
            let x = 0.1 * (t - 6.0);
            let y = 0.5 * (std::f64::consts::PI * x / 2.0).sin();
            assert!(
                (d.position_m[0] - x).abs() < 1e-9,
                "t {t}: x {}",
                d.position_m[0]
            );
            assert!(
                (d.position_m[1] - y).abs() < 1e-5,
                "t {t}: y {}",
                d.position_m[1]
            );
        }
        let line = Path::new(&PathSpec {
            start_s: 0.0,
            speed_mps: 0.1,
            time_law: TimeLaw::AlongPath,
            curve: Curve::Line {
                from_m: [0.0, 0.0],
                to_m: [1.0, 0.0],
            },
        });
        let d = line.desired_at(0.037);
        assert!(
            (d.position_m[0] - 0.0037).abs() < 1e-12 && (d.arc_length_m - 0.0037).abs() < 1e-12
        );
        assert_eq!(line.desired_at(20.0).position_m, [1.0, 0.0]);
    }
}
