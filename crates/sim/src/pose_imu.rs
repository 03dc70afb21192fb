//! An IMU stream synthesized from a trajectory of poses (a dataset without an IMU): a uniform
//! cubic B-spline through the poses — cumulative on SO(3) for the attitude — is C2, so its
//! second derivative and its angular rate are continuous and give the specific force and the
//! gyro reading; the PhidgetSpatial's errors are then added by [`crate::imu::ImuSynth`], as the
//! simulator does. The poses are `T_world_imu` in a level WORLD (z up, gravity along -z).
//!
//! The spline approximates rather than interpolates: its control points are the poses resampled
//! every `knot_s`, so the jitter of tracked poses (a KinectFusion run, mocap) is smoothed over
//! about one knot instead of being differentiated twice. The curve departs from smooth poses by
//! about `a knot_s^2 / 6` (a the acceleration); the IMU is exact for the spline itself, which
//! [`PoseSpline::motion`] returns.

use maploc_geom::{ImuRecord, ImuSample, MonoTime, Pose, StampedPose};
use maploc_imu::Madgwick;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;

use crate::config::ImuConfig;
use crate::imu::{ImuSynth, TrueBias};
use crate::trajectory::MotionState;
use crate::SimError;

/// A C2 pose curve: uniform cubic B-spline, knots `dt` apart from `t0` (seconds).
#[derive(Clone, Debug, PartialEq)]
pub struct PoseSpline {
    t0: f64,
    dt: f64,
    /// Control points, one extrapolated beyond each end so the curve spans the poses.
    positions: Vec<Vector3<f64>>,
    rotations: Vec<UnitQuaternion<f64>>,
}

/// Cumulative cubic B-spline basis B~1..B~3 and their first and second derivatives in `u`.
fn basis(u: f64) -> [[f64; 3]; 3] {
    let (u2, u3) = (u * u, u * u * u);
    [
        [
            (5.0 + 3.0 * u - 3.0 * u2 + u3) / 6.0,
            (1.0 + 3.0 * u + 3.0 * u2 - 2.0 * u3) / 6.0,
            u3 / 6.0,
        ],
        [
            (3.0 - 6.0 * u + 3.0 * u2) / 6.0,
            (3.0 + 6.0 * u - 6.0 * u2) / 6.0,
            0.5 * u2,
        ],
        [u - 1.0, 1.0 - 2.0 * u, u],
    ]
}

/// The pose at `t` by linear interpolation of position and slerp of attitude between the
/// bracketing poses (`poses` sorted, `t` within their span).
fn interpolate(poses: &[(f64, Pose)], t: f64) -> Pose {
    let i = poses
        .partition_point(|(ti, _)| *ti <= t)
        .clamp(1, poses.len() - 1);
    let ((ta, a), (tb, b)) = (poses[i - 1], poses[i]);
    let s = if tb > ta {
        ((t - ta) / (tb - ta)).clamp(0.0, 1.0)
    } else {
        0.0
    };
    maploc_geom::pose::interpolate(&a, &b, s)
}

impl PoseSpline {
    /// Fits the spline to poses `(t_s, T_world_imu)` in time order, knots `knot_s` apart.
    pub fn fit(poses: &[(f64, Pose)], knot_s: f64) -> Result<Self, SimError> {
        let bad = |why: String| SimError::Config {
            field: "poses",
            why,
        };
        if !(knot_s.is_finite() && knot_s > 0.0) {
            return Err(SimError::Config {
                field: "knot_s",
                why: format!("{knot_s}: the knot spacing must be > 0 s"),
            });
        }
        if poses.len() < 2 {
            return Err(bad(format!(
                "{} poses: a spline needs at least 2",
                poses.len()
            )));
        }
        if let Some(i) = poses.windows(2).position(|w| w[1].0 <= w[0].0) {
            return Err(bad(format!(
                "pose {} at {} s does not come after pose {} at {} s",
                i + 1,
                poses[i + 1].0,
                i,
                poses[i].0
            )));
        }
        let (t0, t_end) = (poses[0].0, poses[poses.len() - 1].0);
        let segments = ((t_end - t0) / knot_s).ceil().max(1.0) as usize;
        let dt = (t_end - t0) / segments as f64;
        let knots: Vec<Pose> = (0..=segments)
            .map(|j| interpolate(poses, t0 + j as f64 * dt))
            .collect();
        // Linear extrapolation one knot beyond each end: the curve then starts and ends with
        // the poses' own velocity and no spurious acceleration.
        let extrapolate = |a: &Pose, b: &Pose| {
            let p = 2.0 * a.translation.vector - b.translation.vector;
            let r = a.rotation * (a.rotation.inverse() * b.rotation).inverse();
            Pose::from_parts(Translation3::from(p), r)
        };
        let first = extrapolate(&knots[0], &knots[1]);
        let last = extrapolate(&knots[segments], &knots[segments - 1]);
        let all: Vec<Pose> = std::iter::once(first)
            .chain(knots)
            .chain(std::iter::once(last))
            .collect();
        Ok(PoseSpline {
            t0,
            dt,
            positions: all.iter().map(|p| p.translation.vector).collect(),
            rotations: all.iter().map(|p| p.rotation).collect(),
        })
    }

