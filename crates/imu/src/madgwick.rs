//! Madgwick AHRS with the semantics of ROS `imu_filter_madgwick` (world frame ENU).
//!
//! Frames and units:
//! - Input: an [`ImuSample`] in the IMU body frame; accelerometer is specific force in m/s^2
//!   (at rest it points **up**: +9.81 on the up axis), gyro rad/s, magnetometer gauss.
//! - Output: `FIX_R_IMU`, the attitude of the body in the filter's ENU world frame FIX
//!   (x east, y north, z up), i.e. the rotation mapping body vectors into FIX. Hamilton.
//!
//! Behaviour copied from the ROS node:
//! - the first sample initialises the attitude "statelessly" from the accelerometer (up) and the
//!   magnetometer (north-and-down); with `use_mag` that first step waits for a finite, usable mag;
//! - the time step is the difference of successive sample stamps;
//! - a sample whose magnetometer is missing, non-finite or all-zero falls back to the
//!   gyro + accelerometer update;
//! - an all-zero accelerometer sample skips the accelerometer (and magnetometer) correction.
//!
//! Additions for robustness (the ROS node would produce NaNs): a non-finite accelerometer is
//! treated as all-zero; a sample with a non-finite gyro, or a stamp that does not advance, leaves
//! the attitude unchanged (the stamp is still taken as the new reference time).
//!
//! The gradient step is the one of Madgwick's report for a general earth-frame reference
//! direction `d`: `f(q) = R(q)^T d - s` with the rotation matrix written in the form that uses the
//! unit-norm constraint on its diagonal (`1 - 2(y^2 + z^2)`, ...), as the ROS code does.
//! Everything is on the stack: no allocation per sample.

use maploc_geom::{ImuSample, MonoTime};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

/// Tesla per gauss: the ROS initialisation threshold is stated for a field in tesla.
const TESLA_PER_GAUSS: f64 = 1e-4;
/// ROS `StatelessOrientation`: below this norm of `mag (T) x accel (m/s^2)` the east direction
/// is undefined and initialisation is refused.
const MIN_EAST_NORM: f64 = 1e-7;
/// Gradient norms below this are rounding noise (see `Madgwick::step`).
const MIN_GRADIENT_NORM: f64 = 1e-10;

/// Filter parameters (ROS `imu_filter_madgwick` names and defaults).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct MadgwickParams {
    /// Madgwick's beta (ROS `gain`), dimensionless step of the gradient correction per second.
    pub beta: f64,
    /// Gyro drift bias gain (ROS `zeta`), rad/s; 0 disables bias estimation.
    pub zeta: f64,
    /// Use the magnetometer (MARG update) when a sample carries a valid one.
    pub use_mag: bool,
}

impl Default for MadgwickParams {
    fn default() -> Self {
        MadgwickParams {
            beta: 0.1,
            zeta: 0.0,
            use_mag: true,
        }
    }
}

/// The filter state. Feed samples in time order with [`Madgwick::update`].
#[derive(Clone, Debug)]
pub struct Madgwick {
    params: MadgwickParams,
    /// `FIX_R_IMU` as a raw quaternion (kept unit after every step).
    q: Quaternion<f64>,
    /// Estimated gyro bias, rad/s, body frame (only moves when `zeta != 0`).
    gyro_bias: Vector3<f64>,
    last_t: Option<MonoTime>,
}

impl Madgwick {
    pub fn new(params: MadgwickParams) -> Self {
        Madgwick {
            params,
            q: Quaternion::identity(),
            gyro_bias: Vector3::zeros(),
            last_t: None,
        }
    }

    pub fn params(&self) -> &MadgwickParams {
        &self.params
    }

    /// True once the attitude has been initialised from a sample.
    pub fn is_initialized(&self) -> bool {
        self.last_t.is_some()
    }

    /// Current `FIX_R_IMU` (identity before initialisation).
    pub fn orientation(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::new_unchecked(self.q)
    }

