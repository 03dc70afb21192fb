//! Flights: smooth, closed-form functions of time for the IMU body pose in WORLD.
//!
//! Each flight gives position (x, y, z) and ZYX Euler angles (roll, pitch, yaw;
//! `R_world_imu = Rz(yaw) Ry(pitch) Rx(roll)`) as [`Jet`] functions of time, so velocity,
//! acceleration and body angular rate are exact. Every flight starts at rest (all
//! derivatives vanish at t = 0): the calibration recording is taken at the start pose, and
//! amplitudes ramp in with a minimum-jerk envelope.
//!
//! An optional "kidnap" jump `J` (a WORLD rigid motion about the vertical) applies from its
//! time on: the true pose is `J * flight(t)`. Because `J` rotates about gravity only, the
//! body-frame specific force and angular rate of the jumped flight equal the unjumped ones:
//! the IMU sees nothing of the jump.

use std::f64::consts::{PI, TAU};

use maploc_geom::Pose;
use nalgebra::{Translation3, UnitQuaternion, Vector3};

use crate::config::TrajectoryKind;
use crate::jet::Jet;
use crate::scene::FlightArea;

/// The exact motion of the IMU body at one instant, WORLD frame.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct MotionState {
    pub position: Vector3<f64>,
    pub velocity: Vector3<f64>,
    pub acceleration: Vector3<f64>,
    /// `R_world_imu`.
    pub rotation: UnitQuaternion<f64>,
    /// Angular rate in the body frame, rad/s.
    pub omega_body: Vector3<f64>,
}

impl MotionState {
    /// `T_world_imu`.
    pub fn pose(&self) -> Pose {
        Pose::from_parts(Translation3::from(self.position), self.rotation)
    }

    /// Specific force in the body frame for gravity `g` along world -z: `R^T (a - g_vec)`, so
    /// +g on the up axis at rest (ROS convention).
    pub fn specific_force(&self, g: f64) -> Vector3<f64> {
        self.rotation.inverse() * (self.acceleration + Vector3::new(0.0, 0.0, g))
    }

    /// Angular rate in WORLD axes.
    pub fn omega_world(&self) -> Vector3<f64> {
        self.rotation * self.omega_body
    }
}

/// A flight in a scene's flight area, with an optional jump.
#[derive(Clone, Debug, PartialEq)]
pub struct Trajectory {
    pub kind: TrajectoryKind,
    pub area: FlightArea,
    /// `(t_s, J)`: from `t_s` on, the true pose is `J * flight(t)`.
    pub jump: Option<(f64, Pose)>,
}

impl Trajectory {
    pub fn new(kind: TrajectoryKind, area: FlightArea) -> Self {
        Trajectory {
            kind,
            area,
            jump: None,
        }
    }

    /// The continuous flight (what the IMU measures), ignoring any jump.
    pub fn flight(&self, t: f64) -> MotionState {
        let [x, y, z, roll, pitch, yaw] = self.channels(Jet::time(t));
        let (sr, cr) = roll.v.sin_cos();
        let (sp, cp) = pitch.v.sin_cos();
        // ZYX Euler rates to body rates.
        let omega_body = Vector3::new(
            roll.d - yaw.d * sp,
            pitch.d * cr + yaw.d * cp * sr,
            yaw.d * cp * cr - pitch.d * sr,
        );
        MotionState {
            position: Vector3::new(x.v, y.v, z.v),
            velocity: Vector3::new(x.d, y.d, z.d),
            acceleration: Vector3::new(x.dd, y.dd, z.dd),
            rotation: UnitQuaternion::from_euler_angles(roll.v, pitch.v, yaw.v),
            omega_body,
        }
    }

    /// The true `T_world_imu` at `t`, the jump included.
    pub fn pose(&self, t: f64) -> Pose {
        let p = self.flight(t).pose();
        match self.jump {
            Some((tj, j)) if t >= tj => j * p,
            _ => p,
        }
    }

    /// The true body rotation `R_world_imu` at `t`, the jump included.
    pub fn rotation(&self, t: f64) -> UnitQuaternion<f64> {
        self.pose(t).rotation
    }

