//! Which frames the autopilot gets (shared/docs/mavlink-output.md §3-4, design.md "Frames").
//!
//! - Parent, LOCAL_FRD: MAP rotated so that its z axis points along gravity (MAP is not level)
//!   and its x axis is MAP x projected onto the horizontal; or LOCAL_NED when the configuration
//!   says where north is in MAP. Same origin as MAP.
//! - Child, the vehicle body FRD: the IMU frame (x forward, y left, z up) moved by the mounting
//!   `t_body_imu` into the body frame with the same axis convention (ROS `base_link`), then
//!   turned into forward-right-down.

use nalgebra::{Matrix3, Rotation3, UnitQuaternion, Vector3};

use maploc_geom::Pose;

use crate::LinkError;

/// The pose message's `frame_id`.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum ParentFrame {
    /// Gravity-aligned, heading of MAP x: MAV_FRAME_LOCAL_FRD (20), PX4 and ArduPilot.
    LocalFrd,
    /// Gravity-aligned, x north: MAV_FRAME_LOCAL_NED (1), PX4 only.
    LocalNed,
}

/// The fixed rotations and offsets between our frames and the autopilot's.
#[derive(Clone, Debug, PartialEq)]
pub struct OutputFrames {
    pub parent: ParentFrame,
    /// Maps MAP vectors into the parent frame's axes.
    pub r_local_map: Rotation3<f64>,
    /// The body origin in IMU coordinates (`t_imu_body`, body axes FLU).
    pub t_imu_body: Pose,
    /// Maps IMU vectors into body FRD axes.
    pub r_frd_imu: Rotation3<f64>,
}

/// Body FLU (x forward, y left, z up) to FRD: half a turn about x.
fn r_frd_flu() -> Rotation3<f64> {
    Rotation3::from_matrix_unchecked(Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0)))
}

impl OutputFrames {
    /// From the filter's gravity in MAP (m/s^2, pointing down), MAP's north if known (a
    /// horizontal-ish direction in MAP axes), and the IMU's mounting on the body.
    pub fn new(
        gravity_map: &Vector3<f64>,
        north_map: Option<&Vector3<f64>>,
        t_body_imu: &Pose,
    ) -> Result<Self, LinkError> {
        let down = gravity_map
            .try_normalize(1e-9)
            .ok_or(LinkError::NoGravity(*gravity_map))?;
        let horizontal = |v: &Vector3<f64>| (v - down * down.dot(v)).try_normalize(1e-3);
        let (parent, forward) = match north_map {
            Some(n) => (
                ParentFrame::LocalNed,
                horizontal(n).ok_or(LinkError::NorthAlongGravity(*n))?,
            ),
            // MAP x is vertical only on a map made pointing the camera straight down; then
            // MAP y gives the heading.
            None => (
                ParentFrame::LocalFrd,
                horizontal(&Vector3::x())
                    .or_else(|| horizontal(&Vector3::y()))
                    .expect("MAP x and y cannot both be vertical"),
            ),
        };
        let right = down.cross(&forward);
        let r_local_map = Rotation3::from_matrix_unchecked(Matrix3::from_rows(&[
            forward.transpose(),
            right.transpose(),
            down.transpose(),
        ]));
        let t_imu_body = t_body_imu.inverse();
        let r_frd_imu = r_frd_flu() * t_body_imu.rotation.to_rotation_matrix();
        Ok(OutputFrames {
            parent,
            r_local_map,
            t_imu_body,
            r_frd_imu,
        })
    }

    /// The parent frame's orientation in MAP, for the start-up log and the status.
    pub fn q_map_local(&self) -> UnitQuaternion<f64> {
        UnitQuaternion::from_rotation_matrix(&self.r_local_map.inverse())
    }

    /// Roll and pitch of MAP against the parent frame, degrees (how far from level MAP is).
    pub fn map_tilt_deg(&self) -> f64 {
        let z_map_in_local = self.r_local_map * Vector3::z();
        (-z_map_in_local.z).clamp(-1.0, 1.0).acos().to_degrees()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Translation3;

    const G: f64 = 9.81;

    #[test]
    fn a_level_map_becomes_frd_by_flipping_y_and_z() {
        let f = OutputFrames::new(&Vector3::new(0.0, 0.0, -G), None, &Pose::identity()).unwrap();
        assert_eq!(f.parent, ParentFrame::LocalFrd);
        let m = f.r_local_map.matrix();
        let want = Matrix3::new(1.0, 0.0, 0.0, 0.0, -1.0, 0.0, 0.0, 0.0, -1.0);
        assert!((m - want).norm() < 1e-15, "{m}");
        assert!(f.map_tilt_deg().abs() < 1e-9);
        assert!((f.r_frd_imu.matrix() - want).norm() < 1e-15);
    }

    #[test]
    fn a_tilted_map_gets_z_along_gravity_and_x_from_map_x() {
        // MAP pitched: gravity has a component along MAP x.
        let g = Vector3::new(-G * 0.1f64.sin(), 0.0, -G * 0.1f64.cos());
        let f = OutputFrames::new(&g, None, &Pose::identity()).unwrap();
        let down_local = f.r_local_map * g.normalize();
        assert!((down_local - Vector3::z()).norm() < 1e-12, "{down_local}");
        // MAP x lies in the local x-z plane, forward.
        let x_local = f.r_local_map * Vector3::x();
        assert!(x_local.y.abs() < 1e-12 && x_local.x > 0.99, "{x_local}");
        assert!((f.map_tilt_deg() - 0.1f64.to_degrees()).abs() < 1e-9);
    }

    #[test]
    fn a_declared_north_gives_ned() {
        // North along MAP +y on a level map: NED x = MAP y, NED y (east) = MAP x.
        let f = OutputFrames::new(
            &Vector3::new(0.0, 0.0, -G),
            Some(&Vector3::new(0.0, 1.0, 0.0)),
            &Pose::identity(),
        )
        .unwrap();
        assert_eq!(f.parent, ParentFrame::LocalNed);
        assert!((f.r_local_map * Vector3::y() - Vector3::x()).norm() < 1e-12);
        assert!((f.r_local_map * Vector3::x() - Vector3::y()).norm() < 1e-12);
        assert!(OutputFrames::new(
            &Vector3::new(0.0, 0.0, -G),
            Some(&Vector3::new(0.0, 0.0, 2.0)),
            &Pose::identity()
        )
        .is_err());
    }

    #[test]
    fn no_gravity_is_an_error() {
        let e = OutputFrames::new(&Vector3::zeros(), None, &Pose::identity()).unwrap_err();
        assert!(e.to_string().contains("gravity"), "{e}");
    }

    #[test]
    fn the_mounting_moves_the_body_origin() {
        // IMU 10 cm forward of the body origin, yawed 90 deg left.
        let t_body_imu = Pose::from_parts(
            Translation3::new(0.1, 0.0, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2),
        );
        let f = OutputFrames::new(&Vector3::new(0.0, 0.0, -G), None, &t_body_imu).unwrap();
        // The body origin seen from the IMU: 10 cm behind the body x axis, which is IMU -y.
        let p = f.t_imu_body.translation.vector;
        assert!((p - Vector3::new(0.0, 0.1, 0.0)).norm() < 1e-12, "{p}");
        // IMU x (pointing body left) is body FRD -y.
        assert!((f.r_frd_imu * Vector3::x() + Vector3::y()).norm() < 1e-12);
    }
}
