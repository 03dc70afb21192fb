//! One estimate as the ODOMETRY message's fields (shared/docs/mavlink-output.md §2): the body's
//! pose in the parent frame, its velocity and rates in body FRD, and both covariances.

use nalgebra::{Matrix3, Matrix6, Vector3};

use maploc_geom::{Covariance6, Pose};

use crate::covariance::{pack_upper_triangle, UNKNOWN};
use crate::frames::{OutputFrames, ParentFrame};
use crate::status::{quality, LinkState};

/// What the IMU thread knows at one sample.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct EstimateIn {
    /// The time the estimate refers to: its IMU sample, host monotonic clock, microseconds.
    pub time_usec: u64,
    pub t_map_imu: Pose,
    /// Velocity of the IMU in MAP, m/s.
    pub velocity_map: Vector3<f64>,
    /// Angular rate in IMU axes, rad/s (gyro less its bias estimate).
    pub angular_rate_imu: Vector3<f64>,
    /// Right-perturbation covariance of `t_map_imu`: rotation, then translation in IMU axes.
    pub covariance: Covariance6,
    /// Velocity covariance in MAP axes, when the estimator has one.
    pub velocity_covariance_map: Option<Matrix3<f64>>,
    /// Variance of each angular rate, (rad/s)^2 (the gyro's white noise at its rate).
    pub angular_rate_variance: f64,
    pub state: LinkState,
    pub reset_counter: u8,
}

/// The ODOMETRY fields, f32 as on the wire.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct OdometryOut {
    pub time_usec: u64,
    pub parent: ParentFrame,
    /// Body origin in the parent frame, metres (z down).
    pub position: [f32; 3],
    /// Body FRD -> parent, Hamilton (w, x, y, z).
    pub q: [f32; 4],
    /// Body velocity in body FRD, m/s.
    pub velocity: [f32; 3],
    /// Roll, pitch and yaw rates about body FRD, rad/s.
    pub rates: [f32; 3],
    /// x, y, z (parent axes), then roll, pitch, yaw (about body FRD axes): upper triangle.
    pub pose_covariance: [f32; 21],
    /// vx, vy, vz, then the rates, body FRD: upper triangle.
    pub velocity_covariance: [f32; 21],
    pub reset_counter: u8,
    pub quality: i8,
}

/// Options that change what is sent while LOST.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum WhileLost {
    /// Send with quality -1 and NaN position and quaternion: PX4's default EKF2_EV_QMIN = 0
    /// would otherwise fuse the stale pose.
    SendNan,
    /// Send nothing.
    Stop,
}

