//! Terrain heights, and the triangle mesh the simulator collides with.

use rand::{RngExt, SeedableRng};
use rand_chacha::ChaCha8Rng;

use crate::{BoxStep, Terrain};

/// Half the width (along y) of a slope profile's ground, m.
pub const SLOPE_HALF_WIDTH_M: f64 = 5.0;
/// The flat run-in and run-out beyond a slope profile's ends, m.
const SLOPE_MARGIN_M: f64 = 20.0;

/// A triangle mesh in world coordinates (z up).
#[derive(Clone, Debug, Default, PartialEq)]
pub struct TerrainMesh {
    pub vertices: Vec<[f64; 3]>,
    pub triangles: Vec<[u32; 3]>,
}

/// Heights of the ground of one scenario, evaluated exactly as the simulator's colliders lie.
#[derive(Clone, Debug)]
pub enum TerrainMap {
    Flat,
    /// Profile breakpoints (x, z), ascending x.
    Profile(Vec<(f64, f64)>),
    /// Grid of vertex heights, `n × n`, origin at `(-half, -half)`.
    Grid {
        n: usize,
        cell_m: f64,
        half_m: f64,
        heights: Vec<f64>,
    },
    Boxes(Vec<BoxStep>),
}

impl TerrainMap {
    /// The map of `terrain`; random choices come from `seed`.
    pub fn new(terrain: &Terrain, seed: u64) -> Self {
        match terrain {
            Terrain::Flat => TerrainMap::Flat,
            Terrain::Slopes {
                start_x_m,
                segments,
            } => {
                let mut pts = vec![(*start_x_m, 0.0)];
                let (mut x, mut z) = (*start_x_m, 0.0);
                for s in segments {
                    x += s.length_m;
                    z += s.length_m * s.angle_rad.tan();
                    pts.push((x, z));
                }
                TerrainMap::Profile(pts)
            }
            Terrain::Rough {
                amplitude_m,
                cell_m,
                size_m,
                flat_radius_m,
            } => {
                let n = (size_m / cell_m).ceil() as usize + 1;
                let half_m = (n - 1) as f64 * cell_m / 2.0;
                let mut rng = ChaCha8Rng::seed_from_u64(seed ^ 0x7e77a1);
                let mut heights = Vec::with_capacity(n * n);
                for i in 0..n {
                    for j in 0..n {
                        let (x, y) = (j as f64 * cell_m - half_m, i as f64 * cell_m - half_m);
                        let h = rng.random_range(-1.0..=1.0) * amplitude_m;
                        // Blend to flat near the origin so the robot starts on level ground.
                        let r = (x * x + y * y).sqrt();
                        let w = if *flat_radius_m > 0.0 {
                            ((r - flat_radius_m) / flat_radius_m).clamp(0.0, 1.0)
                        } else {
                            1.0
                        };
                        heights.push(h * w);
                    }
                }
                TerrainMap::Grid {
                    n,
                    cell_m: *cell_m,
                    half_m,
                    heights,
                }
            }
            Terrain::Steps { boxes } => TerrainMap::Boxes(boxes.clone()),
        }
    }

    /// Ground height at world (x, y), m.
    pub fn height_at(&self, x: f64, y: f64) -> f64 {
        match self {
            TerrainMap::Flat => 0.0,
            TerrainMap::Profile(pts) => {
                let Some(first) = pts.first() else { return 0.0 };
                if x <= first.0 {
                    return first.1;
                }
                for w in pts.windows(2) {
                    let ((x0, z0), (x1, z1)) = (w[0], w[1]);
                    if x <= x1 {
                        return z0 + (z1 - z0) * (x - x0) / (x1 - x0);
                    }
                }
                pts.last().map_or(0.0, |p| p.1)
            }
            TerrainMap::Grid {
                n,
                cell_m,
                half_m,
                heights,
            } => {
                let u = (x + half_m) / cell_m;
                let v = (y + half_m) / cell_m;
                if u < 0.0 || v < 0.0 || u >= (*n - 1) as f64 || v >= (*n - 1) as f64 {
                    return 0.0;
                }
                let (j, i) = (u.floor() as usize, v.floor() as usize);
                let (fu, fv) = (u - j as f64, v - i as f64);
                let h = |i: usize, j: usize| heights[i * n + j];
                // Same split as the mesh: triangles (00, 10, 11) and (00, 11, 01).
                if fu >= fv {
                    h(i, j) + fu * (h(i, j + 1) - h(i, j)) + fv * (h(i + 1, j + 1) - h(i, j + 1))
                } else {
                    h(i, j) + fv * (h(i + 1, j) - h(i, j)) + fu * (h(i + 1, j + 1) - h(i + 1, j))
                }
            }
            TerrainMap::Boxes(boxes) => boxes
                .iter()
                .filter(|b| {
                    (x - b.center_m[0]).abs() <= b.size_m[0] / 2.0
                        && (y - b.center_m[1]).abs() <= b.size_m[1] / 2.0
                })
                .map(|b| b.height_m)
                .fold(0.0, f64::max),
        }
    }