    /// Current gyro bias estimate, rad/s, body frame.
    pub fn gyro_bias(&self) -> Vector3<f64> {
        self.gyro_bias
    }

    /// Forgets the state; the next sample initialises again.
    pub fn reset(&mut self) {
        *self = Madgwick::new(self.params);
    }

    /// Sets the attitude (e.g. from a known start) and the reference time of the next step.
    pub fn set_orientation(&mut self, q: UnitQuaternion<f64>, t: MonoTime) {
        self.q = q.into_inner();
        self.last_t = Some(t);
    }

    /// Processes one sample and returns the new `FIX_R_IMU`. Before initialisation succeeds
    /// (see the module doc) the sample is skipped and identity is returned.
    pub fn update(&mut self, s: &ImuSample) -> UnitQuaternion<f64> {
        let accel = if finite(&s.accel) {
            s.accel
        } else {
            Vector3::zeros()
        };
        let mag = if self.params.use_mag {
            s.mag.filter(|m| finite(m) && *m != Vector3::zeros())
        } else {
            None
        };

        let Some(last_t) = self.last_t else {
            let init = if self.params.use_mag {
                // The ROS node waits for a finite magnetometer before initialising.
                mag.and_then(|m| stateless_orientation(&accel, &m))
            } else {
                stateless_orientation_accel(&accel)
            };
            if let Some(q) = init {
                self.q = q.into_inner();
                self.last_t = Some(s.t);
            }
            return self.orientation();
        };

        let dt = s.t.secs_since(last_t);
        self.last_t = Some(s.t);
        // `dt` NaN cannot happen (integer stamps); zero or negative means no time passed.
        if dt <= 0.0 || !finite(&s.gyro) {
            return self.orientation();
        }
        self.step(&s.gyro, &accel, mag.as_ref(), dt);
        self.orientation()
    }

    /// One Madgwick step of length `dt` seconds.
    fn step(
        &mut self,
        gyro: &Vector3<f64>,
        accel: &Vector3<f64>,
        mag: Option<&Vector3<f64>>,
        dt: f64,
    ) {
        let q = self.q;
        let mut g = *gyro;
        let mut q_dot;
        if *accel != Vector3::zeros() {
            let a = accel.normalize();
            let mut step = gradient(&q, &Vector3::z(), &a);
            if let Some(m) = mag {
                let m = m.normalize();
                // Reference field: the measured one rotated into FIX, its horizontal part laid
                // onto north (ENU y), which removes the inclination from the heading error.
                let h = q * Quaternion::from_imag(m) * q.conjugate();
                let h = h.imag();
                let b = Vector3::new(0.0, (h.x * h.x + h.y * h.y).sqrt(), h.z);
                step += gradient(&q, &b, &m);
            }
            // Madgwick normalizes the gradient, so any non-zero gradient moves the attitude by
            // beta * dt. Below MIN_GRADIENT_NORM it is rounding noise (measurements agree with the
            // attitude to ~1e-10 rad): normalizing it would dither an exact attitude.
            let n = step.norm();
            if n > MIN_GRADIENT_NORM {
                step /= n;
            } else {
                step = Quaternion::new(0.0, 0.0, 0.0, 0.0);
            }
            if self.params.zeta != 0.0 {
                // Gyro error implied by the correction direction: 2 q^* (x) step.
                let w_err = (q.conjugate() * step).imag() * 2.0;
                self.gyro_bias += w_err * dt * self.params.zeta;
                g -= self.gyro_bias;
            }
            q_dot = q * Quaternion::from_imag(g) * 0.5;
            q_dot -= step * self.params.beta;
        } else {
            q_dot = q * Quaternion::from_imag(g) * 0.5;
        }
        let next = q + q_dot * dt;
        let n = next.norm();
        if n > 0.0 && n.is_finite() {
            self.q = next / n;
        }
    }
}

