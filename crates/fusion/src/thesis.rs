//! Thesis mode: the dead reckoning of thesis-digest §4.2-4.3, with the defects of §4.4 fixed.
//!
//! Per sample: moving average of the last n accelerations (IMU axes), six-position offsets
//! subtracted when given, calibration (mean FIX-frame specific force of the rest recording:
//! gravity plus bias) subtracted in FIX, rotation chain
//! `MAP_R_IMU = MAP_R_INI * FIX_R_INI^-1 * FIX_R_IMU`, trapezoidal double integration.
//! Per accepted fix: position := ICP translation, velocity from the last two fixes,
//! `FIX_R_INI` := current `FIX_R_IMU`, `MAP_R_INI` := ICP rotation.
//!
//! Defects of the thesis code fixed here:
//! - velocity after a fix divided metres by milliseconds (1000x too small): seconds here;
//! - the 4x4 initial guess had a homogeneous corner of 1.1 (every guess scaled): poses are
//!   isometries here, the guess is exactly the estimate;
//! - a non-converged ICP set the pose to the identity: the fix is rejected and the IMU
//!   estimate kept;
//! - the six-position offsets were never applied: they are, when configured (and the map's
//!   no-op applyTransform does not exist here: the map is used in its own frame);
//! - a timestamp going backwards was treated as a 1000 ms wrap: a non-increasing stamp is
//!   skipped (counted), never integrated;
//! - the registration settings (ROR after a 0.1 m voxel grid kept 9 points; fitness epsilon 1
//!   stopped ICP after 2 iterations; no correspondence limit): thesis mode uses the working
//!   settings of design.md (frame voxel 0.05, SOR 50/3, no ROR, 1 m limit, fitness epsilon
//!   1e-6, 50 iterations) through `maploc_register::IcpParams::pcl_point_to_point()`.

use nalgebra::{UnitQuaternion, Vector3};

use maploc_geom::{ImuRecord, MonoTime, Pose};
use maploc_imu::MovingAverage;

use crate::error::FusionError;
use crate::params::ThesisParams;

/// The thesis estimator's state.
#[derive(Clone, Debug)]
pub struct ThesisEstimator {
    ma: MovingAverage,
    offsets: Vector3<f64>,
    calibration_fix: Vector3<f64>,
    map_r_ini: UnitQuaternion<f64>,
    fix_r_ini: Option<UnitQuaternion<f64>>,
    fix_r_imu: UnitQuaternion<f64>,
    x: Vector3<f64>,
    v: Vector3<f64>,
    a_prev: Option<Vector3<f64>>,
    t: Option<MonoTime>,
    last_fix: (MonoTime, Vector3<f64>),
    /// Samples skipped because their stamp did not increase.
    pub skipped_samples: u64,
}

impl ThesisEstimator {
    /// `origin`: t_map_imu at the first sample; `rest`: the rest recording (may be empty:
    /// then the calibration is gravity along FIX z).
    pub fn new(
        p: &ThesisParams,
        origin: &Pose,
        rest: &[ImuRecord],
        g: f64,
    ) -> Result<Self, FusionError> {
        let ma = MovingAverage::new(p.filter_size)
            .map_err(|_| FusionError::FilterSize(p.filter_size))?;
        let calibration_fix = if rest.is_empty() {
            Vector3::new(0.0, 0.0, g)
        } else {
            rest.iter()
                .map(|r| r.orientation * r.sample.accel)
                .sum::<Vector3<f64>>()
                / rest.len() as f64
        };
        Ok(ThesisEstimator {
            ma,
            offsets: p
                .six_position_offsets
                .map(Vector3::from)
                .unwrap_or_default(),
            calibration_fix,
            map_r_ini: origin.rotation,
            fix_r_ini: None,
            fix_r_imu: UnitQuaternion::identity(),
            x: origin.translation.vector,
            v: Vector3::zeros(),
            a_prev: None,
            t: None,
            last_fix: (MonoTime::ZERO, origin.translation.vector),
            skipped_samples: 0,
        })
    }

    /// The FIX-frame calibration vector in use (m/s^2).
    pub fn calibration(&self) -> Vector3<f64> {
        self.calibration_fix
    }

    fn map_r_imu(&self) -> UnitQuaternion<f64> {
        let ini = self.fix_r_ini.unwrap_or(self.fix_r_imu);
        self.map_r_ini * ini.inverse() * self.fix_r_imu
    }

    /// One IMU step; returns the pose estimate.
    pub fn on_imu(&mut self, r: &ImuRecord) -> Pose {
        if let Some(t0) = self.t {
            if r.sample.t <= t0 {
                self.skipped_samples += 1;
                return self.pose();
            }
        }
        self.fix_r_imu = r.orientation;
        if self.fix_r_ini.is_none() {
            self.fix_r_ini = Some(r.orientation);
            self.last_fix.0 = r.sample.t;
        }
        let a = self.ma.push(r.sample.accel) - self.offsets;
        let lin_fix = self.fix_r_imu * a - self.calibration_fix;
        let a_imu = self.fix_r_imu.inverse() * lin_fix;
        let a_map = self.map_r_imu() * a_imu;
        if let (Some(t0), Some(a0)) = (self.t, self.a_prev) {
            let dt = r.sample.t.secs_since(t0);
            let v_new = self.v + (a_map + a0) * (0.5 * dt);
            self.x += (v_new + self.v) * (0.5 * dt);
            self.v = v_new;
        }
        self.a_prev = Some(a_map);
        self.t = Some(r.sample.t);
        self.pose()
    }

