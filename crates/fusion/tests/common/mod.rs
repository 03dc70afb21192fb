//! Test doubles: an analytic flight with exact IMU synthesis, an identity frame filter and a
//! registrar that returns the true pose (plus noise) when started inside its basin.

#![allow(dead_code)]

use maploc_fusion::registrar::{Effort, FrameFilter, Registrar, Registration};
use maploc_geom::pose::{exp, pose_distance};
use maploc_geom::{
    CloudFrame, ImuRecord, ImuSample, MonoTime, Point, PointCloud, Pose, Sequence, StampedPose,
    Vector6,
};
use nalgebra::{Matrix6, Translation3, UnitQuaternion, Vector3};
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::{Distribution, Normal};

pub const G: f64 = 9.80665;

/// A tilted MAP: gravity is not along -z.
pub fn map_tilt() -> UnitQuaternion<f64> {
    UnitQuaternion::from_euler_angles(0.15, -0.1, 0.3)
}

pub fn gravity_map() -> Vector3<f64> {
    map_tilt().inverse() * Vector3::new(0.0, 0.0, -G)
}

/// Figure-eight in a level world frame W, expressed in the tilted MAP; `jump` adds a pose
/// offset (teleport) from `jump_at` seconds on.
#[derive(Clone, Copy)]
pub struct Flight {
    pub period: f64,
    pub amp: f64,
    pub jump: Option<(f64, Pose)>,
}

impl Flight {
    pub fn figure_eight() -> Self {
        Flight {
            period: 8.0,
            amp: 1.0,
            jump: None,
        }
    }

    /// t_map_imu at time t (seconds) without the jump.
    pub fn smooth(&self, t: f64) -> Pose {
        // Phase with zero rate at t = 0 (the rig starts at rest), full rate after ~2 s.
        let tau = 1.0;
        let t = t * t / (t + tau);
        let w = 2.0 * std::f64::consts::PI / self.period;
        let p_w = Vector3::new(
            self.amp * (w * t).sin(),
            0.5 * self.amp * (2.0 * w * t).sin(),
            1.2 + 0.1 * (w * t).sin(),
        );
        let r_w = UnitQuaternion::from_euler_angles(
            0.1 * (w * t).sin(),
            0.08 * (2.0 * w * t).cos(),
            0.6 * (w * t).sin(),
        );
        let w_t_imu = Pose::from_parts(Translation3::from(p_w), r_w);
        let map_t_w = Pose::from_parts(Translation3::identity(), map_tilt().inverse());
        map_t_w * w_t_imu
    }

    pub fn truth(&self, t: f64) -> Pose {
        match self.jump {
            Some((at, j)) if t >= at => j * self.smooth(t),
            _ => self.smooth(t),
        }
    }
}

pub struct Noise {
    pub accel: f64,
    pub gyro: f64,
    pub accel_bias: Vector3<f64>,
    pub gyro_bias: Vector3<f64>,
}

impl Default for Noise {
    fn default() -> Self {
        Noise {
            accel: 2.0e-3,
            gyro: 2.0e-4,
            accel_bias: Vector3::new(0.03, -0.02, 0.04),
            gyro_bias: Vector3::new(0.002, -0.001, 0.0015),
        }
    }
}

fn imu_at(f: &Flight, t: f64) -> (Vector3<f64>, Vector3<f64>) {
    let h = 1e-4;
    let (pm, p0, pp) = (f.smooth(t - h), f.smooth(t), f.smooth(t + h));
    let a = (pp.translation.vector - 2.0 * p0.translation.vector + pm.translation.vector) / (h * h);
    let w = (pm.rotation.inverse() * pp.rotation).scaled_axis() / (2.0 * h);
    let accel = p0.rotation.inverse() * (a - gravity_map());
    (accel, w)
}

/// A sequence of `secs` seconds: IMU at `imu_hz`, frames at `cam_hz` (each a dummy cloud),
/// rest recording of 1 s at the origin; frame stamps are `camera_offset_s` late relative to
/// the true capture time.
pub fn sequence(
    f: &Flight,
    secs: f64,
    imu_hz: f64,
    cam_hz: f64,
    noise: &Noise,
    seed: u64,
) -> Sequence {
    sequence_with_offset(f, secs, imu_hz, cam_hz, noise, seed, 0.0)
}

/// Frames carry their true capture time as the distance between their first two points
/// (rigid transforms keep it), so the fake registrar knows which true pose to return.
pub fn time_cloud(t: f64) -> PointCloud {
    let mut pts = vec![Point::new(0.0, 0.0, 1.0), Point::new(t as f32, 0.0, 1.0)];
    pts.extend((0..200).map(|i| Point::new(i as f32 * 0.01, 0.1, 1.5)));
    PointCloud::from_points(pts)
}

pub fn cloud_time(c: &PointCloud) -> f64 {
    (c.points[1] - c.points[0]).norm() as f64
}

