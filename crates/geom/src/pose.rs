//! Rigid poses and the perturbation convention.
//!
//! A [`Pose`] is `T_parent_child`: it maps child coordinates into the parent frame.
//! A small error is a 6-vector `delta = [phi; rho]`, **rotation first, then translation**,
//! applied on the right: `T_perturbed = T * exp(delta)` where
//! `exp(delta) = (Exp_SO3(phi), rho)`. The rotation part is the SO(3) exponential; the
//! translation is taken as is (the SO(3) x R^3 parametrisation, which agrees with the SE(3)
//! exponential to first order). So `rho` is a translation in the *child* frame, and a
//! covariance of `delta` describes uncertainty in the child's own axes.

use nalgebra::{Isometry3, Matrix3, Matrix6, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::time::MonoTime;

/// `T_parent_child`, double precision.
pub type Pose = Isometry3<f64>;
/// A pose error or tangent vector: rotation (rad) then translation (m).
pub type Vector6 = nalgebra::Vector6<f64>;
/// Covariance of a [`Vector6`] error, same order: rotation then translation.
pub type Covariance6 = Matrix6<f64>;

/// `exp(delta)` in the convention above.
pub fn exp(delta: &Vector6) -> Pose {
    let phi = Vector3::new(delta[0], delta[1], delta[2]);
    let rho = Vector3::new(delta[3], delta[4], delta[5]);
    Isometry3::from_parts(
        Translation3::from(rho),
        UnitQuaternion::from_scaled_axis(phi),
    )
}

/// Inverse of [`exp`]: the 6-vector of a pose (rotation angle in [0, pi]).
pub fn log(t: &Pose) -> Vector6 {
    let phi = t.rotation.scaled_axis();
    let rho = t.translation.vector;
    Vector6::new(phi.x, phi.y, phi.z, rho.x, rho.y, rho.z)
}

/// `t * exp(delta)`.
pub fn perturb(t: &Pose, delta: &Vector6) -> Pose {
    t * exp(delta)
}

/// The right-difference `delta` with `b = a * exp(delta)`, i.e. `log(a^-1 b)`.
pub fn right_difference(a: &Pose, b: &Pose) -> Vector6 {
    log(&(a.inverse() * b))
}

/// Skew-symmetric matrix: `hat(v) * w = v x w`.
pub fn hat(v: &Vector3<f64>) -> Matrix3<f64> {
    Matrix3::new(0.0, -v.z, v.y, v.z, 0.0, -v.x, -v.y, v.x, 0.0)
}

/// Translation distance (m) and rotation angle (rad) between two poses.
pub fn pose_distance(a: &Pose, b: &Pose) -> (f64, f64) {
    let d = a.inverse() * b;
    (d.translation.vector.norm(), d.rotation.angle())
}

/// Builds a pose from a row-major 3x4 `[R | t]`; the rotation is projected onto SO(3)
/// (nearest rotation), because files carry rounded numbers.
pub fn from_rows_3x4(m: &[f64; 12]) -> Pose {
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let t = Vector3::new(m[3], m[7], m[11]);
    let rot = nalgebra::Rotation3::from_matrix_eps(&r, 1e-12, 100, nalgebra::Rotation3::identity());
    Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&rot),
    )
}

/// The row-major 3x4 `[R | t]` of a pose.
pub fn to_rows_3x4(p: &Pose) -> [f64; 12] {
    let r = p.rotation.to_rotation_matrix();
    let r = r.matrix();
    let t = p.translation.vector;
    [
        r[(0, 0)],
        r[(0, 1)],
        r[(0, 2)],
        t.x,
        r[(1, 0)],
        r[(1, 1)],
        r[(1, 2)],
        t.y,
        r[(2, 0)],
        r[(2, 1)],
        r[(2, 2)],
        t.z,
    ]
}

/// A pose at a time on the host monotonic clock.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct StampedPose {
    pub t: MonoTime,
    pub pose: Pose,
}

