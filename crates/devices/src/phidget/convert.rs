//! Raw device values -> ROS `imu/data_raw` SI values -> the body frame.
//!
//! **Raw axes (derived, see the crate README "PhidgetSpatial axes"):** x, y, z as printed on
//! the board, z out of the component side. The board reports acceleration as the *gravity
//! vector* in g (flat, chips up: z about -1 g), which is why ROS `phidgets_spatial` negates
//! all three accelerometer axes and nothing else; the gyro is right-handed about the same
//! axes (counter-clockwise seen from above = +z). So `imu/data_raw` = (-a x 9.80665 m/s^2,
//! w x pi/180 rad/s, B gauss) in the raw axes, and the configured mounting rotation
//! `r_body_raw` then maps raw axes into the body frame (x forward, y left, z up).
//! Evidence and what is still unverified: phidgetspatial-usb.md section 5 and UNVERIFIED #6.

use maploc_geom::{ImuSample, MonoTime};
use nalgebra::{Matrix3, Rotation3, Vector3};
use serde::{Deserialize, Serialize};

use super::decode::RawSample;
use super::protocol::G;

/// The IMU mounting (design.md `imu.mounting`; `devices.phidget.mounting` in the
/// configuration): the rotation from the device's raw axes into the body frame, as a
/// row-major 3x3 matrix (`v_body = R * v_raw`). Identity = board flat, chips up, its x
/// forward.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuMounting {
    pub r_body_raw: [[f64; 3]; 3],
}

impl Default for ImuMounting {
    fn default() -> Self {
        ImuMounting {
            r_body_raw: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        }
    }
}

#[derive(Clone, Debug, PartialEq, thiserror::Error)]
#[error("devices.phidget.mounting.r_body_raw is not a rotation ({0}); give an orthonormal matrix with determinant +1, rows = body axes in raw coordinates")]
pub struct MountingError(String);

impl ImuMounting {
    /// Checks the matrix is a proper rotation (within 1e-6).
    pub fn rotation(&self) -> Result<Rotation3<f64>, MountingError> {
        let r = &self.r_body_raw;
        let m = Matrix3::new(
            r[0][0], r[0][1], r[0][2], r[1][0], r[1][1], r[1][2], r[2][0], r[2][1], r[2][2],
        );
        if m.iter().any(|v| !v.is_finite()) {
            return Err(MountingError("non-finite entry".into()));
        }
        let err = (m.transpose() * m - Matrix3::identity()).abs().max();
        if err > 1e-6 {
            return Err(MountingError(format!("|R^T R - I| = {err:.2e}")));
        }
        let det = m.determinant();
        if det < 0.0 {
            return Err(MountingError(format!("determinant {det:.3}: a reflection")));
        }
        Ok(Rotation3::from_matrix_unchecked(m))
    }
}

/// One raw sample -> body-frame [`ImuSample`] at host time `t`.
pub fn to_body(raw: &RawSample, r_body_raw: &Rotation3<f64>, t: MonoTime) -> ImuSample {
    let a = Vector3::from(raw.accel_g) * -G;
    let w = Vector3::from(raw.gyro_dps) * std::f64::consts::PI / 180.0;
    ImuSample {
        t,
        accel: r_body_raw * a,
        gyro: r_body_raw * w,
        mag: raw.mag_gauss.map(|m| r_body_raw * Vector3::from(m)),
    }
}

/// The inverse of [`to_body`] (for the encoder and simulated traces).
pub fn from_body(s: &ImuSample, r_body_raw: &Rotation3<f64>) -> RawSample {
    let inv = r_body_raw.inverse();
    let a = inv * s.accel / -G;
    let w = inv * s.gyro * 180.0 / std::f64::consts::PI;
    RawSample {
        accel_g: a.into(),
        gyro_dps: w.into(),
        mag_gauss: s.mag.map(|m| (inv * m).into()),
        accel_digital: false,
        gyro_digital: false,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn at_rest_flat_chips_up_reads_plus_g_on_z() {
        let raw = RawSample {
            accel_g: [0.0, 0.0, -1.0],
            gyro_dps: [0.0, 0.0, 90.0],
            mag_gauss: None,
            ..RawSample::default()
        };
        let s = to_body(
            &raw,
            &ImuMounting::default().rotation().unwrap(),
            MonoTime(7),
        );
        assert!((s.accel.z - 9.80665).abs() < 1e-12);
        assert!((s.gyro.z - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
        assert_eq!(s.t, MonoTime(7));
    }

    #[test]
    fn mounting_rotates_into_the_body_and_back() {
        // Board mounted upside down about x: raw z points down, raw y points right.
        let m = ImuMounting {
            r_body_raw: [[1.0, 0.0, 0.0], [0.0, -1.0, 0.0], [0.0, 0.0, -1.0]],
        };
        let r = m.rotation().unwrap();
        let raw = RawSample {
            accel_g: [0.0, 0.0, 1.0], // chips down: the gravity vector is raw +z
            gyro_dps: [10.0, 20.0, 30.0],
            mag_gauss: Some([0.1, 0.2, 0.3]),
            ..RawSample::default()
        };
        let s = to_body(&raw, &r, MonoTime(0));
        assert!((s.accel.z - 9.80665).abs() < 1e-12);
        assert!((s.gyro.y + 20.0_f64.to_radians()).abs() < 1e-12);
        let back = from_body(&s, &r);
        for k in 0..3 {
            assert!((back.accel_g[k] - raw.accel_g[k]).abs() < 1e-12);
            assert!((back.gyro_dps[k] - raw.gyro_dps[k]).abs() < 1e-9);
            assert!((back.mag_gauss.unwrap()[k] - raw.mag_gauss.unwrap()[k]).abs() < 1e-12);
        }
    }

    #[test]
    fn a_reflection_or_a_skewed_matrix_is_refused_with_the_key_name() {
        let refl = ImuMounting {
            r_body_raw: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]],
        };
        let e = refl.rotation().unwrap_err().to_string();
        assert!(
            e.contains("mounting.r_body_raw") && e.contains("reflection"),
            "{e}"
        );
        let skew = ImuMounting {
            r_body_raw: [[1.0, 0.1, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
        };
        assert!(skew.rotation().is_err());
    }
}