/// The message for one estimate; `None` when nothing is to be sent (LOST with `Stop`).
pub fn odometry(e: &EstimateIn, frames: &OutputFrames, lost: WhileLost) -> Option<OdometryOut> {
    if e.state == LinkState::Lost && lost == WhileLost::Stop {
        return None;
    }
    let r_map_imu = e.t_map_imu.rotation.to_rotation_matrix();
    let r_lm = frames.r_local_map;
    let lever = frames.t_imu_body.translation.vector; // body origin in IMU axes
    let t_map_body = e.t_map_imu * frames.t_imu_body;
    let p_local = r_lm * t_map_body.translation.vector;
    let r_local_frd = r_lm * r_map_imu * frames.r_frd_imu.inverse();
    let q = nalgebra::UnitQuaternion::from_rotation_matrix(&r_local_frd);

    // The body origin moves with the IMU plus the lever arm's rotation.
    let v_map_body = e.velocity_map + r_map_imu * e.angular_rate_imu.cross(&lever);
    let r_frd_map = frames.r_frd_imu * r_map_imu.inverse();
    let v_frd = r_frd_map * v_map_body;
    let rates = frames.r_frd_imu * e.angular_rate_imu;

    // Error propagation from the right perturbation [phi; rho] of t_map_imu:
    // body position error = R_lm R_mi (rho - [lever]x phi); body attitude error = R_frd_imu phi.
    let a = (r_lm * r_map_imu).into_inner();
    let mut j = Matrix6::zeros();
    j.fixed_view_mut::<3, 3>(0, 0)
        .copy_from(&(-a * lever.cross_matrix()));
    j.fixed_view_mut::<3, 3>(0, 3).copy_from(&a);
    j.fixed_view_mut::<3, 3>(3, 0)
        .copy_from(frames.r_frd_imu.matrix());
    let pose_cov = j * e.covariance * j.transpose();
    let pose_covariance = if pose_cov.iter().all(|v| v.is_finite()) {
        pack_upper_triangle(&pose_cov)
    } else {
        UNKNOWN
    };
    let velocity_covariance = match e.velocity_covariance_map {
        Some(c) if c.iter().all(|v| v.is_finite()) && e.angular_rate_variance.is_finite() => {
            let r = r_frd_map.into_inner();
            let mut full = Matrix6::zeros();
            full.fixed_view_mut::<3, 3>(0, 0)
                .copy_from(&(r * c * r.transpose()));
            full.fixed_view_mut::<3, 3>(3, 3)
                .copy_from(&(Matrix3::identity() * e.angular_rate_variance));
            pack_upper_triangle(&full)
        }
        _ => UNKNOWN,
    };

    let f = |v: f64| v as f32;
    let (position, q) = if e.state == LinkState::Lost {
        ([f32::NAN; 3], [f32::NAN; 4])
    } else {
        let q = if q.w < 0.0 {
            -q.into_inner()
        } else {
            q.into_inner()
        };
        (
            [f(p_local.x), f(p_local.y), f(p_local.z)],
            [f(q.w), f(q.i), f(q.j), f(q.k)],
        )
    };
    Some(OdometryOut {
        time_usec: e.time_usec,
        parent: frames.parent,
        position,
        q,
        velocity: [f(v_frd.x), f(v_frd.y), f(v_frd.z)],
        rates: [f(rates.x), f(rates.y), f(rates.z)],
        pose_covariance,
        velocity_covariance,
        reset_counter: e.reset_counter,
        quality: quality(e.state, sigma_position(&e.covariance)),
    })
}

