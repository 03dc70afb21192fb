//! Synthetic test material: box-shaped rooms with furniture, surface-sampled maps and
//! independent ray-cast depth frames (CAM optical axes: x right, y down, z forward).
#![allow(dead_code)]

use maploc_geom::{Point, PointCloud, Pose};
use nalgebra::{Point3, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};
use std::collections::HashMap;

/// An axis-aligned box; the room is seen from inside, furniture from outside.
#[derive(Copy, Clone, Debug)]
pub struct Aabb {
    pub lo: Vector3<f64>,
    pub hi: Vector3<f64>,
}

pub struct Scene {
    pub room: Aabb,
    pub furniture: Vec<Aabb>,
    /// Draw the room's end walls (x = lo/hi)? A corridor has none.
    pub end_walls: bool,
}

fn aabb(lo: [f64; 3], hi: [f64; 3]) -> Aabb {
    Aabb {
        lo: Vector3::from(lo),
        hi: Vector3::from(hi),
    }
}

/// A 6 x 5 x 2.8 m furnished room, origin at a floor corner, z up.
pub fn furnished_room() -> Scene {
    Scene {
        room: aabb([0.0, 0.0, 0.0], [6.0, 5.0, 2.8]),
        furniture: vec![
            aabb([0.0, 0.0, 0.0], [1.2, 0.6, 0.9]), // cupboard in a corner
            aabb([2.5, 1.8, 0.0], [3.7, 2.6, 0.75]), // table
            aabb([4.8, 3.5, 0.0], [6.0, 5.0, 1.8]), // shelf
            aabb([0.0, 3.8, 0.0], [0.5, 4.6, 0.45]), // low box
            aabb([5.2, 0.4, 0.0], [5.6, 1.0, 1.2]), // column-ish box
        ],
        end_walls: true,
    }
}

/// A long corridor along x: two side walls, floor and ceiling, no end walls, no furniture.
pub fn corridor() -> Scene {
    Scene {
        room: aabb([-50.0, 0.0, 0.0], [50.0, 2.0, 2.5]),
        furniture: vec![],
        end_walls: false,
    }
}

/// Points on every visible surface of the scene on a regular grid of `spacing` m.
pub fn surface_map(scene: &Scene, spacing: f64, x_range: Option<(f64, f64)>) -> PointCloud {
    let mut pts = Vec::new();
    let r = scene.room;
    let (xlo, xhi) = x_range.unwrap_or((r.lo.x, r.hi.x));
    let mut face = |axis: usize, value: f64, lo: Vector3<f64>, hi: Vector3<f64>| {
        let (a, b) = match axis {
            0 => (1, 2),
            1 => (0, 2),
            _ => (0, 1),
        };
        let na = ((hi[a] - lo[a]) / spacing).round().max(1.0) as usize;
        let nb = ((hi[b] - lo[b]) / spacing).round().max(1.0) as usize;
        for i in 0..=na {
            for j in 0..=nb {
                let mut p = Vector3::zeros();
                p[axis] = value;
                p[a] = lo[a] + (hi[a] - lo[a]) * i as f64 / na as f64;
                p[b] = lo[b] + (hi[b] - lo[b]) * j as f64 / nb as f64;
                if !inside_furniture(scene, &p) {
                    pts.push(Point::new(p.x as f32, p.y as f32, p.z as f32));
                }
            }
        }
    };
    let rl = Vector3::new(xlo, r.lo.y, r.lo.z);
    let rh = Vector3::new(xhi, r.hi.y, r.hi.z);
    for axis in 0..3 {
        if axis == 0 && !scene.end_walls {
            continue;
        }
        face(axis, rl[axis], rl, rh);
        face(axis, rh[axis], rl, rh);
    }
    for f in &scene.furniture {
        for axis in 0..3 {
            for v in [f.lo[axis], f.hi[axis]] {
                // Skip faces flush with the room's walls or floor.
                if (v - r.lo[axis]).abs() > 1e-9 && (v - r.hi[axis]).abs() > 1e-9 {
                    face(axis, v, f.lo, f.hi);
                }
            }
        }
    }
    PointCloud::from_points(pts)
}

fn inside_furniture(scene: &Scene, p: &Vector3<f64>) -> bool {
    scene
        .furniture
        .iter()
        .any(|f| (0..3).all(|a| p[a] > f.lo[a] + 1e-9 && p[a] < f.hi[a] - 1e-9))
}

fn ray_box(o: &Vector3<f64>, d: &Vector3<f64>, b: &Aabb) -> (f64, f64) {
    let mut t0 = f64::NEG_INFINITY;
    let mut t1 = f64::INFINITY;
    for a in 0..3 {
        let inv = 1.0 / d[a];
        let (mut ta, mut tb) = ((b.lo[a] - o[a]) * inv, (b.hi[a] - o[a]) * inv);
        if ta > tb {
            std::mem::swap(&mut ta, &mut tb);
        }
        t0 = t0.max(ta);
        t1 = t1.min(tb);
    }
    (t0, t1)
}