    /// x, y, z, roll, pitch, yaw.
    fn channels(&self, t: Jet) -> [Jet; 6] {
        let a = &self.area;
        let c = a.center;
        let sinus = |amp: f64, freq_hz: f64, phase: f64| (t * (TAU * freq_hz) + phase).sin() * amp;
        match self.kind {
            TrajectoryKind::Thesis => {
                // A hand-carried rig walked sideways along a wall: 9 s minimum-jerk line,
                // slight bobbing and sway, camera pitched 8 deg down.
                let env = Jet::min_jerk(t, 0.0, 1.0);
                let s = Jet::min_jerk(t, 0.3, 9.0);
                let d = a.line_end - a.line_start;
                let bob = env * sinus(0.008, 1.8, 0.0);
                [
                    s * d.x + a.line_start.x,
                    s * d.y + a.line_start.y + env * sinus(0.01, 0.35, 1.0),
                    s * d.z + a.line_start.z + bob,
                    env * sinus(1.5f64.to_radians(), 0.5, 0.3),
                    env * sinus(1.0f64.to_radians(), 0.6, 0.0) + 8f64.to_radians(),
                    env * sinus(2f64.to_radians(), 0.4, 0.5) + a.line_yaw,
                ]
            }
            TrajectoryKind::Hover => {
                let env = Jet::min_jerk(t, 0.0, 1.5);
                [
                    env * sinus(0.03, 0.13, 0.0) + c.x,
                    env * sinus(0.025, 0.21, 1.0) + c.y,
                    env * sinus(0.02, 0.17, 2.0) + c.z,
                    env * sinus(1f64.to_radians(), 0.3, 0.0),
                    env * sinus(1f64.to_radians(), 0.23, 1.0),
                    env * sinus(3f64.to_radians(), 0.07, 0.0) + a.base_yaw,
                ]
            }
            TrajectoryKind::Figure8 => self.figure8(t, 12.0, 1.5, 45.0, 5.0),
            TrajectoryKind::Aggressive => self.figure8(t, 3.2, 2.0, 70.0, 10.0),
        }
    }

    /// A lemniscate `x = A sin(w t)`, `y = B sin(2 w t)` about the area centre (symmetric
    /// under a half turn about it), yaw swinging `yaw_deg` at the loop rate, roll/pitch
    /// `tilt_deg`, all ramped in over `ramp` seconds.
    fn figure8(&self, t: Jet, period: f64, ramp: f64, yaw_deg: f64, tilt_deg: f64) -> [Jet; 6] {
        let a = &self.area;
        let c = a.center;
        let w = TAU / period;
        let env = Jet::min_jerk(t, 0.0, ramp);
        let amp_x = a.half.x.min(1.2);
        let amp_y = a.half.y.min(0.5);
        let ph = t * w;
        [
            env * ph.sin() * amp_x + c.x,
            env * (ph * 2.0).sin() * amp_y + c.y,
            env * (t * (0.5 * w) + 0.5).sin() * 0.1 + c.z,
            env * (ph * 1.3 + 0.4).sin() * tilt_deg.to_radians(),
            env * (ph * 0.9 + 1.1).sin() * tilt_deg.to_radians(),
            env * (ph + PI / 2.0).sin() * yaw_deg.to_radians() + a.base_yaw,
        ]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector2;

    fn area() -> FlightArea {
        FlightArea {
            center: Vector3::new(3.0, 2.3, 1.2),
            half: Vector2::new(1.7, 1.0),
            base_yaw: PI / 2.0,
            line_start: Vector3::new(1.75, 2.2, 1.2),
            line_end: Vector3::new(4.25, 2.2, 1.2),
            line_yaw: PI / 2.0,
        }
    }

    /// Velocity, acceleration and body rate against central differences of pose.
    #[test]
    fn derivatives_match_finite_differences() {
        for kind in [
            TrajectoryKind::Thesis,
            TrajectoryKind::Hover,
            TrajectoryKind::Figure8,
            TrajectoryKind::Aggressive,
        ] {
            let tr = Trajectory::new(kind, area());
            for t in [0.7, 2.3, 5.1] {
                let h = 1e-5;
                let (a, s, b) = (tr.flight(t - h), tr.flight(t), tr.flight(t + h));
                let v = (b.position - a.position) / (2.0 * h);
                assert!((v - s.velocity).norm() < 1e-6, "{kind:?} v at {t}");
                let acc = (b.velocity - a.velocity) / (2.0 * h);
                assert!((acc - s.acceleration).norm() < 1e-5, "{kind:?} a at {t}");
                // R(t+h) = R(t) Exp(omega h) to first order.
                let w = (a.rotation.inverse() * b.rotation).scaled_axis() / (2.0 * h);
                assert!(
                    (w - s.omega_body).norm() < 1e-6,
                    "{kind:?} w at {t}: {w} vs {}",
                    s.omega_body
                );
            }
        }
    }

    #[test]
    fn every_flight_starts_at_rest() {
        for kind in [
            TrajectoryKind::Thesis,
            TrajectoryKind::Figure8,
            TrajectoryKind::Aggressive,
        ] {
            let s = Trajectory::new(kind, area()).flight(0.0);
            assert!(s.velocity.norm() + s.acceleration.norm() + s.omega_body.norm() < 1e-12);
            assert!((s.specific_force(9.81).norm() - 9.81).abs() < 1e-12);
        }
    }
}
