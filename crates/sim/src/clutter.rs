//! Clutter: objects in the frames that the map lacks ([`crate::config::Clutter`]).
//!
//! Boxes standing on the floor are placed where the flight looks: the probe frame with the
//! least clutter is picked, a pixel near its centre, a point 1.4-3 m along
//! that ray (in front of the surface it hits); the box stands under that point. A box is
//! kept when it lies inside the room and at least [`PATH_CLEARANCE_M`] from the flight. The
//! share is measured on coarse noise-free probe renderings spread over the flight, after
//! each box, until the mean reaches the target and no probe has less than half of it; a box
//! that takes the mean more than 30 % over the target is taken away again.

use maploc_geom::Pose;
use nalgebra::{Point3, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;

use crate::config::{CameraConfig, Clutter, DepthNoise};
use crate::render::Renderer;
use crate::scene::{Scene, SceneBox};
use crate::trajectory::Trajectory;
use maploc_geom::PointCloud;

/// Distance kept between any clutter box and the IMU's flight path, metres.
pub const PATH_CLEARANCE_M: f64 = 0.5;
/// Probe frames over the flight, and their resolution.
const PROBES: usize = 24;
const PROBE_W: u32 = 48;
const PROBE_H: u32 = 36;
/// A box that takes the mean share above this multiple of the target is not kept.
const OVERSHOOT: f64 = 1.3;
/// Candidate boxes tried per allowed object before giving up on the target.
const ATTEMPTS_PER_OBJECT: u32 = 10;

/// Share of each probe's valid pixels that lie on clutter.
struct Probes {
    poses: Vec<Pose>,
    cam: CameraConfig,
    renderer: Renderer,
    cloud: PointCloud,
    labels: Vec<u32>,
}

impl Probes {
    fn new(tr: &Trajectory, t_imu_cam: &Pose, cam: &CameraConfig, duration_s: f64) -> Probes {
        let k = cam.intrinsics();
        let (sx, sy) = (
            PROBE_W as f64 / cam.width as f64,
            PROBE_H as f64 / cam.height as f64,
        );
        let probe_cam = CameraConfig {
            width: PROBE_W,
            height: PROBE_H,
            intrinsics: Some(maploc_geom::Intrinsics {
                fx: k.fx * sx,
                fy: k.fy * sy,
                cx: k.cx * sx,
                cy: k.cy * sy,
            }),
            noise: DepthNoise::off(),
            ..cam.clone()
        };
        let poses = (0..PROBES)
            .map(|i| {
                tr.flight(duration_s * (i as f64 + 0.5) / PROBES as f64)
                    .pose()
                    * t_imu_cam
            })
            .collect();
        Probes {
            poses,
            renderer: Renderer::new(PROBE_W, PROBE_H, probe_cam.intrinsics()),
            cam: probe_cam,
            cloud: PointCloud::new(),
            labels: Vec::new(),
        }
    }

    /// Every probe's clutter share and depth image (z per pixel, NaN = none).
    fn measure(&mut self, scene: &Scene) -> (Vec<f64>, Vec<Vec<f32>>) {
        let mut rng = <ChaCha8Rng as rand::SeedableRng>::seed_from_u64(0);
        let mut flying = Vec::new();
        let mut shares = Vec::with_capacity(PROBES);
        let mut depths = Vec::with_capacity(PROBES);
        for pose in &self.poses {
            self.renderer.render(
                scene,
                pose,
                &self.cam,
                &mut rng,
                &mut self.cloud,
                &mut flying,
            );
            self.renderer
                .clutter_pixels(scene.solids.len(), &mut self.labels);
            let valid = self.cloud.count_finite();
            shares.push(if valid == 0 {
                0.0
            } else {
                self.labels.len() as f64 / valid as f64
            });
            depths.push(self.cloud.points.iter().map(|p| p.z).collect());
        }
        (shares, depths)
    }
}

/// Places the clutter of `cfg` for a flight (before any kidnap jump) and returns the boxes.
pub fn place_clutter(
    scene: &Scene,
    tr: &Trajectory,
    t_imu_cam: &Pose,
    cam: &CameraConfig,
    duration_s: f64,
    cfg: &Clutter,
    rng: &mut ChaCha8Rng,
) -> Vec<SceneBox> {
    let mut work = scene.clone();
    work.clutter.clear();
    let path: Vec<Vector3<f64>> = (0..=(duration_s / 0.05).ceil() as usize)
        .map(|i| tr.flight((i as f64 * 0.05).min(duration_s)).position)
        .collect();
    let mut probes = Probes::new(tr, t_imu_cam, cam, duration_s);
    let (mut share, mut depth) = probes.measure(&work);
    let mean = |s: &[f64]| s.iter().sum::<f64>() / s.len() as f64;
    let least = |s: &[f64]| s.iter().copied().fold(f64::INFINITY, f64::min);
    let mut attempts = 0;
    while work.clutter.len() < cfg.max_objects as usize
        && (mean(&share) < cfg.fraction || least(&share) < 0.5 * cfg.fraction)
        && attempts < ATTEMPTS_PER_OBJECT * cfg.max_objects.max(1)
    {
        attempts += 1;
        // The probe with the least clutter, so that it spreads over the flight.
        let j = (0..PROBES)
            .min_by(|&a, &b| share[a].total_cmp(&share[b]))
            .unwrap_or(0);
        let u = rng.random_range(0.2..0.8) * PROBE_W as f64;
        let v = rng.random_range(0.2..0.8) * PROBE_H as f64;
        let hit = depth[j][(v as u32 * PROBE_W + u as u32) as usize] as f64;
        let far = if hit.is_finite() {
            (hit - 0.3).min(2.8)
        } else {
            2.8
        };
        if far <= 1.4 {
            continue;
        }
        let s = rng.random_range(1.4..far);
        let k = probes.cam.intrinsics();
        let ray = Vector3::new((u - k.cx) / k.fx, (v - k.cy) / k.fy, 1.0) * s;
        let p = probes.poses[j] * Point3::from(ray);
        let size = |lo: f64, hi: f64, rng: &mut ChaCha8Rng| {
            if hi > lo {
                rng.random_range(lo..=hi)
            } else {
                lo
            }
        };
        let w = size(cfg.min_size_m, cfg.max_size_m, rng);
        let d = size(cfg.min_size_m, cfg.max_size_m, rng);
        let h = size(cfg.min_height_m, cfg.max_height_m, rng);
        let floor = work.shell.center.z - work.shell.half.z;
        let b = SceneBox {
            center: Vector3::new(p.x, p.y, floor + h / 2.0),
            yaw: rng.random_range(-std::f64::consts::PI..std::f64::consts::PI),
            half: Vector3::new(w / 2.0, d / 2.0, h / 2.0),
        };
        let inside = b.corners().iter().all(|c| {
            let q = work.shell.to_local(c);
            (0..3).all(|i| q[i].abs() <= work.shell.half[i] + 1e-9)
        });
        let clear = path
            .iter()
            .all(|q| b.distance_outside(q) >= PATH_CLEARANCE_M);
        if inside && clear {
            work.clutter.push(b);
            let (with, with_depth) = probes.measure(&work);
            // One box too many overshoots: try another (a smaller or farther one fits).
            if mean(&with) > OVERSHOOT * cfg.fraction {
                work.clutter.pop();
            } else {
                (share, depth) = (with, with_depth);
            }
        }
    }
    work.clutter
}