/// Nearest hit along a ray from `o` with unit direction `d`.
pub fn cast(scene: &Scene, o: &Vector3<f64>, d: &Vector3<f64>) -> Option<f64> {
    let (_, exit) = ray_box(o, d, &scene.room);
    let mut best = if exit > 0.0 { exit } else { return None };
    for f in &scene.furniture {
        let (t0, t1) = ray_box(o, d, f);
        if t0 <= t1 && t0 > 1e-6 && t0 < best {
            best = t0;
        }
    }
    Some(best)
}

/// Depth noise of a structured-light camera, sigma(z) in m (Nguyen et al. style).
pub fn depth_sigma(z: f64) -> f64 {
    0.0012 + 0.0019 * (z - 0.4).powi(2)
}

/// A ray-cast depth frame from `t_map_cam` (CAM optical axes), `w x h` pixels with the Xtion
/// focal length scaled to the resolution, depth range 0.4-3.5 m (the pipeline's range), optional depth noise; returns
/// the unorganized finite points in CAM axes.
pub fn raycast_frame(
    scene: &Scene,
    t_map_cam: &Pose,
    w: u32,
    h: u32,
    noise: bool,
    seed: u64,
) -> PointCloud {
    let f = 575.8 * w as f64 / 640.0;
    let (cx, cy) = (w as f64 / 2.0, h as f64 / 2.0);
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let unit = Normal::new(0.0, 1.0).unwrap();
    let o = t_map_cam.translation.vector;
    let mut pts = Vec::with_capacity((w * h) as usize);
    for v in 0..h {
        for u in 0..w {
            let ray_cam = Vector3::new((u as f64 + 0.5 - cx) / f, (v as f64 + 0.5 - cy) / f, 1.0);
            let d_map = t_map_cam.rotation * ray_cam.normalize();
            let Some(range) = cast(scene, &o, &d_map) else {
                continue;
            };
            let mut z = range / ray_cam.norm();
            if !(0.4..3.5).contains(&z) {
                continue;
            }
            if noise {
                z += depth_sigma(z) * unit.sample(&mut rng);
            }
            let p = ray_cam * z;
            pts.push(Point::new(p.x as f32, p.y as f32, p.z as f32));
        }
    }
    let _ = rng.random::<u8>();
    PointCloud::from_points(pts)
}

/// Centroid voxel filter (PCL VoxelGrid semantics, enough for tests).
pub fn voxelize(cloud: &PointCloud, leaf: f32) -> PointCloud {
    let mut cells: HashMap<(i32, i32, i32), (Vector3<f64>, usize)> = HashMap::new();
    let mut order = Vec::new();
    for p in &cloud.points {
        let k = (
            (p.x / leaf).floor() as i32,
            (p.y / leaf).floor() as i32,
            (p.z / leaf).floor() as i32,
        );
        let e = cells.entry(k).or_insert_with(|| {
            order.push(k);
            (Vector3::zeros(), 0)
        });
        e.0 += Vector3::new(p.x as f64, p.y as f64, p.z as f64);
        e.1 += 1;
    }
    let pts = order
        .iter()
        .map(|k| {
            let (s, n) = cells[k];
            let c = s / n as f64;
            Point::new(c.x as f32, c.y as f32, c.z as f32)
        })
        .collect();
    PointCloud::from_points(pts)
}

/// A camera pose in the furnished room looking towards `target` (map z up).
pub fn look_at(eye: [f64; 3], target: [f64; 3]) -> Pose {
    let eye = Point3::from(eye);
    let fwd = (Point3::from(target) - eye).normalize();
    let right = fwd.cross(&Vector3::z()).normalize();
    let down = fwd.cross(&right);
    let r = nalgebra::Matrix3::from_columns(&[right, down, fwd]);
    let rot = nalgebra::UnitQuaternion::from_rotation_matrix(
        &nalgebra::Rotation3::from_matrix_unchecked(r),
    );
    Pose::from_parts(nalgebra::Translation3::from(eye.coords), rot)
}

/// Translation (m) and rotation (deg) error between two poses.
pub fn err(a: &Pose, b: &Pose) -> (f64, f64) {
    let (t, r) = maploc_geom::pose::pose_distance(a, b);
    (t, r.to_degrees())
}

/// A perturbation with exactly `trans_m` translation and `rot_deg` rotation about random axes.
pub fn offset(seed: u64, trans_m: f64, rot_deg: f64) -> Pose {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut unit = || {
        let v = Vector3::new(
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
            rng.random_range(-1.0..1.0),
        );
        v.normalize()
    };
    let axis = unit();
    let dir = unit();
    Pose::from_parts(
        nalgebra::Translation3::from(dir * trans_m),
        nalgebra::UnitQuaternion::from_scaled_axis(axis * rot_deg.to_radians()),
    )
}

/// The furnished room's map (3 cm surface sampling), indexed once per test binary.
pub fn room_index() -> &'static maploc_register::MapIndex {
    static MAP: std::sync::OnceLock<maploc_register::MapIndex> = std::sync::OnceLock::new();
    MAP.get_or_init(|| {
        maploc_register::MapIndex::build(
            &surface_map(&furnished_room(), 0.03, None),
            &maploc_register::MapIndexParams::default(),
        )
        .unwrap()
    })
}