pub fn sequence_with_offset(
    f: &Flight,
    secs: f64,
    imu_hz: f64,
    cam_hz: f64,
    noise: &Noise,
    seed: u64,
    stamp_late_s: f64,
) -> Sequence {
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let na = Normal::new(0.0, noise.accel * imu_hz.sqrt()).unwrap();
    let ng = Normal::new(0.0, noise.gyro * imu_hz.sqrt()).unwrap();
    let sample =
        |t: f64, accel: Vector3<f64>, gyro: Vector3<f64>, rng: &mut ChaCha8Rng| ImuRecord {
            sample: ImuSample {
                t: MonoTime::from_secs_f64(t),
                accel: accel + noise.accel_bias + Vector3::from_fn(|_, _| na.sample(rng)),
                gyro: gyro + noise.gyro_bias + Vector3::from_fn(|_, _| ng.sample(rng)),
                mag: None,
            },
            orientation: UnitQuaternion::identity(),
        };
    let origin = f.truth(0.0);
    let rest_f = origin.rotation.inverse() * (-gravity_map());
    let calibration = (0..imu_hz as usize)
        .map(|k| sample(k as f64 / imu_hz, rest_f, Vector3::zeros(), &mut rng))
        .collect();
    let n_imu = (secs * imu_hz) as usize;
    let imu = (0..=n_imu)
        .map(|k| {
            let t = k as f64 / imu_hz;
            let (a, w) = imu_at(f, t);
            let mut r = sample(t, a, w, &mut rng);
            // Thesis mode reads FIX_R_IMU: FIX = level world, so FIX_R_IMU = W_R_IMU.
            r.orientation = map_tilt() * f.smooth(t).rotation;
            r
        })
        .collect();
    let n_cam = (secs * cam_hz) as usize;
    let frames = (1..n_cam)
        .map(|k| {
            let t = k as f64 / cam_hz;
            CloudFrame {
                t: MonoTime::from_secs_f64(t - stamp_late_s),
                cloud: time_cloud(t),
            }
        })
        .collect();
    let ground_truth = (0..=n_imu)
        .map(|k| {
            let t = k as f64 / imu_hz;
            StampedPose {
                t: MonoTime::from_secs_f64(t),
                pose: f.truth(t),
            }
        })
        .collect();
    let _ = rng.random::<u8>();
    Sequence {
        frames,
        imu,
        origin,
        calibration,
        ground_truth,
    }
}

pub struct PassThrough;
impl FrameFilter for PassThrough {
    fn filter(&mut self, input: &PointCloud, out: &mut PointCloud) {
        out.clear();
        out.points.extend_from_slice(&input.points);
        out.set_unorganized();
    }
}

/// Returns truth(t) * exp(noise) when the initial guess is within the basin, else stays
/// near the guess with a poor inlier ratio. The frame's true time comes from `cloud_time`.
pub struct FakeIcp {
    pub flight: Flight,
    pub t: f64,
    pub sigma_rot: f64,
    pub sigma_trans: f64,
    pub basin_m: f64,
    pub basin_rad: f64,
    /// Information of translation along IMU x scaled by this (corridor when tiny).
    pub x_information_scale: f64,
    seed: u64,
    pub calls: usize,
}

impl FakeIcp {
    pub fn new(flight: Flight, seed: u64) -> Self {
        FakeIcp {
            flight,
            t: 0.0,
            sigma_rot: 0.002,
            sigma_trans: 0.004,
            basin_m: 0.3,
            basin_rad: 0.4,
            x_information_scale: 1.0,
            seed,
            calls: 0,
        }
    }
}

impl Registrar for FakeIcp {
    fn align(
        &mut self,
        src: &PointCloud,
        initial: &Pose,
        effort: Effort,
    ) -> Result<Registration, maploc_fusion::FusionError> {
        self.calls += 1;
        self.t = cloud_time(src);
        let truth = self.flight.truth(self.t);
        let (dt, dr) = pose_distance(initial, &truth);
        // The error is the frame's, whatever the start or the number of calls before (real
        // ICP's error comes from the frame and the map): one stream per frame.
        let frame_key = (self.t * 1e6).round() as u64;
        let mut rng =
            ChaCha8Rng::seed_from_u64(self.seed ^ frame_key.wrapping_mul(0x9E37_79B9_7F4A_7C15));
        let n = Normal::new(0.0, 1.0).unwrap();
        let mut d = Vector6::from_fn(|i, _| {
            n.sample(&mut rng)
                * if i < 3 {
                    self.sigma_rot
                } else {
                    self.sigma_trans
                }
        });
        let mut info = Matrix6::zeros();
        for i in 0..6 {
            let s = if i < 3 {
                self.sigma_rot
            } else {
                self.sigma_trans
            };
            info[(i, i)] = 1.0 / (s * s);
        }
        info[(3, 3)] *= self.x_information_scale;
        if self.x_information_scale < 1.0 {
            // Along the weak axis the result stays where it started.
            let start_err = maploc_geom::pose::right_difference(&truth, initial);
            d[3] = start_err[3];
        }
        let inside = dt < self.basin_m && dr < self.basin_rad;
        let (transform, ratio, rmse) = if inside {
            (truth * exp(&d), 0.99, 0.01)
        } else {
            (*initial, 0.3 + 0.1 * rng.random::<f64>(), 0.06)
        };
        let cov = info.try_inverse().unwrap();
        Ok(Registration {
            transform,
            iterations: if effort == Effort::Coarse { 5 } else { 20 },
            converged: true,
            fitness: rmse * rmse,
            correspondences: 1000,
            inlier_ratio: ratio,
            inlier_rmse: rmse,
            // Raw information over-confident by the default inflation, as real ICP's is: the
            // localizer's inflated fix covariance is then the true one (plus its floor).
            information: info
                * maploc_fusion::params::MeasurementParams::default().covariance_inflation,
            covariance: cov,
        })
    }
}
