//! What the localizer starts from: the origin and the rest recording, turned into gravity in
//! MAP, the initial biases and the estimators' first states.

use nalgebra::{Matrix6, Vector3};

use maploc_geom::{Covariance6, ImuRecord, MonoTime, Pose};

use crate::error::FusionError;
use crate::eskf::{self, Filter, Nominal};
use crate::params::LocalizerParams;

/// What the localizer starts from.
#[derive(Copy, Clone, Debug)]
pub struct Init<'a> {
    /// t_map_imu at the first IMU sample (origin.txt).
    pub origin: Pose,
    /// The rest recording (imu_calibration.txt), taken at the origin attitude. May be empty:
    /// then gravity must be configured or `fallback_rest` is used.
    pub rest: &'a [ImuRecord],
    /// Used when `rest` is empty: e.g. the first samples of the sequence, rig at rest.
    pub fallback_rest: &'a [ImuRecord],
}

impl Init<'_> {
    /// The samples taken at rest: the recording, or the fallback when there is none.
    fn rest_samples(&self) -> &[ImuRecord] {
        if self.rest.is_empty() {
            self.fallback_rest
        } else {
            self.rest
        }
    }
}

/// The configured initial accelerometer bias (zero when none is known).
fn initial_accel_bias(params: &LocalizerParams) -> Vector3<f64> {
    params
        .eskf
        .initial_accel_bias
        .map(Vector3::from)
        .unwrap_or_default()
}

/// Gravity in MAP: configured, or `-R_origin * mean(specific force at rest)` scaled to the
/// configured magnitude (MAP is not assumed level).
pub fn gravity_in_map(params: &LocalizerParams, init: &Init) -> Result<Vector3<f64>, FusionError> {
    if let Some(g) = params.eskf.gravity_map {
        let g = Vector3::from(g);
        if !(g.norm() > 1.0 && g.iter().all(|v| v.is_finite())) {
            return Err(FusionError::GravityMap(g));
        }
        return Ok(g);
    }
    let rest = init.rest_samples();
    if rest.is_empty() {
        return Err(FusionError::NoRestData);
    }
    let ba = initial_accel_bias(params);
    let f = rest.iter().map(|r| r.sample.accel).sum::<Vector3<f64>>() / rest.len() as f64 - ba;
    if f.norm() < 1.0 {
        return Err(FusionError::RestNotGravity(f.norm()));
    }
    Ok(-(init.origin.rotation * f).normalize() * params.eskf.gravity_magnitude)
}

/// The ESKF at the origin: at rest, gyro bias the mean rate at rest, accelerometer bias the
/// configured one, and the initial covariance that ties gravity to the origin's attitude.
pub fn eskf_start(params: &LocalizerParams, init: &Init, gravity_map: Vector3<f64>) -> Filter {
    let rest = init.rest_samples();
    let n = rest.len().max(1) as f64;
    let bg = match params.eskf.initial_gyro_bias {
        Some(b) => Vector3::from(b),
        None => rest.iter().map(|r| r.sample.gyro).sum::<Vector3<f64>>() / n,
    };
    let ba = initial_accel_bias(params);
    let rest_force = if rest.is_empty() {
        init.origin.rotation.inverse() * -gravity_map
    } else {
        rest.iter().map(|r| r.sample.accel).sum::<Vector3<f64>>() / n - ba
    };
    Filter {
        x: Nominal {
            t: MonoTime::ZERO,
            p: init.origin.translation.vector,
            v: Vector3::zeros(),
            q: init.origin.rotation,
            ba,
            bg,
            g: gravity_map,
        },
        p: eskf::initial_covariance(&params.eskf, &rest_force, &init.origin.rotation),
    }
}

/// Thesis mode's pose covariance: the configured initial one, reported unchanged (the thesis
/// has no covariance model).
pub fn thesis_covariance(params: &LocalizerParams) -> Covariance6 {
    let mut c = Matrix6::zeros();
    for i in 0..3 {
        c[(i, i)] = params.eskf.initial_sigma_rotation.powi(2);
        c[(i + 3, i + 3)] = params.eskf.initial_sigma_position.powi(2);
    }
    c
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;
    use maploc_geom::ImuSample;

    pub(crate) fn rest(accel: Vector3<f64>) -> ImuRecord {
        ImuRecord {
            sample: ImuSample {
                t: MonoTime::ZERO,
                accel,
                gyro: Vector3::new(0.001, 0.0, 0.0),
                mag: None,
            },
            orientation: nalgebra::UnitQuaternion::identity(),
        }
    }

    #[test]
    fn gravity_comes_from_the_origin_and_the_rest_recording() {
        let origin = Pose::from_parts(
            Vector3::zeros().into(),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3),
        );
        let r = [rest(Vector3::new(0.0, 0.0, 9.7))];
        let init = Init {
            origin,
            rest: &r,
            fallback_rest: &[],
        };
        let g = gravity_in_map(&LocalizerParams::default(), &init).unwrap();
        let want = -(origin.rotation * Vector3::z()) * 9.80665;
        assert!((g - want).norm() < 1e-9, "{g:?}");
    }

    #[test]
    fn missing_or_implausible_rest_data_is_a_clear_error() {
        let init = Init {
            origin: Pose::identity(),
            rest: &[],
            fallback_rest: &[],
        };
        let e = gravity_in_map(&LocalizerParams::default(), &init)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("imu_calibration.txt") && e.contains("gravity_map"),
            "{e}"
        );
        let r = [rest(Vector3::new(0.0, 0.0, 0.01))];
        let init = Init { rest: &r, ..init };
        let e = gravity_in_map(&LocalizerParams::default(), &init)
            .unwrap_err()
            .to_string();
        assert!(e.contains("m/s^2"), "{e}");
        let mut p = LocalizerParams::default();
        p.eskf.gravity_map = Some([0.0, 0.0, 0.1]);
        let e = gravity_in_map(&p, &init).unwrap_err().to_string();
        assert!(e.contains("localizer.eskf.gravity_map"), "{e}");
    }
}