    /// Reset at an accepted fix taken at `t`.
    pub fn apply_fix(&mut self, t: MonoTime, fix: &Pose) {
        let x = fix.translation.vector;
        let dt = t.secs_since(self.last_fix.0);
        self.v = if dt > 1e-6 {
            (x - self.last_fix.1) / dt
        } else {
            Vector3::zeros()
        };
        self.last_fix = (t, x);
        self.x = x;
        self.map_r_ini = fix.rotation;
        self.fix_r_ini = Some(self.fix_r_imu);
    }

    pub fn pose(&self) -> Pose {
        Pose::from_parts(self.x.into(), self.map_r_imu())
    }

    pub fn velocity(&self) -> Vector3<f64> {
        self.v
    }

    pub fn time(&self) -> Option<MonoTime> {
        self.t
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::ImuSample;

    fn rec(t_ms: f64, accel: Vector3<f64>, q: UnitQuaternion<f64>) -> ImuRecord {
        ImuRecord {
            sample: ImuSample {
                t: MonoTime::from_millis_f64(t_ms),
                accel,
                gyro: Vector3::zeros(),
                mag: None,
            },
            orientation: q,
        }
    }

    #[test]
    fn at_rest_with_calibration_the_estimate_does_not_move() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 0.7);
        let f = q.inverse() * Vector3::new(0.0, 0.0, 9.8);
        let rest: Vec<_> = (0..10).map(|i| rec(i as f64, f, q)).collect();
        let origin = Pose::translation(1.0, 2.0, 0.5);
        let mut e =
            ThesisEstimator::new(&ThesisParams::default(), &origin, &rest, 9.80665).unwrap();
        for i in 0..100 {
            e.on_imu(&rec(i as f64 * 4.0, f, q));
        }
        assert!((e.pose().translation.vector - origin.translation.vector).norm() < 1e-9);
        assert!(e.pose().rotation.angle_to(&origin.rotation) < 1e-9);
    }

    #[test]
    fn trapezoid_of_constant_acceleration_and_velocity_in_metres_per_second() {
        // Level, 1 m/s^2 of linear acceleration along FIX x = MAP x, filter size 1.
        let q = UnitQuaternion::identity();
        let p = ThesisParams {
            filter_size: 1,
            six_position_offsets: None,
        };
        let mut e = ThesisEstimator::new(&p, &Pose::identity(), &[], 9.8).unwrap();
        for i in 0..=100 {
            e.on_imu(&rec(i as f64 * 10.0, Vector3::new(1.0, 0.0, 9.8), q));
        }
        assert!((e.pose().translation.x - 0.5).abs() < 1e-9);
        // Fix 0.5 s after the start at x = 0.25: velocity 0.5 m/s (not 0.0005).
        e.apply_fix(
            MonoTime::from_millis_f64(500.0),
            &Pose::translation(0.25, 0.0, 0.0),
        );
        assert!((e.velocity().x - 0.5).abs() < 1e-12);
    }

    #[test]
    fn backwards_stamp_is_skipped_not_wrapped() {
        let q = UnitQuaternion::identity();
        let mut e =
            ThesisEstimator::new(&ThesisParams::default(), &Pose::identity(), &[], 9.8).unwrap();
        e.on_imu(&rec(10.0, Vector3::new(0.0, 0.0, 9.8), q));
        e.on_imu(&rec(5.0, Vector3::new(5.0, 0.0, 9.8), q));
        assert_eq!(e.skipped_samples, 1);
        assert_eq!(e.pose().translation.vector.norm(), 0.0);
    }

    #[test]
    fn six_position_offsets_are_applied() {
        let q = UnitQuaternion::identity();
        let p = ThesisParams {
            filter_size: 1,
            six_position_offsets: Some([0.2, 0.0, 0.0]),
        };
        let mut e = ThesisEstimator::new(&p, &Pose::identity(), &[], 9.8).unwrap();
        for i in 0..=100 {
            e.on_imu(&rec(i as f64 * 10.0, Vector3::new(0.2, 0.0, 9.8), q));
        }
        assert!(e.pose().translation.vector.norm() < 1e-12);
    }

    #[test]
    fn rotation_chain_follows_the_fix_then_the_filter() {
        let q0 = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
        let mut e =
            ThesisEstimator::new(&ThesisParams::default(), &Pose::identity(), &[], 9.8).unwrap();
        e.on_imu(&rec(0.0, Vector3::new(0.0, 0.0, 9.8), q0));
        let fix_rot = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2);
        e.apply_fix(
            MonoTime::from_millis_f64(0.0),
            &Pose::from_parts(Vector3::zeros().into(), fix_rot),
        );
        // FIX yaw of +0.1 after the fix: MAP_R_IMU = fix_rot * q0^-1 * (yaw 0.4).
        let q1 = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.4);
        e.on_imu(&rec(4.0, q1.inverse() * Vector3::new(0.0, 0.0, 9.8), q1));
        let want = fix_rot * UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.1);
        assert!(e.pose().rotation.angle_to(&want) < 1e-12);
    }
}