/// 1-sigma of position: square root of the largest eigenvalue of the translation block, m.
pub fn sigma_position(covariance: &Covariance6) -> f64 {
    let c = covariance.fixed_view::<3, 3>(3, 3).into_owned();
    if !c.iter().all(|v| v.is_finite()) {
        return f64::INFINITY;
    }
    c.symmetric_eigenvalues().max().max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn level() -> OutputFrames {
        OutputFrames::new(&Vector3::new(0.0, 0.0, -9.81), None, &Pose::identity()).unwrap()
    }

    fn estimate(t_map_imu: Pose) -> EstimateIn {
        let mut covariance = Covariance6::zeros();
        for i in 0..3 {
            covariance[(i, i)] = 1e-4; // 0.01 rad
            covariance[(i + 3, i + 3)] = 4e-6; // 2 mm
        }
        EstimateIn {
            time_usec: 1_234_567,
            t_map_imu,
            velocity_map: Vector3::new(1.0, 2.0, 3.0),
            angular_rate_imu: Vector3::new(0.1, 0.2, 0.3),
            covariance,
            velocity_covariance_map: Some(Matrix3::from_diagonal(&Vector3::new(1e-4, 4e-4, 9e-4))),
            angular_rate_variance: 1e-6,
            state: LinkState::Tracking,
            reset_counter: 3,
        }
    }

    #[test]
    fn the_level_identity_pose_is_frd_by_hand() {
        let e = estimate(Pose::from_parts(
            Translation3::new(1.0, 2.0, 3.0),
            UnitQuaternion::identity(),
        ));
        let o = odometry(&e, &level(), WhileLost::SendNan).unwrap();
        assert_eq!(o.time_usec, 1_234_567);
        // MAP (x fwd, y left, z up) -> FRD: y and z flip.
        assert_eq!(o.position, [1.0, -2.0, -3.0]);
        // Body FRD -> local FRD is the identity: both flips cancel.
        assert_eq!(o.q, [1.0, 0.0, 0.0, 0.0]);
        assert_eq!(o.velocity, [1.0, -2.0, -3.0]);
        assert_eq!(o.rates, [0.1, -0.2, -0.3]);
        // Variances on the diagonal (0, 6, 11 position; 15, 18, 20 attitude), unchanged by flips.
        let d = |i: usize| o.pose_covariance[i] as f64;
        for i in [0, 6, 11] {
            assert!((d(i) - 4e-6).abs() < 1e-12, "{:?}", o.pose_covariance);
        }
        for i in [15, 18, 20] {
            assert!((d(i) - 1e-4).abs() < 1e-10);
        }
        let v = |i: usize| o.velocity_covariance[i] as f64;
        assert!((v(0) - 1e-4).abs() < 1e-10 && (v(6) - 4e-4).abs() < 1e-10);
        assert!((v(11) - 9e-4).abs() < 1e-10 && (v(15) - 1e-6).abs() < 1e-12);
        assert_eq!(o.reset_counter, 3);
        assert_eq!(o.quality, 100); // 2 mm <= 1 cm
    }

    #[test]
    fn a_yawed_body_yaws_the_other_way_in_frd() {
        // 90 deg left (counter-clockwise seen from above, MAP z up) is +90 deg about FRD -z,
        // i.e. yaw -90 deg in FRD: q = (cos 45, 0, 0, -sin 45).
        let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        let e = estimate(Pose::from_parts(Translation3::identity(), yaw));
        let o = odometry(&e, &level(), WhileLost::SendNan).unwrap();
        let h = std::f32::consts::FRAC_1_SQRT_2;
        for (got, want) in o.q.iter().zip([h, 0.0, 0.0, -h]) {
            assert!((got - want).abs() < 1e-6, "{:?}", o.q);
        }
        // Velocity (1, 2, 3) in MAP is, in a body facing MAP +y: forward 2, left -1, up 3,
        // so FRD (2, 1, -3).
        for (got, want) in o.velocity.iter().zip([2.0, 1.0, -3.0]) {
            assert!((got - want).abs() < 1e-6, "{:?}", o.velocity);
        }
    }

    #[test]
    fn a_lever_arm_moves_position_velocity_and_covariance() {
        // Body origin 10 cm behind the IMU (IMU 10 cm forward of it).
        let t_body_imu =
            Pose::from_parts(Translation3::new(0.1, 0.0, 0.0), UnitQuaternion::identity());
        let frames = OutputFrames::new(&Vector3::new(0.0, 0.0, -9.81), None, &t_body_imu).unwrap();
        let mut e = estimate(Pose::identity());
        e.velocity_map = Vector3::zeros();
        e.angular_rate_imu = Vector3::new(0.0, 0.0, 1.0); // 1 rad/s yaw left
        let o = odometry(&e, &frames, WhileLost::SendNan).unwrap();
        assert!((o.position[0] + 0.1).abs() < 1e-7, "{:?}", o.position);
        // The tail swings right at 0.1 m/s: FLU (0, -0.1, 0) -> FRD (0, 0.1, 0).
        assert!((o.velocity[1] - 0.1).abs() < 1e-7, "{:?}", o.velocity);
        // Yaw uncertainty (0.01 rad) at 10 cm adds (1 mm)^2 sideways: y variance 4e-6 + 1e-6.
        assert!(
            ((o.pose_covariance[6] as f64) - 5e-6).abs() < 1e-11,
            "{:?}",
            o.pose_covariance
        );
        assert!(((o.pose_covariance[0] as f64) - 4e-6).abs() < 1e-11);
    }

    #[test]
    fn lost_sends_nan_pose_and_quality_minus_one_or_nothing() {
        let mut e = estimate(Pose::identity());
        e.state = LinkState::Lost;
        let o = odometry(&e, &level(), WhileLost::SendNan).unwrap();
        assert!(o.position.iter().chain(&o.q).all(|v| v.is_nan()));
        assert_eq!(o.quality, -1);
        assert!(odometry(&e, &level(), WhileLost::Stop).is_none());
    }

    #[test]
    fn an_unknown_covariance_is_nan_in_element_zero_never_zeros() {
        let mut e = estimate(Pose::identity());
        e.covariance[(3, 3)] = f64::NAN;
        e.velocity_covariance_map = None;
        let o = odometry(&e, &level(), WhileLost::SendNan).unwrap();
        assert!(o.pose_covariance[0].is_nan() && o.velocity_covariance[0].is_nan());
        assert_eq!(o.quality, 1); // unknown sigma: the worst usable quality, not 100
    }
}