    /// First and last time of the curve, seconds.
    pub fn span(&self) -> (f64, f64) {
        let segments = self.positions.len() - 3;
        (self.t0, self.t0 + segments as f64 * self.dt)
    }

    /// Position, velocity, acceleration, attitude and body rate at `t` (clamped to the span).
    pub fn motion(&self, t: f64) -> MotionState {
        let segments = self.positions.len() - 3;
        let x = ((t - self.t0) / self.dt).clamp(0.0, segments as f64);
        let s = (x.floor() as usize).min(segments - 1);
        let u = x - s as f64;
        let [b, db, ddb] = basis(u);
        let p = &self.positions[s..s + 4];
        let mut position = p[0];
        let mut velocity = Vector3::zeros();
        let mut acceleration = Vector3::zeros();
        for j in 0..3 {
            let d = p[j + 1] - p[j];
            position += b[j] * d;
            velocity += db[j] / self.dt * d;
            acceleration += ddb[j] / (self.dt * self.dt) * d;
        }
        let r = &self.rotations[s..s + 4];
        let mut rotation = r[0];
        let mut omega_body = Vector3::zeros();
        for j in 0..3 {
            let d = (r[j].inverse() * r[j + 1]).scaled_axis();
            let a = UnitQuaternion::from_scaled_axis(b[j] * d);
            rotation *= a;
            // R^T dR/dt of a product of exponentials, one factor at a time.
            omega_body = a.inverse() * omega_body + db[j] / self.dt * d;
        }
        MotionState {
            position,
            velocity,
            acceleration,
            rotation,
            omega_body,
        }
    }
}

/// What [`imu_from_poses`] makes.
#[derive(Clone, Debug, PartialEq)]
pub struct PoseImu {
    /// Samples over the poses' span at `rate_hz`, stamped on the poses' clock.
    pub imu: Vec<ImuRecord>,
    /// The rest recording at the start pose, `calibration_s` long, on its own clock (zero at
    /// its first sample) and ending one period before the flight, as the simulator's.
    pub calibration: Vec<ImuRecord>,
    /// Biases in effect for each flight sample.
    pub biases: Vec<TrueBias>,
    /// The spline the samples follow.
    pub spline: PoseSpline,
}

