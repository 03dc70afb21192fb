//! Normals of the source sample, turned towards the sensor, for normal-compatible
//! correspondences in the coarse iterations.
//!
//! Through a wide gate, the nearest map point of a frame point is often on another surface:
//! a wall point next to a shelf board matches the board, a board point the wall. Those
//! matches pull the estimate into neighbouring minima (a board spacing off vertically, a panel
//! off sideways). A frame point and its map point on the same surface have (nearly) the same
//! normal, so pairs whose normals disagree by more than the rotation error can explain are
//! dropped.
//!
//! Neighbours come from a hash grid of the source points (cells two radii on a side, so a
//! query's ball touches a 2x2x2 block): no tree, no sorting, no allocation once the buffers
//! have grown.

/// Neighbours used per normal at most (the first found within the radius): a dense,
/// unvoxelized source would otherwise make every query scan thousands of points.
const MAX_NEIGHBOURS: usize = 16;
const MIN_NEIGHBOURS: usize = 5;
/// Noisier than the map: 3 m away a frame's depth noise is ~1 cm over a 10 cm neighbourhood.
const MAX_SURFACE_VARIATION: f64 = 0.2;
/// Hash table slots (a power of two): four per point of a VGA frame voxelized at 5 cm.
const TABLE_BITS: u32 = 15;
const EMPTY: u32 = u32::MAX;

/// A source point in the hash grid: its cell, and the next point of its slot's chain.
#[derive(Copy, Clone)]
struct Entry {
    cell: u64,
    point: [f32; 3],
    next: u32,
}

/// Reusable buffers and the last computed normals (one per sample point).
pub(crate) struct SourceNormals {
    /// Per hash slot, the last point inserted (chains continue through `next`).
    head: Vec<u32>,
    entries: Vec<Entry>,
    neigh: Vec<[f32; 3]>,
    /// Unit normal towards the sensor, or `None` where the neighbourhood is not planar.
    pub normals: Vec<Option<[f32; 3]>>,
}

impl SourceNormals {
    pub fn with_capacity(points: usize, sample: usize) -> Self {
        SourceNormals {
            head: Vec::with_capacity(if points > 0 { 1 << TABLE_BITS } else { 0 }),
            entries: Vec::with_capacity(points),
            neigh: Vec::with_capacity(MAX_NEIGHBOURS),
            normals: Vec::with_capacity(sample),
        }
    }

    /// Normals at each of `sample` from the neighbours among `points` within `radius`,
    /// oriented towards `sensor` (source axes).
    pub fn compute<'a>(
        &mut self,
        points: impl Iterator<Item = &'a [f32; 3]>,
        sample: &[[f32; 3]],
        sensor: &[f32; 3],
        radius: f32,
    ) {
        let inv = 0.5 / radius;
        self.head.clear();
        self.head.resize(1 << TABLE_BITS, EMPTY);
        self.entries.clear();
        for p in points {
            let k = key(cell(p, inv));
            let slot = &mut self.head[slot(k)];
            self.entries.push(Entry {
                cell: k,
                point: *p,
                next: *slot,
            });
            *slot = (self.entries.len() - 1) as u32;
        }
        self.normals.clear();
        let r2 = radius * radius;
        for s in sample {
            // The 2x2x2 block of cells that holds the ball of `radius` around `s`.
            let lo = cell(&[s[0] - radius, s[1] - radius, s[2] - radius], inv);
            self.neigh.clear();
            'cells: for d in 0..8 {
                let k = key([lo[0] + (d & 1), lo[1] + ((d >> 1) & 1), lo[2] + (d >> 2)]);
                let mut j = self.head[slot(k)];
                while j != EMPTY {
                    let e = self.entries[j as usize];
                    let p = e.point;
                    // Another cell may share the slot: its points are visited with it.
                    if e.cell == k {
                        let d2 =
                            (p[0] - s[0]).powi(2) + (p[1] - s[1]).powi(2) + (p[2] - s[2]).powi(2);
                        if d2 <= r2 {
                            self.neigh.push(p);
                            if self.neigh.len() == MAX_NEIGHBOURS {
                                break 'cells;
                            }
                        }
                    }
                    j = e.next;
                }
            }
            self.normals.push(plane_normal(&self.neigh).map(|n| {
                let towards: f32 = (0..3).map(|a| n[a] * (sensor[a] - s[a])).sum();
                if towards < 0.0 {
                    [-n[0], -n[1], -n[2]]
                } else {
                    n
                }
            }));
        }
    }
}