    /// A slope profile's breakpoints (x, z), with its flat run-in and run-out.
    pub fn profile_with_margins(&self) -> Option<Vec<(f64, f64)>> {
        let TerrainMap::Profile(pts) = self else {
            return None;
        };
        let first = pts.first().copied().unwrap_or((0.0, 0.0));
        let last = pts.last().copied().unwrap_or((0.0, 0.0));
        let mut xs = Vec::with_capacity(pts.len() + 2);
        xs.push((first.0 - SLOPE_MARGIN_M, first.1));
        xs.extend(pts.iter().copied());
        xs.push((last.0 + SLOPE_MARGIN_M, last.1));
        Some(xs)
    }

    /// The height of the flat ground beyond a mesh, m: 1 mm under the mesh's lowest point, so
    /// that it never rises through the mesh (at z = −1 mm it did, and rough ground of ±2 cm
    /// lost every hollow deeper than a millimetre to it).
    pub fn base_height_m(&self) -> f64 {
        let lowest = match self {
            TerrainMap::Grid { heights, .. } => heights.iter().copied().fold(0.0, f64::min),
            TerrainMap::Profile(pts) => pts.iter().map(|p| p.1).fold(0.0, f64::min),
            TerrainMap::Flat | TerrainMap::Boxes(_) => return 0.0,
        };
        lowest - 0.001
    }

    /// The triangle mesh of a sloped or rough terrain; `None` for terrain the simulator builds
    /// from primitives (flat ground, boxes).
    pub fn mesh(&self) -> Option<TerrainMesh> {
        match self {
            TerrainMap::Profile(_) => {
                let xs = self.profile_with_margins()?;
                let mut m = TerrainMesh::default();
                for (x, z) in &xs {
                    m.vertices.push([*x, -SLOPE_HALF_WIDTH_M, *z]);
                    m.vertices.push([*x, SLOPE_HALF_WIDTH_M, *z]);
                }
                for k in 0..xs.len() as u32 - 1 {
                    let (a, b, c, d) = (2 * k, 2 * k + 1, 2 * k + 2, 2 * k + 3);
                    // Counter-clockwise seen from above: normals up.
                    m.triangles.push([a, c, d]);
                    m.triangles.push([a, d, b]);
                }
                Some(m)
            }
            TerrainMap::Grid {
                n,
                cell_m,
                half_m,
                heights,
            } => {
                let mut m = TerrainMesh::default();
                for i in 0..*n {
                    for j in 0..*n {
                        m.vertices.push([
                            j as f64 * cell_m - half_m,
                            i as f64 * cell_m - half_m,
                            heights[i * n + j],
                        ]);
                    }
                }
                let idx = |i: usize, j: usize| (i * n + j) as u32;
                for i in 0..n - 1 {
                    for j in 0..n - 1 {
                        m.triangles
                            .push([idx(i, j), idx(i, j + 1), idx(i + 1, j + 1)]);
                        m.triangles
                            .push([idx(i, j), idx(i + 1, j + 1), idx(i + 1, j)]);
                    }
                }
                Some(m)
            }
            TerrainMap::Flat | TerrainMap::Boxes(_) => None,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::SlopeSegment;

    #[test]
    fn slope_profile_rises_and_falls() {
        let seg = |name: &str, length_m, angle_rad| SlopeSegment {
            name: name.into(),
            length_m,
            angle_rad,
        };
        let t = Terrain::Slopes {
            start_x_m: 1.0,
            segments: vec![
                seg("up", 1.5, 0.2),
                seg("top", 1.0, 0.0),
                seg("down", 1.5, -0.2),
            ],
        };
        let m = TerrainMap::new(&t, 0);
        assert_eq!(m.height_at(0.0, 0.0), 0.0);
        let top = 1.5 * 0.2f64.tan();
        assert!((m.height_at(3.0, 2.0) - top).abs() < 1e-12);
        assert!((m.height_at(1.75, 0.0) - top / 2.0).abs() < 1e-12);
        assert!(m.height_at(9.0, 0.0).abs() < 1e-12);
    }

    #[test]
    fn rough_grid_is_seeded_bounded_and_flat_at_the_start() {
        let t = Terrain::Rough {
            amplitude_m: 0.02,
            cell_m: 0.1,
            size_m: 4.0,
            flat_radius_m: 0.5,
        };
        let (a, b) = (TerrainMap::new(&t, 3), TerrainMap::new(&t, 3));
        let c = TerrainMap::new(&t, 4);
        let probe = |m: &TerrainMap| m.height_at(1.23, -0.77);
        assert_eq!(probe(&a), probe(&b));
        assert_ne!(probe(&a), probe(&c));
        assert_eq!(a.height_at(0.1, 0.1), 0.0);
        for k in 0..100 {
            let h = a.height_at(-1.9 + 0.038 * k as f64, 1.1);
            assert!(h.abs() <= 0.02 + 1e-12);
        }
    }

    #[test]
    fn boxes_raise_the_ground_under_them() {
        let t = Terrain::Steps {
            boxes: vec![BoxStep {
                center_m: [1.0, 0.0],
                size_m: [0.4, 1.0],
                height_m: 0.05,
            }],
        };
        let m = TerrainMap::new(&t, 0);
        assert_eq!(m.height_at(1.1, 0.2), 0.05);
        assert_eq!(m.height_at(0.5, 0.2), 0.0);
    }
}