/// Synthesizes the IMU for `poses` (`T_world_imu`, level WORLD, gravity `cfg.gravity_mps2`
/// along -z): spline with knots `knot_s` apart, then the PhidgetSpatial's errors from
/// `cfg.noise` (off for the exact derivatives), deterministic for `seed`. The records'
/// orientation is our Madgwick's, run over the rest recording then the flight as a recorder
/// runs it; there is no magnetometer.
pub fn imu_from_poses(
    poses: &[StampedPose],
    cfg: &ImuConfig,
    knot_s: f64,
    seed: u64,
) -> Result<PoseImu, SimError> {
    if !(cfg.rate_hz.is_finite() && cfg.rate_hz > 0.0) {
        return Err(SimError::Config {
            field: "imu.rate_hz",
            why: format!("{}: must be > 0", cfg.rate_hz),
        });
    }
    let timed: Vec<(f64, Pose)> = poses.iter().map(|p| (p.t.as_secs_f64(), p.pose)).collect();
    let spline = PoseSpline::fit(&timed, knot_s)?;
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    let mut synth = ImuSynth::new(cfg, &mut rng);
    let mut ahrs = Madgwick::new(cfg.madgwick);
    let g = cfg.gravity_mps2;
    let period_ns = (1e9 / cfg.rate_hz).round() as i64;
    let start = spline.motion(spline.span().0);
    let n_cal = (cfg.calibration_s * cfg.rate_hz).round().max(0.0) as i64;
    let mut calibration = Vec::with_capacity(n_cal as usize);
    let rest_force = start.rotation.inverse() * Vector3::new(0.0, 0.0, g);
    for k in 0..n_cal {
        let (s, _) = synth.measure(
            MonoTime(k * period_ns),
            &rest_force,
            &Vector3::zeros(),
            &start.rotation,
            false,
            &mut rng,
        );
        let orientation = ahrs.update(&ImuSample {
            t: MonoTime((k - n_cal) * period_ns),
            ..s
        });
        calibration.push(ImuRecord {
            sample: s,
            orientation,
        });
    }
    let first = poses[0].t;
    let span_ns = poses[poses.len() - 1].t - first;
    let n = span_ns / period_ns + 1;
    let mut imu = Vec::with_capacity(n as usize);
    let mut biases = Vec::with_capacity(n as usize);
    for k in 0..n {
        let t = MonoTime(first.nanos() + k * period_ns);
        let m = spline.motion(t.as_secs_f64());
        let (s, b) = synth.measure(
            t,
            &m.specific_force(g),
            &m.omega_body,
            &m.rotation,
            false,
            &mut rng,
        );
        let orientation = ahrs.update(&ImuSample {
            t: MonoTime(k * period_ns),
            ..s
        });
        imu.push(ImuRecord {
            sample: s,
            orientation,
        });
        biases.push(b);
    }
    Ok(PoseImu {
        imu,
        calibration,
        biases,
        spline,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::pose::pose_distance;

    /// A smooth flight with every axis moving, in closed form.
    fn truth(t: f64) -> Pose {
        let p = Vector3::new(t.sin(), 0.5 * (2.0 * t).sin(), 1.2 + 0.2 * t.cos());
        let r = UnitQuaternion::from_euler_angles(
            0.2 * (1.3 * t).sin(),
            0.1 * t.cos(),
            0.5 * (0.7 * t).sin() + 0.3 * t,
        );
        Pose::from_parts(Translation3::from(p), r)
    }

    fn poses(rate_hz: f64, seconds: f64) -> Vec<StampedPose> {
        (0..=(rate_hz * seconds) as i64)
            .map(|k| {
                let t = k as f64 / rate_hz;
                StampedPose {
                    t: MonoTime::from_secs_f64(2.0 + t),
                    pose: truth(t),
                }
            })
            .collect()
    }

    fn exact() -> ImuConfig {
        let mut cfg = ImuConfig::default();
        cfg.noise.enabled = false;
        cfg
    }

    #[test]
    fn the_imu_integrated_back_reproduces_the_poses() {
        let cfg = exact();
        let given = poses(30.0, 6.0);
        let out = imu_from_poses(&given, &cfg, 0.1, 1).unwrap();
        assert_eq!(out.imu.len(), 6 * 250 + 1);
        assert_eq!(out.imu[0].sample.t, given[0].t);
        let start = out.spline.motion(given[0].t.as_secs_f64());
        let gravity = Vector3::new(0.0, 0.0, -cfg.gravity_mps2);
        let (mut p, mut v, mut r) = (start.position, start.velocity, start.rotation);
        let mut worst = (0.0f64, 0.0f64);
        let mut next = 1;
        for w in out.imu.windows(2) {
            let (a, b) = (&w[0].sample, &w[1].sample);
            let dt = (b.t - a.t) as f64 * 1e-9;
            let r_next = r * UnitQuaternion::from_scaled_axis(0.5 * (a.gyro + b.gyro) * dt);
            let acc = 0.5 * (r * a.accel + r_next * b.accel) + gravity;
            p += v * dt + 0.5 * acc * dt * dt;
            v += acc * dt;
            r = r_next;
            while next < given.len() && given[next].t <= b.t {
                if given[next].t == b.t {
                    let (dt_m, dr) = pose_distance(
                        &Pose::from_parts(Translation3::from(p), r),
                        &given[next].pose,
                    );
                    worst = (worst.0.max(dt_m), worst.1.max(dr.to_degrees()));
                }
                next += 1;
            }
        }
        // Integrated over 6 s with no fix: millimetres and hundredths of a degree.
        assert!(worst.0 < 0.01 && worst.1 < 0.1, "{worst:?}");
        assert!(worst.0 > 0.0, "some frame stamps coincide with IMU stamps");
    }

    #[test]
    fn the_spline_follows_smooth_poses_and_their_derivatives() {
        let given = poses(30.0, 6.0);
        let timed: Vec<(f64, Pose)> = given.iter().map(|p| (p.t.as_secs_f64(), p.pose)).collect();
        let spline = PoseSpline::fit(&timed, 0.1).unwrap();
        for t in [0.5, 1.7, 3.0, 5.2] {
            let m = spline.motion(2.0 + t);
            let (dp, dr) = pose_distance(&m.pose(), &truth(t));
            // The approximation's own error, about a knot^2 / 6 with a up to 4 m/s^2 here.
            assert!(
                dp < 7e-3 && dr.to_degrees() < 0.2,
                "t = {t}: {dp} m {dr} rad"
            );
            // Central differences of the closed form.
            let h = 1e-3;
            let acc = (truth(t + h).translation.vector - 2.0 * truth(t).translation.vector
                + truth(t - h).translation.vector)
                / (h * h);
            assert!(
                (m.acceleration - acc).norm() < 0.1 * acc.norm().max(1.0),
                "t = {t}"
            );
            let w = (truth(t).rotation.inverse() * truth(t + h).rotation).scaled_axis() / h;
            assert!(
                (m.omega_body - w).norm() < 0.05,
                "t = {t}: {:?} vs {w:?}",
                m.omega_body
            );
        }
        assert_eq!(spline.span(), (2.0, 8.0));
    }

    #[test]
    fn the_rest_recording_reads_gravity_at_the_start_attitude() {
        let out = imu_from_poses(&poses(30.0, 1.0), &exact(), 0.1, 1).unwrap();
        assert_eq!(out.calibration.len(), 500);
        let up_in_body = truth(0.0).rotation.inverse() * Vector3::new(0.0, 0.0, 9.81);
        let start = out.spline.motion(2.0).rotation.inverse() * Vector3::new(0.0, 0.0, 9.81);
        for c in &out.calibration {
            assert_eq!(c.sample.accel, start);
            assert_eq!(c.sample.gyro, Vector3::zeros());
        }
        assert!((start - up_in_body).norm() < 0.05);
    }

    #[test]
    fn noise_follows_the_phidget_model_and_the_seed() {
        let given = poses(30.0, 2.0);
        let noisy = imu_from_poses(&given, &ImuConfig::default(), 0.1, 7).unwrap();
        let clean = imu_from_poses(&given, &exact(), 0.1, 7).unwrap();
        assert_eq!(
            noisy,
            imu_from_poses(&given, &ImuConfig::default(), 0.1, 7).unwrap()
        );
        let diff: Vec<f64> = noisy
            .imu
            .iter()
            .zip(&clean.imu)
            .zip(&noisy.biases)
            .map(|((n, c), b)| (n.sample.accel - c.sample.accel - b.accel).x)
            .collect();
        let rms = (diff.iter().map(|d| d * d).sum::<f64>() / diff.len() as f64).sqrt();
        let white = ImuConfig::default().noise.accel_white_mps2;
        // Quantization adds a little to the white noise.
        assert!(rms > 0.8 * white && rms < 1.3 * white, "{rms} vs {white}");
    }

    #[test]
    fn unusable_poses_are_refused_with_the_reason() {
        let one = poses(30.0, 0.0);
        let e = imu_from_poses(&one, &exact(), 0.1, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("at least 2"), "{e}");
        let mut back = poses(30.0, 1.0);
        back.swap(3, 4);
        let e = imu_from_poses(&back, &exact(), 0.1, 1)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("pose 4") && e.contains("does not come after pose 3"),
            "{e}"
        );
        let e = imu_from_poses(&poses(30.0, 1.0), &exact(), 0.0, 1)
            .unwrap_err()
            .to_string();
        assert!(e.contains("knot"), "{e}");
    }
}