/// Approximate normal of a planar neighbourhood, `None` if it is not planar (surface
/// variation above [`MAX_SURFACE_VARIATION`]) or too small.
///
/// Cheaper than an eigen-solver, and the 30 deg compatibility test needs no better: the
/// adjugate of the covariance, `sum_i (l_j l_k) v_i v_i^T`, has the normal `v_0` as its dominant
/// eigenvector (weight `l_1 l_2`); its largest column (a cross product of two covariance rows)
/// and three power steps give it to within a few degrees on any neighbourhood that passes the
/// planarity test.
fn plane_normal(neigh: &[[f32; 3]]) -> Option<[f32; 3]> {
    use nalgebra::{Matrix3, Vector3};
    if neigh.len() < MIN_NEIGHBOURS {
        return None;
    }
    let n = neigh.len() as f32;
    let mean = neigh
        .iter()
        .fold(Vector3::zeros(), |m, p| m + Vector3::from(*p))
        / n;
    let mut c = Matrix3::<f32>::zeros();
    for p in neigh {
        let d = Vector3::from(*p) - mean;
        c += d * d.transpose();
    }
    let (r0, r1, r2) = (
        c.row(0).transpose(),
        c.row(1).transpose(),
        c.row(2).transpose(),
    );
    let candidates = [r1.cross(&r2), r2.cross(&r0), r0.cross(&r1)];
    let mut v = candidates
        .into_iter()
        .max_by(|a, b| a.norm_squared().total_cmp(&b.norm_squared()))?;
    let adj = Matrix3::from_columns(&candidates);
    for _ in 0..3 {
        let norm = v.norm();
        if !(norm > 0.0) {
            return None;
        }
        v = adj * (v / norm);
    }
    let v = v.try_normalize(0.0)?;
    let trace = c.trace();
    let variation = (v.dot(&(c * v)) / trace) as f64;
    (trace > 0.0 && variation <= MAX_SURFACE_VARIATION).then_some([v.x, v.y, v.z])
}

fn cell(p: &[f32; 3], inv: f32) -> [i32; 3] {
    [
        (p[0] * inv).floor() as i32,
        (p[1] * inv).floor() as i32,
        (p[2] * inv).floor() as i32,
    ]
}

/// 21 bits per axis (cells of 20 cm span +-200 km); wrapping keeps far points harmless:
/// they only share a key with points that are then rejected by distance.
fn key(c: [i32; 3]) -> u64 {
    let m = (1u64 << 21) - 1;
    ((c[0] as u64 & m) << 42) | ((c[1] as u64 & m) << 21) | (c[2] as u64 & m)
}

fn slot(key: u64) -> usize {
    (key.wrapping_mul(0x9E37_79B9_7F4A_7C15) >> (64 - TABLE_BITS)) as usize
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn normals_of_two_planes_face_the_sensor() {
        // A floor (z = 0) and a wall (x = 2) sampled every 5 cm, sensor at (1, 0, 1).
        let mut pts = Vec::new();
        for i in 0..40 {
            for j in 0..40 {
                pts.push([i as f32 * 0.05, j as f32 * 0.05 - 1.0, 0.0]);
                pts.push([2.0, j as f32 * 0.05 - 1.0, i as f32 * 0.05 + 0.1]);
            }
        }
        let sample = [[1.0, 0.0, 0.0], [2.0, 0.0, 1.0], [5.0, 5.0, 5.0]];
        let mut sn = SourceNormals::with_capacity(pts.len(), sample.len());
        sn.compute(pts.iter(), &sample, &[1.0, 0.0, 1.0], 0.1);
        let floor = sn.normals[0].unwrap();
        assert!(floor[2] > 0.999, "{floor:?}");
        let wall = sn.normals[1].unwrap();
        assert!(wall[0] < -0.999, "{wall:?}");
        assert_eq!(sn.normals[2], None, "no neighbours");
    }

    #[test]
    fn plane_normal_matches_the_eigen_solver_on_noisy_tilted_planes() {
        let mut seed = 0x9e37_79b9_7f4a_7c15u64;
        let mut rnd = move || {
            seed ^= seed << 13;
            seed ^= seed >> 7;
            seed ^= seed << 17;
            (seed >> 40) as f32 / (1u64 << 24) as f32 - 0.5
        };
        for case in 0..200 {
            // A plane through the origin with a random normal, 12 points within 10 cm,
            // noise up to 1 cm (a frame 3 m away).
            let n = nalgebra::Vector3::new(rnd(), rnd(), rnd()).normalize();
            let u = n.cross(&nalgebra::Vector3::new(0.3, 0.5, 0.8)).normalize();
            let w = n.cross(&u);
            let pts: Vec<[f32; 3]> = (0..12)
                .map(|_| {
                    let p = u * rnd() * 0.2 + w * rnd() * 0.2 + n * rnd() * 0.02;
                    [p.x, p.y, p.z]
                })
                .collect();
            let (exact, q) = crate::normals::pca_normal(&pts, 5, 1.0);
            assert_eq!(q, crate::normals::NormalQuality::Good);
            let fast = plane_normal(&pts).expect("planar");
            let cos: f32 = (0..3).map(|a| exact[a] * fast[a]).sum();
            assert!(cos.abs() > 2f32.to_radians().cos(), "case {case}: {cos}");
        }
        // A scattered blob (a plant, noise) is not a plane.
        let blob: Vec<[f32; 3]> = (0..24)
            .map(|_| [0.2 * rnd(), 0.2 * rnd(), 0.2 * rnd()])
            .collect();
        assert_eq!(plane_normal(&blob), None);
    }
}