fn finite(v: &Vector3<f64>) -> bool {
    v.iter().all(|x| x.is_finite())
}

/// `J^T f` for `f(q) = R(q)^T d - s` (Madgwick's form of `R`), as a quaternion.
///
/// With the homogeneous form `h(q) = q^* (x) d (x) q`, `dh/dq_i = e_i^* d q + q^* d e_i`;
/// Madgwick's form differs by `(1 - |q|^2) d`, whose gradient adds `-2 q (d . f)`.
fn gradient(q: &Quaternion<f64>, d: &Vector3<f64>, s: &Vector3<f64>) -> Quaternion<f64> {
    let dq = Quaternion::from_imag(*d);
    let qc = q.conjugate();
    let f = (qc * dq * q).imag() - s;
    let basis = [
        Quaternion::new(1.0, 0.0, 0.0, 0.0),
        Quaternion::new(0.0, 1.0, 0.0, 0.0),
        Quaternion::new(0.0, 0.0, 1.0, 0.0),
        Quaternion::new(0.0, 0.0, 0.0, 1.0),
    ];
    let qc_d = qc * dq;
    let d_q = dq * q;
    let mut out = [0.0; 4];
    for (o, e) in out.iter_mut().zip(basis.iter()) {
        let col = (e.conjugate() * d_q + qc_d * e).imag();
        *o = col.dot(&f);
    }
    let radial = -2.0 * d.dot(&f);
    // nalgebra's Quaternion::new takes (w, i, j, k).
    Quaternion::new(
        out[0] + radial * q.w,
        out[1] + radial * q.i,
        out[2] + radial * q.j,
        out[3] + radial * q.k,
    )
}

/// ROS `StatelessOrientation::computeOrientation` for ENU: the world axes seen from the body
/// are east = mag x up, north = up x east, up = accel. `None` when the accelerometer is zero or
/// the east direction is undefined (field parallel to gravity: mag x accel below 1e-7 with mag
/// in tesla).
pub fn stateless_orientation(
    accel: &Vector3<f64>,
    mag_gauss: &Vector3<f64>,
) -> Option<UnitQuaternion<f64>> {
    let east = (mag_gauss * TESLA_PER_GAUSS).cross(accel);
    let east_norm = east.norm();
    if east_norm.is_nan() || east_norm < MIN_EAST_NORM {
        return None;
    }
    let up = accel.try_normalize(0.0)?;
    let east = east / east_norm;
    let north = up.cross(&east);
    Some(from_world_axes_in_body(&east, &north, &up))
}

/// Initial attitude from the accelerometer alone (no usable magnetometer): the smallest rotation
/// taking the measured up direction onto FIX z, so the heading is the body's own.
/// `None` for a zero accelerometer (free fall: gravity unknown).
pub fn stateless_orientation_accel(accel: &Vector3<f64>) -> Option<UnitQuaternion<f64>> {
    let up = accel.try_normalize(0.0)?;
    // rotation_between returns None for opposite vectors (upside down): turn about body x.
    Some(
        UnitQuaternion::rotation_between(&up, &Vector3::z()).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        }),
    )
}