/// The pose a fraction `s` (0..=1) of the way from `a` to `b`: position linearly, attitude by
/// slerp.
pub fn interpolate(a: &Pose, b: &Pose, s: f64) -> Pose {
    let p = a.translation.vector.lerp(&b.translation.vector, s);
    Isometry3::from_parts(Translation3::from(p), a.rotation.slerp(&b.rotation, s))
}

/// The pose of `trajectory` (sorted by time) at `t`, interpolated between the poses around it;
/// `None` outside the trajectory (no extrapolation: a pose must follow `t` unless one falls on it).
pub fn interpolate_at(trajectory: &[StampedPose], t: MonoTime) -> Option<Pose> {
    let i = trajectory.partition_point(|p| p.t <= t);
    let a = trajectory.get(i.checked_sub(1)?)?;
    let b = trajectory.get(i).or((a.t == t).then_some(a))?;
    let s = if b.t > a.t {
        (t - a.t) as f64 / (b.t - a.t) as f64
    } else {
        0.0
    };
    Some(interpolate(&a.pose, &b.pose, s))
}

/// A pose with the covariance of its right-perturbation error (rotation then translation,
/// `T * exp(delta)`, so expressed in the child's axes).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PoseWithCovariance {
    pub t: MonoTime,
    pub pose: Pose,
    pub covariance: Covariance6,
}

#[cfg(test)]
mod tests {
    #[test]
    fn interpolation_is_linear_in_position_and_slerp_in_attitude() {
        let a = Pose::from_parts(Translation3::new(0.0, 0.0, 0.0), UnitQuaternion::identity());
        let b = Pose::from_parts(
            Translation3::new(2.0, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 1.0),
        );
        let m = interpolate(&a, &b, 0.25);
        assert!((m.translation.vector.x - 0.5).abs() < 1e-15);
        assert!((m.rotation.angle() - 0.25).abs() < 1e-12);
        let traj = [
            StampedPose {
                t: MonoTime(0),
                pose: a,
            },
            StampedPose {
                t: MonoTime(100),
                pose: b,
            },
        ];
        let at = interpolate_at(&traj, MonoTime(25)).unwrap();
        assert!((at.translation.vector - m.translation.vector).norm() < 1e-15);
        assert_eq!(interpolate_at(&traj, MonoTime(100)), Some(b));
        assert_eq!(
            interpolate_at(&traj, MonoTime(101)),
            None,
            "no extrapolation"
        );
        assert_eq!(interpolate_at(&traj, MonoTime(-1)), None);
    }

    use super::*;
    use proptest::prelude::*;

    #[test]
    fn exp_of_pure_translation_is_child_frame_translation() {
        let t = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let p = perturb(&t, &Vector6::new(0.0, 0.0, 0.0, 1.0, 0.0, 0.0));
        // The child's x axis points along the parent's +y after a +90 deg yaw.
        assert!((p.translation.vector - Vector3::new(1.0, 3.0, 3.0)).norm() < 1e-12);
    }

    #[test]
    fn rows_round_trip() {
        let t = exp(&Vector6::new(0.1, -0.2, 0.3, 1.0, -2.0, 0.5));
        let back = from_rows_3x4(&to_rows_3x4(&t));
        let (dt, dr) = pose_distance(&t, &back);
        assert!(dt < 1e-12 && dr < 1e-9);
    }

    proptest! {
        #[test]
        fn log_inverts_exp(a in -1.0f64..1.0, b in -1.0f64..1.0, c in -1.0f64..1.0,
                           x in -5.0f64..5.0, y in -5.0f64..5.0, z in -5.0f64..5.0) {
            let d = Vector6::new(a, b, c, x, y, z);
            prop_assert!((log(&exp(&d)) - d).norm() < 1e-9);
            let base = exp(&Vector6::new(c, a, b, z, x, y));
            prop_assert!((right_difference(&base, &perturb(&base, &d)) - d).norm() < 1e-9);
        }
    }
}
