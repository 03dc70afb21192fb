//! The rig: where the camera sits on the IMU (`t_imu_cam`), how late its frames are stamped,
//! and standard gravity. One definition each, used by the configuration, the localizer and the
//! simulator (config.toml sets them in `[camera]`).

use std::fmt;

use nalgebra::{Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::pose::Pose;

/// Standard gravity, m/s^2: the default gravity magnitude, and the g of accelerometer datasheets.
pub const STANDARD_GRAVITY: f64 = 9.80665;

/// The camera-to-IMU extrinsic `t_imu_cam`: maps CAM (optical) points into IMU coordinates,
/// `p_imu = R p_cam + t`.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Extrinsic {
    /// Rotation matrix IMU_R_CAM, row by row; orthonormal with determinant +1.
    pub rotation: [[f64; 3]; 3],
    /// The camera's optical centre in IMU coordinates, metres.
    pub translation_m: [f64; 3],
}

impl Default for Extrinsic {
    /// design.md: CAM z (forward) -> IMU x, CAM x (right) -> IMU -y, CAM y (down) -> IMU -z;
    /// the camera 6 cm behind the IMU origin (the thesis text; its code used 0 — measure the rig).
    fn default() -> Self {
        Extrinsic {
            rotation: [[0.0, 0.0, 1.0], [-1.0, 0.0, 0.0], [0.0, -1.0, 0.0]],
            translation_m: [-0.06, 0.0, 0.0],
        }
    }
}

/// Why an [`Extrinsic`] is not a rigid transform.
#[derive(Clone, Debug, PartialEq)]
pub enum ExtrinsicError {
    /// The rotation is not orthonormal with determinant +1.
    NotARotation {
        rotation: [[f64; 3]; 3],
        orthogonality_error: f64,
        determinant: f64,
    },
    /// A translation component is NaN or infinite.
    NonFiniteTranslation([f64; 3]),
}

impl fmt::Display for ExtrinsicError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExtrinsicError::NotARotation {
                rotation,
                orthogonality_error,
                determinant,
            } => write!(
                f,
                "rotation {rotation:?} is not a rotation matrix (orthonormal rows, determinant +1): \
                 |R^T R - I| = {orthogonality_error:.2e}, det = {determinant:.6}"
            ),
            ExtrinsicError::NonFiniteTranslation(t) => {
                write!(f, "translation_m {t:?} must be finite metres")
            }
        }
    }
}

impl std::error::Error for ExtrinsicError {}

impl Extrinsic {
    fn matrix(&self) -> Matrix3<f64> {
        let r = &self.rotation;
        Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        )
    }

    /// The extrinsic as a pose, checked: a proper rotation within 1e-6 and a finite translation.
    pub fn pose(&self) -> Result<Pose, ExtrinsicError> {
        let m = self.matrix();
        let orthogonality_error = (m.transpose() * m - Matrix3::identity()).norm();
        let determinant = m.determinant();
        if orthogonality_error > 1e-6 || (determinant - 1.0).abs() > 1e-6 {
            return Err(ExtrinsicError::NotARotation {
                rotation: self.rotation,
                orthogonality_error,
                determinant,
            });
        }
        if !self.translation_m.iter().all(|v| v.is_finite()) {
            return Err(ExtrinsicError::NonFiniteTranslation(self.translation_m));
        }
        Ok(Pose::from_parts(
            Translation3::from(Vector3::from(self.translation_m)),
            UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(m)),
        ))
    }

    /// From a pose (the simulator's rig, tests).
    pub fn from_pose(p: &Pose) -> Self {
        let m = p.rotation.to_rotation_matrix().into_inner();
        Extrinsic {
            rotation: [
                [m[(0, 0)], m[(0, 1)], m[(0, 2)]],
                [m[(1, 0)], m[(1, 1)], m[(1, 2)]],
                [m[(2, 0)], m[(2, 1)], m[(2, 2)]],
            ],
            translation_m: p.translation.vector.into(),
        }
    }
}

/// The camera on the rig, as the localizer needs it.
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct Rig {
    /// `t_imu_cam`: CAM points into IMU coordinates.
    pub t_imu_cam: Extrinsic,
    /// `[camera] time_offset`, seconds: added to a frame's stamp to get its capture time on the
    /// IMU clock (negative when frames are stamped after they were taken).
    pub time_offset: f64,
}

impl Rig {
    /// `time_offset` in nanoseconds, rounded (what is added to a frame's stamp).
    pub fn time_offset_nanos(&self) -> i64 {
        (self.time_offset * 1e9).round() as i64
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    #[test]
    fn default_extrinsic_maps_optical_axes_to_body_axes() {
        let t = Extrinsic::default().pose().unwrap();
        let p = |x, y, z| t * Point3::new(x, y, z);
        // CAM forward (z) is IMU forward (x), CAM right (x) is IMU -y (y is left), CAM down is -z;
        // the camera sits 6 cm behind the IMU.
        assert!((p(0.0, 0.0, 1.0) - Point3::new(0.94, 0.0, 0.0)).norm() < 1e-12);
        assert!((p(1.0, 0.0, 0.0) - Point3::new(-0.06, -1.0, 0.0)).norm() < 1e-12);
        assert!((p(0.0, 1.0, 0.0) - Point3::new(-0.06, 0.0, -1.0)).norm() < 1e-12);
    }

    #[test]
    fn from_pose_round_trips() {
        let t = Extrinsic::default().pose().unwrap();
        let back = Extrinsic::from_pose(&t).pose().unwrap();
        assert!(back.rotation.angle_to(&t.rotation) < 1e-12);
        assert!((back.translation.vector - t.translation.vector).norm() < 1e-15);
    }

    #[test]
    fn a_matrix_that_is_not_a_rotation_or_a_nan_translation_is_an_error() {
        let mut e = Extrinsic::default();
        e.rotation[2] = [0.0, -1.0, 1.0]; // the thesis text's typo
        let err = e.pose().unwrap_err();
        assert!(matches!(err, ExtrinsicError::NotARotation { .. }), "{err}");
        assert!(err.to_string().contains("not a rotation matrix"), "{err}");
        let mut mirror = Extrinsic::default();
        mirror.rotation[0] = [0.0, 0.0, -1.0]; // orthonormal, determinant -1
        assert!(mirror.pose().is_err());
        let mut e = Extrinsic::default();
        e.translation_m[1] = f64::NAN;
        assert!(e.pose().unwrap_err().to_string().contains("translation_m"));
    }

    #[test]
    fn time_offset_rounds_to_the_nanosecond() {
        let rig = Rig {
            time_offset: -0.020_000_000_4,
            ..Rig::default()
        };
        assert_eq!(rig.time_offset_nanos(), -20_000_000);
    }
}