/// `FIX_R_IMU` whose rows are the FIX axes expressed in the body frame.
fn from_world_axes_in_body(
    east: &Vector3<f64>,
    north: &Vector3<f64>,
    up: &Vector3<f64>,
) -> UnitQuaternion<f64> {
    let r = nalgebra::Matrix3::from_rows(&[east.transpose(), north.transpose(), up.transpose()]);
    UnitQuaternion::from_rotation_matrix(&nalgebra::Rotation3::from_matrix_unchecked(r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;
    use std::f64::consts::FRAC_PI_2;

    /// A field with 60 deg inclination, 0.5 gauss, in FIX (north, down).
    fn field_fix() -> Vector3<f64> {
        let inc = 60f64.to_radians();
        Vector3::new(0.0, inc.cos(), -inc.sin()) * 0.5
    }

    fn sample_at(t_ms: i64, r: &UnitQuaternion<f64>, gyro: Vector3<f64>, mag: bool) -> ImuSample {
        ImuSample {
            t: MonoTime::from_micros(t_ms * 1000),
            accel: r.inverse() * Vector3::new(0.0, 0.0, 9.81),
            gyro,
            mag: mag.then(|| r.inverse() * field_fix()),
        }
    }

    #[test]
    fn stateless_orientation_of_level_north_facing_body_is_a_yaw_of_90_deg() {
        // Body x pointing north means FIX_R_IMU = yaw +90 deg (body x -> FIX y).
        let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), FRAC_PI_2);
        let s = sample_at(0, &r, Vector3::zeros(), true);
        let q = stateless_orientation(&s.accel, &s.mag.unwrap()).unwrap();
        assert!(q.angle_to(&r) < 1e-9, "{q:?}");
    }

    #[test]
    fn stateless_orientation_refuses_field_parallel_to_gravity() {
        let a = Vector3::new(0.0, 0.0, 9.81);
        assert!(stateless_orientation(&a, &Vector3::new(0.0, 0.0, -0.5)).is_none());
        assert!(stateless_orientation(&Vector3::zeros(), &Vector3::new(0.0, 0.5, -0.5)).is_none());
        assert!(stateless_orientation_accel(&Vector3::zeros()).is_none());
    }

    #[test]
    fn first_step_waits_for_a_finite_mag_when_use_mag() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.0);
        let mut f = Madgwick::new(MadgwickParams::default());
        let mut s = sample_at(0, &r, Vector3::zeros(), false);
        f.update(&s);
        assert!(!f.is_initialized());
        s.mag = Some(Vector3::new(f64::NAN, 0.0, 0.0));
        f.update(&s);
        assert!(!f.is_initialized());
        let s = sample_at(4, &r, Vector3::zeros(), true);
        let q = f.update(&s);
        assert!(f.is_initialized());
        assert!(q.angle_to(&r) < 1e-9);
    }

    #[test]
    fn imu_only_initialises_level_without_mag() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 0.0);
        let mut f = Madgwick::new(MadgwickParams {
            use_mag: false,
            ..Default::default()
        });
        let q = f.update(&sample_at(0, &r, Vector3::zeros(), true));
        assert!(f.is_initialized());
        // Same gravity direction; heading is arbitrary, so compare the up axis only.
        let up_est = q.inverse() * Vector3::z();
        let up_true = r.inverse() * Vector3::z();
        assert!((up_est - up_true).norm() < 1e-9);
    }

    #[test]
    fn exact_attitude_is_a_fixed_point() {
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 2.0);
        let mut f = Madgwick::new(MadgwickParams::default());
        for k in 0..100 {
            let q = f.update(&sample_at(k * 4, &r, Vector3::zeros(), true));
            assert!(q.angle_to(&r) < 1e-12, "step {k}: {}", q.angle_to(&r));
        }
    }

    #[test]
    fn yaw_integrates_the_gyro() {
        // Level, no mag, 0.5 rad/s about z for 2 s at 250 Hz: yaw 1 rad, accel consistent.
        let mut f = Madgwick::new(MadgwickParams {
            use_mag: false,
            ..Default::default()
        });
        let w = 0.5;
        for k in 0..=500 {
            let yaw = w * k as f64 * 0.004;
            let r = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), yaw);
            f.update(&sample_at(k * 4, &r, Vector3::new(0.0, 0.0, w), false));
        }
        let (roll, pitch, yaw) = f.orientation().euler_angles();
        assert!((yaw - 1.0).abs() < 1e-3, "yaw {yaw}");
        assert!(roll.abs() < 1e-6 && pitch.abs() < 1e-6);
    }

    #[test]
    fn missing_mag_falls_back_to_imu_update_and_zero_accel_skips_correction() {
        let r0 = UnitQuaternion::identity();
        let mut f = Madgwick::new(MadgwickParams::default());
        f.update(&sample_at(0, &r0, Vector3::zeros(), true));
        // A wrong gyro of 0.1 rad/s about x for 1 s with zero accel: pure integration.
        for k in 1..=250 {
            let mut s = sample_at(k * 4, &r0, Vector3::new(0.1, 0.0, 0.0), k % 2 == 0);
            s.accel = Vector3::zeros();
            if k % 3 == 0 {
                s.mag = Some(Vector3::zeros());
            }
            f.update(&s);
        }
        assert!((f.orientation().angle() - 0.1).abs() < 1e-6);
        // Then at rest with accel and no mag, the tilt converges back to level.
        for k in 251..=2750 {
            f.update(&sample_at(k * 4, &r0, Vector3::zeros(), false));
        }
        let up = f.orientation().inverse() * Vector3::z();
        assert!(up.z > (0.5f64).to_radians().cos(), "{up:?}");
    }

    #[test]
    fn non_advancing_stamp_and_nan_gyro_leave_attitude_unchanged() {
        let r = UnitQuaternion::from_euler_angles(0.1, 0.2, 0.3);
        let mut f = Madgwick::new(MadgwickParams::default());
        let q0 = f.update(&sample_at(10, &r, Vector3::zeros(), true));
        let q1 = f.update(&sample_at(10, &r, Vector3::new(1.0, 0.0, 0.0), true));
        let q2 = f.update(&sample_at(5, &r, Vector3::new(1.0, 0.0, 0.0), true));
        let q3 = f.update(&sample_at(20, &r, Vector3::new(f64::NAN, 0.0, 0.0), true));
        assert_eq!(q0, q1);
        assert_eq!(q1, q2);
        assert_eq!(q2, q3);
    }

    #[test]
    fn zeta_estimates_a_constant_gyro_bias() {
        let r = UnitQuaternion::from_euler_angles(0.2, 0.1, 0.5);
        let bias = Vector3::new(0.01, -0.02, 0.015);
        let mut f = Madgwick::new(MadgwickParams {
            beta: 0.1,
            zeta: 0.05,
            use_mag: true,
        });
        for k in 0..(250 * 120) {
            f.update(&sample_at(k * 4, &r, bias, true));
        }
        assert!((f.gyro_bias() - bias).norm() < 0.003, "{:?}", f.gyro_bias());
        assert!(f.orientation().angle_to(&r) < 2f64.to_radians());
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(24))]
        /// Static input at a random attitude, filter started from a wrong attitude: it settles
        /// to the true gravity/north orientation.
        #[test]
        fn static_input_settles_to_true_orientation(
            roll in -3.0f64..3.0, pitch in -1.4f64..1.4, yaw in -3.1f64..3.1,
            e1 in -0.5f64..0.5, e2 in -0.5f64..0.5, e3 in -0.5f64..0.5,
        ) {
            let r = UnitQuaternion::from_euler_angles(roll, pitch, yaw);
            let mut f = Madgwick::new(MadgwickParams { beta: 0.5, ..Default::default() });
            f.set_orientation(r * UnitQuaternion::from_euler_angles(e1, e2, e3), MonoTime::ZERO);
            for k in 1..=3000 {
                f.update(&sample_at(k * 4, &r, Vector3::zeros(), true));
            }
            // Madgwick's correction is the *normalized* gradient times beta: a fixed step of
            // beta * dt (0.11 deg here) every sample, so at rest it settles into a limit cycle
            // of about that size around the truth (0.19-0.20 deg at roll 168 deg), not onto it.
            let limit = 3.0 * 0.5 * 0.004;
            prop_assert!(f.orientation().angle_to(&r) < limit,
                "error {} deg (limit {} deg)", f.orientation().angle_to(&r).to_degrees(),
                limit.to_degrees());
        }
    }
}
