//! Error-state Kalman filter core: nominal state, 18-state error covariance, propagation at
//! IMU rate and pose correction. No history here (see `delayed`).
//!
//! Error state, in this order: rotation `dtheta` (local, `R_true = R * Exp(dtheta)`),
//! position `dp` (MAP), velocity `dv` (MAP), accelerometer bias, gyro bias, gravity `dg`
//! (MAP). Gravity is a state because it is derived from the origin pose: an origin rotation
//! error is a gravity error, and the two start perfectly correlated ([`initial_covariance`]),
//! so the fixes that correct the rotation also correct gravity. The pose part of
//! the covariance is converted to the boundary convention (right perturbation of `t_map_imu`,
//! translation in IMU axes) by [`pose_covariance`].
//!
//! IMU model: `accel = R^T (a_map - g_map) + b_a + n_a` (specific force),
//! `gyro = omega + b_g + n_g`; biases are random walks. What the model lacks (the map's
//! error, the IMU's scale and misalignment) is a position walk and a walk of MAP's rotation,
//! which turns attitude and gravity together (see [`add_map_rotation_walk`]).

use nalgebra::{Matrix3, Matrix6, SMatrix, Translation3, UnitQuaternion, Vector3};

use maploc_geom::pose::{hat, right_difference};
use maploc_geom::{Covariance6, MonoTime, Pose, Vector6};

use crate::params::EskfParams;

/// Error-state dimension.
pub const N: usize = 18;
pub type Cov18 = SMatrix<f64, N, N>;
type Mat6x18 = SMatrix<f64, 6, N>;
type Mat18x6 = SMatrix<f64, N, 6>;

/// Indices of the error-state blocks.
pub const ROT: usize = 0;
pub const POS: usize = 3;
pub const VEL: usize = 6;
pub const BA: usize = 9;
pub const BG: usize = 12;
pub const GRAV: usize = 15;

/// The nominal state at time `t`.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Nominal {
    pub t: MonoTime,
    pub p: Vector3<f64>,
    pub v: Vector3<f64>,
    /// MAP_R_IMU.
    pub q: UnitQuaternion<f64>,
    pub ba: Vector3<f64>,
    pub bg: Vector3<f64>,
    /// Gravity in MAP, m/s^2.
    pub g: Vector3<f64>,
}

impl Nominal {
    pub fn pose(&self) -> Pose {
        Pose::from_parts(Translation3::from(self.p), self.q)
    }
}

/// Nominal state plus error covariance.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Filter {
    pub x: Nominal,
    pub p: Cov18,
}

/// One IMU measurement as the filter uses it.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct ImuInput {
    pub accel: Vector3<f64>,
    pub gyro: Vector3<f64>,
}

impl ImuInput {
    /// The input for the interval between two samples: their mean. Holding either endpoint
    /// instead shifts the integrated motion by half a sample period (2 ms at 250 Hz), which
    /// is a velocity error of 2 ms x the change in acceleration: millimetres per second in a
    /// figure-eight, and millimetres after a 300 ms prediction.
    pub fn interval(from: &ImuInput, to: &ImuInput) -> ImuInput {
        ImuInput {
            accel: (from.accel + to.accel) * 0.5,
            gyro: (from.gyro + to.gyro) * 0.5,
        }
    }
}

/// Noise model, fixed for a run.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Model {
    g_norm: f64,
    sa2: f64,
    sg2: f64,
    sba2: f64,
    sbg2: f64,
    /// Unmodelled pose error rates: position (m^2/s) and rotation (rad^2/s).
    sp2: f64,
    sr2: f64,
    /// Factor on `sp2` and `sr2` (see `model_error`).
    model_error_scale: f64,
}

impl Model {
    pub fn new(p: &EskfParams, gravity_map: Vector3<f64>) -> Self {
        Model {
            g_norm: gravity_map.norm(),
            sa2: p.accel_noise_density.powi(2),
            sg2: p.gyro_noise_density.powi(2),
            sba2: p.accel_bias_random_walk.powi(2),
            sbg2: p.gyro_bias_random_walk.powi(2),
            sp2: p.model_error_position.powi(2),
            sr2: p.model_error_rotation.powi(2),
            model_error_scale: 1.0,
        }
    }

    /// Scales the model-error rates (a factor learnt from the innovations).
    pub fn set_model_error_scale(&mut self, scale: f64) {
        self.model_error_scale = scale;
    }

    /// Propagates nominal state and covariance to time `t` with one measurement held constant
    /// over the interval (a no-op when `t` is not after the state's time). Allocation-free.
    /// The specific force is rotated into MAP at the interval's mid-rotation: at the start
    /// rotation, a 120 deg/s yaw turns a horizontal acceleration by 0.24 deg too few per
    /// 4 ms step, a lag like the one [`ImuInput::interval`] removes.
    pub fn propagate_to(&self, f: &mut Filter, m: &ImuInput, t: MonoTime) {
        let dt = t.secs_since(f.x.t);
        if dt <= 0.0 {
            return;
        }
        let x = &mut f.x;
        let a_b = m.accel - x.ba;
        let w = m.gyro - x.bg;
        let half_rot = UnitQuaternion::from_scaled_axis(w * (0.5 * dt));
        let d_rot = half_rot * half_rot;
        let r = (x.q * half_rot).to_rotation_matrix().into_inner();
        let a_w = r * a_b + x.g;
        x.p += x.v * dt + a_w * (0.5 * dt * dt);
        x.v += a_w * dt;
        x.q *= d_rot;
        x.q.renormalize_fast();

        let blocks = Blocks {
            rt: d_rot.to_rotation_matrix().into_inner().transpose(),
            r,
            m: -(r * hat(&a_b)) * dt,
            dt,
        };
        let mut pn = propagate_covariance(&f.p, &blocks);
        add_map_rotation_walk(&mut pn, &x.q, &x.g, self.sr2 * self.model_error_scale * dt);
        for i in 0..3 {
            pn[(ROT + i, ROT + i)] += self.sg2 * dt;
            pn[(POS + i, POS + i)] += self.sp2 * self.model_error_scale * dt;
            pn[(VEL + i, VEL + i)] += self.sa2 * dt;
            pn[(BA + i, BA + i)] += self.sba2 * dt;
            pn[(BG + i, BG + i)] += self.sbg2 * dt;
        }
        f.p = (pn + pn.transpose()) * 0.5;
        f.x.t = t;
    }
}

/// Adds the rotation model error as a random walk of MAP itself, variance `var` (rad^2) about
/// each MAP axis: a fix made against a map that is warped or turned a little where the rig
/// is turns the attitude and gravity in MAP together (`dtheta = R^T eps`,
/// `dg = eps x g`), so the accelerometer still reads the same specific force. A walk of the
/// attitude alone said that a fix's tilt is an attitude error the accelerometer would see:
/// it either leaked into the acceleration or kept the map's local tilt out of the estimate
/// (real depth against a fused map: 1.3 deg off the map's tilt where it warps).
fn add_map_rotation_walk(p: &mut Cov18, q: &UnitQuaternion<f64>, g: &Vector3<f64>, var: f64) {
    let rt = q.to_rotation_matrix().into_inner().transpose();
    let gh = hat(g);
    let rot_grav = rt * gh * var;
    let grav_grav = gh * gh.transpose() * var;
    for i in 0..3 {
        p[(ROT + i, ROT + i)] += var;
        for j in 0..3 {
            p[(GRAV + i, GRAV + j)] += grav_grav[(i, j)];
            p[(ROT + i, GRAV + j)] += rot_grav[(i, j)];
            p[(GRAV + j, ROT + i)] += rot_grav[(i, j)];
        }
    }
}

/// The non-identity blocks of the error-state transition F (see [`transition`]).
struct Blocks {
    /// Exp(omega dt)^T.
    rt: Matrix3<f64>,
    /// MAP_R_IMU.
    r: Matrix3<f64>,
    /// -R [a]x dt.
    m: Matrix3<f64>,
    dt: f64,
}

/// The dense transition matrix (reference for the sparse product, and for tests):
/// rot' = Rt rot - dt bg; pos' = pos + dt vel; vel' = vel + M rot - R dt ba + dt g.
#[cfg(test)]
fn transition(b: &Blocks) -> Cov18 {
    let mut fm = Cov18::identity();
    fm.fixed_view_mut::<3, 3>(ROT, ROT).copy_from(&b.rt);
    fm.fixed_view_mut::<3, 3>(ROT, BG)
        .copy_from(&(Matrix3::identity() * -b.dt));
    fm.fixed_view_mut::<3, 3>(POS, VEL)
        .copy_from(&(Matrix3::identity() * b.dt));
    fm.fixed_view_mut::<3, 3>(VEL, ROT).copy_from(&b.m);
    fm.fixed_view_mut::<3, 3>(VEL, BA).copy_from(&(-b.r * b.dt));
    fm.fixed_view_mut::<3, 3>(VEL, GRAV)
        .copy_from(&(Matrix3::identity() * b.dt));
    fm
}

/// Applies F on the left to the 3-row blocks of `p` (columns untouched): only the rotation,
/// position and velocity rows change. About a quarter of the dense F P F^T cost.
fn left_apply(p: &Cov18, b: &Blocks) -> Cov18 {
    let mut a = *p;
    let row = |i: usize| p.fixed_rows::<3>(i).into_owned();
    let (rot, vel, ba, bg, g) = (row(ROT), row(VEL), row(BA), row(BG), row(GRAV));
    a.fixed_rows_mut::<3>(ROT)
        .copy_from(&(b.rt * rot - bg * b.dt));
    a.fixed_rows_mut::<3>(POS)
        .copy_from(&(row(POS) + vel * b.dt));
    a.fixed_rows_mut::<3>(VEL)
        .copy_from(&(vel + b.m * rot - (b.r * b.dt) * ba + g * b.dt));
    a
}

/// F P F^T using the sparsity of F: F (F P)^T, P symmetric.
fn propagate_covariance(p: &Cov18, b: &Blocks) -> Cov18 {
    let a = left_apply(p, b);
    left_apply(&a.transpose(), b)
}

/// Measurement Jacobian of a pose fix (right perturbation, translation in IMU axes).
fn pose_jacobian(q: &UnitQuaternion<f64>) -> Mat6x18 {
    let mut h = Mat6x18::zeros();
    h.fixed_view_mut::<3, 3>(0, ROT)
        .copy_from(&Matrix3::identity());
    h.fixed_view_mut::<3, 3>(3, POS)
        .copy_from(&q.to_rotation_matrix().into_inner().transpose());
    h
}

/// Innovation of a pose measurement and its normalized squared size (NIS).
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Innovation {
    pub z: Vector6,
    pub s: Matrix6<f64>,
    pub nis: f64,
}

/// Innovation `log(T_pred^-1 T_meas)` with covariance `H P H^T + R`.
pub fn innovation(f: &Filter, meas: &Pose, r: &Covariance6) -> Option<Innovation> {
    let z = right_difference(&f.x.pose(), meas);
    let h = pose_jacobian(&f.x.q);
    let s = h * f.p * h.transpose() + r;
    let s_inv = s.try_inverse()?;
    let nis = (z.transpose() * s_inv * z)[(0, 0)];
    Some(Innovation { z, s, nis })
}

/// Kalman update with a pose measurement (Joseph form), then error injection.
pub fn correct(model: &Model, f: &mut Filter, inn: &Innovation, r: &Covariance6) -> bool {
    let h = pose_jacobian(&f.x.q);
    let Some(s_inv) = inn.s.try_inverse() else {
        return false;
    };
    let k: Mat18x6 = f.p * h.transpose() * s_inv;
    let dx = k * inn.z;
    inject(&mut f.x, &dx);
    // Gravity keeps its magnitude; only its direction in MAP is uncertain.
    f.x.g = f.x.g.normalize() * model.g_norm;
    let ikh = Cov18::identity() - k * h;
    let pn = ikh * f.p * ikh.transpose() + k * r * k.transpose();
    f.p = project_gravity(&((pn + pn.transpose()) * 0.5), &f.x.g);
    true
}

/// Removes the gravity magnitude from the covariance: `P <- G P G^T` with `G` the identity
/// but `I - u u^T` on the gravity block (`u` along gravity). The magnitude is fixed (the
/// renormalization after each update throws a radial correction away), so a covariance that
/// kept a radial variance would let fixes "correct" a vertical acceleration error through
/// gravity, discard it, and still believe it corrected: the vertical estimate then drifts
/// with an overconfident covariance instead of moving the accelerometer bias.
fn project_gravity(p: &Cov18, g: &Vector3<f64>) -> Cov18 {
    let u = g.normalize();
    let pi = Matrix3::identity() - u * u.transpose();
    let mut a = *p;
    let rows = pi * p.fixed_rows::<3>(GRAV);
    a.fixed_rows_mut::<3>(GRAV).copy_from(&rows);
    let cols = a.fixed_columns::<3>(GRAV) * pi;
    a.fixed_columns_mut::<3>(GRAV).copy_from(&cols);
    a
}

fn inject(x: &mut Nominal, dx: &SMatrix<f64, N, 1>) {
    let dth = Vector3::new(dx[ROT], dx[ROT + 1], dx[ROT + 2]);
    x.q *= UnitQuaternion::from_scaled_axis(dth);
    x.q.renormalize_fast();
    x.p += Vector3::new(dx[POS], dx[POS + 1], dx[POS + 2]);
    x.v += Vector3::new(dx[VEL], dx[VEL + 1], dx[VEL + 2]);
    x.ba += Vector3::new(dx[BA], dx[BA + 1], dx[BA + 2]);
    x.bg += Vector3::new(dx[BG], dx[BG + 1], dx[BG + 2]);
    x.g += Vector3::new(dx[GRAV], dx[GRAV + 1], dx[GRAV + 2]);
}

/// Resets the pose to a measurement (re-acquisition): pose covariance := the measurement's,
/// pose/other cross terms cleared, velocity uncertainty raised to at least `sigma_v`. The
/// velocity keeps its body-frame value (a kidnapped rig keeps moving the way its IMU says),
/// so it turns with the orientation jump.
pub fn reset_pose(f: &mut Filter, meas: &Pose, r: &Covariance6, sigma_v: f64) {
    let turn = meas.rotation * f.x.q.inverse();
    f.x.v = turn * f.x.v;
    f.x.p = meas.translation.vector;
    f.x.q = meas.rotation;
    let rot = meas.rotation.to_rotation_matrix().into_inner();
    let mut j = Matrix6::identity();
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&rot);
    let pose_cov = j * r * j.transpose();
    for a in 0..N {
        for b in 0..6 {
            f.p[(a, b)] = 0.0;
            f.p[(b, a)] = 0.0;
        }
    }
    f.p.fixed_view_mut::<6, 6>(0, 0).copy_from(&pose_cov);
    for i in 0..3 {
        let v = &mut f.p[(VEL + i, VEL + i)];
        *v = v.max(sigma_v * sigma_v);
    }
}

/// Pose covariance of a filter in the boundary convention (right perturbation of
/// `t_map_imu`, rotation then translation in IMU axes).
pub fn pose_covariance(f: &Filter) -> Covariance6 {
    let rt = f.x.q.to_rotation_matrix().into_inner().transpose();
    let mut j = Matrix6::identity();
    j.fixed_view_mut::<3, 3>(3, 3).copy_from(&rt);
    j * f.p.fixed_view::<6, 6>(0, 0) * j.transpose()
}

/// Covariance of the velocity, MAP axes (its error state is in MAP already).
pub fn velocity_covariance(f: &Filter) -> Matrix3<f64> {
    f.p.fixed_view::<3, 3>(6, 6).into_owned()
}

/// Initial covariance from the configured 1-sigmas. `rest_force` is the mean specific force
/// at rest (IMU axes) and `origin_rot` the origin's MAP_R_IMU that gravity was derived from:
/// `g = -R f`, so a rotation error `dtheta` of the origin is a gravity error
/// `dg = R [f]x dtheta` (perfectly correlated), plus accelerometer-bias-sized independent
/// uncertainty.
pub fn initial_covariance(
    p: &EskfParams,
    rest_force: &Vector3<f64>,
    origin_rot: &UnitQuaternion<f64>,
) -> Cov18 {
    let mut c = Cov18::zeros();
    for i in 0..3 {
        c[(ROT + i, ROT + i)] = p.initial_sigma_rotation.powi(2);
        c[(POS + i, POS + i)] = p.initial_sigma_position.powi(2);
        c[(VEL + i, VEL + i)] = p.initial_sigma_velocity.powi(2);
        c[(BA + i, BA + i)] = p.initial_sigma_accel_bias.powi(2);
        c[(BG + i, BG + i)] = p.initial_sigma_gyro_bias.powi(2);
    }
    let j = origin_rot.to_rotation_matrix().into_inner() * hat(rest_force);
    let prr = c.fixed_view::<3, 3>(ROT, ROT).into_owned();
    let pgg = j * prr * j.transpose() + Matrix3::identity() * p.initial_sigma_accel_bias.powi(2);
    c.fixed_view_mut::<3, 3>(GRAV, GRAV).copy_from(&pgg);
    c.fixed_view_mut::<3, 3>(GRAV, ROT).copy_from(&(j * prr));
    c.fixed_view_mut::<3, 3>(ROT, GRAV)
        .copy_from(&(prr * j.transpose()));
    project_gravity(&c, &(origin_rot * rest_force))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn filter_at_rest() -> (Model, Filter) {
        let params = EskfParams::default();
        let model = Model::new(&params, Vector3::new(0.0, 0.0, -9.81));
        let f = Filter {
            x: Nominal {
                t: MonoTime::ZERO,
                p: Vector3::zeros(),
                v: Vector3::zeros(),
                q: UnitQuaternion::identity(),
                ba: Vector3::zeros(),
                bg: Vector3::zeros(),
                g: Vector3::new(0.0, 0.0, -9.81),
            },
            p: initial_covariance(
                &params,
                &Vector3::new(0.0, 0.0, 9.81),
                &UnitQuaternion::identity(),
            ),
        };
        (model, f)
    }

    #[test]
    fn sparse_covariance_propagation_equals_the_dense_product() {
        let mut p = Cov18::zeros();
        for i in 0..N {
            for j in 0..N {
                p[(i, j)] = ((i * 7 + j * 3) % 11) as f64 * 0.01 + if i == j { 1.0 } else { 0.0 };
            }
        }
        let p = (p + p.transpose()) * 0.5;
        let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 1.1)
            .to_rotation_matrix()
            .into_inner();
        let b = Blocks {
            rt: UnitQuaternion::from_euler_angles(0.01, 0.02, -0.03)
                .to_rotation_matrix()
                .into_inner(),
            r,
            m: -(r * hat(&Vector3::new(0.5, -1.0, 9.8))) * 0.004,
            dt: 0.004,
        };
        let f = transition(&b);
        let dense = f * p * f.transpose();
        assert!((propagate_covariance(&p, &b) - dense).norm() < 1e-12);
    }

    #[test]
    fn level_rig_at_rest_stays_put_and_grows_uncertain() {
        let (model, mut f) = filter_at_rest();
        let m = ImuInput {
            accel: Vector3::new(0.0, 0.0, 9.81),
            gyro: Vector3::zeros(),
        };
        let p0 = f.p[(POS, POS)];
        for k in 1..=250 {
            model.propagate_to(&mut f, &m, MonoTime::from_millis_f64(4.0 * k as f64));
        }
        assert!(f.x.p.norm() < 1e-9 && f.x.v.norm() < 1e-9);
        assert!(f.p[(POS, POS)] > p0);
        assert_eq!(f.x.t, MonoTime::from_nanos(1_000_000_000));
    }

    #[test]
    fn constant_acceleration_integrates_exactly() {
        // 1 m/s^2 along x for 1 s: x = 0.5 m, v = 1 m/s.
        let (model, mut f) = filter_at_rest();
        let m = ImuInput {
            accel: Vector3::new(1.0, 0.0, 9.81),
            gyro: Vector3::zeros(),
        };
        for k in 1..=100 {
            model.propagate_to(&mut f, &m, MonoTime::from_millis_f64(10.0 * k as f64));
        }
        assert!((f.x.p.x - 0.5).abs() < 1e-9, "{}", f.x.p.x);
        assert!((f.x.v.x - 1.0).abs() < 1e-9);
    }

    #[test]
    fn a_steady_turn_rotates_the_acceleration_at_mid_step() {
        // Yawing at 2 rad/s (115 deg/s) with 2 m/s^2 forward for about a quarter turn: the MAP
        // acceleration turns with the rig, v = (a / w) (sin wT, 1 - cos wT), about (1, 1) m/s.
        // Rotating each 4 ms step's force at the step's start rotation lags by half a step:
        // 6 mm/s off here.
        let (model, mut f) = filter_at_rest();
        let (a, w) = (2.0, 2.0);
        let m = ImuInput {
            accel: Vector3::new(a, 0.0, 9.81),
            gyro: Vector3::new(0.0, 0.0, w),
        };
        let steps = 196; // 0.784 s, 4 ms each
        for k in 1..=steps {
            model.propagate_to(&mut f, &m, MonoTime::from_millis_f64(4.0 * k as f64));
        }
        let t = steps as f64 * 0.004;
        let want = Vector3::new((w * t).sin(), 1.0 - (w * t).cos(), 0.0) * (a / w);
        assert!((f.x.v - want).norm() < 1e-5, "{:?} vs {want:?}", f.x.v);
    }

    #[test]
    fn the_map_rotation_walk_turns_attitude_and_gravity_so_the_accelerometer_cannot_see_it() {
        // A rig at rest, tilted 20 deg in a map whose gravity is tilted too: the walk's
        // rotation variance is the rate asked for, gravity gets the tilt part of it, and the
        // specific force at rest, f = R^T (0 - g), has no variance from it.
        let q = UnitQuaternion::from_euler_angles(0.35, -0.2, 1.0);
        let g = UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.03)
            * Vector3::new(0.0, 0.0, -9.81);
        let var = 1e-4;
        let mut p = Cov18::zeros();
        add_map_rotation_walk(&mut p, &q, &g, var);
        let rt = q.to_rotation_matrix().into_inner().transpose();
        let f = rt * -g;
        // df = [f]x dtheta - R^T dg (right perturbation of R, dg in MAP).
        let mut h = SMatrix::<f64, 3, N>::zeros();
        h.fixed_view_mut::<3, 3>(0, ROT).copy_from(&hat(&f));
        h.fixed_view_mut::<3, 3>(0, GRAV).copy_from(&-rt);
        let seen = h * p * h.transpose();
        assert!(seen.norm() < 1e-12, "the accelerometer sees {seen}");
        let prr = p.fixed_view::<3, 3>(ROT, ROT).into_owned();
        assert!((prr - Matrix3::identity() * var).norm() < 1e-15);
        // Gravity's variance: var g^2 about each horizontal axis, none along gravity.
        let u = g.normalize();
        let pgg = p.fixed_view::<3, 3>(GRAV, GRAV).into_owned();
        assert!((u.transpose() * pgg * u)[(0, 0)].abs() < 1e-15);
        assert!((pgg.trace() - 2.0 * var * g.norm_squared()).abs() < 1e-12);
    }

    #[test]
    fn tilted_map_gravity_is_removed() {
        // MAP rotated 30 deg about x: gravity has a y component; a rig at rest aligned with
        // MAP reads the rotated specific force and must not move.
        let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.5);
        let g = tilt.inverse() * Vector3::new(0.0, 0.0, -9.81);
        let params = EskfParams::default();
        let model = Model::new(&params, g);
        let (_, mut f) = filter_at_rest();
        f.x.g = g;
        let m = ImuInput {
            accel: -g,
            gyro: Vector3::zeros(),
        };
        for k in 1..=500 {
            model.propagate_to(&mut f, &m, MonoTime::from_millis_f64(4.0 * k as f64));
        }
        assert!(f.x.p.norm() < 1e-9);
    }

    #[test]
    fn exact_measurement_with_tiny_noise_pulls_state_onto_it() {
        let (_, mut f) = filter_at_rest();
        let meas = maploc_geom::pose::exp(&Vector6::new(0.02, -0.01, 0.03, 0.05, -0.04, 0.02));
        let r = Covariance6::identity() * 1e-10;
        let inn = innovation(&f, &meas, &r).unwrap();
        let model = Model::new(&EskfParams::default(), Vector3::new(0.0, 0.0, -9.81));
        assert!(correct(&model, &mut f, &inn, &r));
        let (dt, dr) = maploc_geom::pose::pose_distance(&f.x.pose(), &meas);
        assert!(dt < 1e-4 && dr < 1e-3, "{dt} {dr}");
        assert!(f.p[(POS, POS)] < 1e-8);
    }

    #[test]
    fn gravity_magnitude_has_no_variance_and_a_vertical_error_goes_into_the_bias() {
        // The accelerometer reads 5 mm/s^2 more than the filter's gravity magnitude (local
        // gravity 9.815 vs 9.81); fixes at 30 Hz say the rig stays put. The error must end in
        // the z bias. A covariance that kept a radial gravity variance sent part of every
        // correction into the magnitude, which is then renormalized away: the height drifted
        // while the filter believed it had corrected.
        let (model, mut f) = filter_at_rest();
        let m = ImuInput {
            accel: Vector3::new(0.0, 0.0, 9.815),
            gyro: Vector3::zeros(),
        };
        let r = Covariance6::from_diagonal(&Vector6::new(1e-6, 1e-6, 1e-6, 4e-6, 4e-6, 4e-6));
        let mut worst_late = 0.0f64;
        for k in 1..=2500 {
            let t = MonoTime::from_millis_f64(4.0 * k as f64);
            model.propagate_to(&mut f, &m, t);
            if k % 8 == 0 {
                let inn = innovation(&f, &Pose::identity(), &r).unwrap();
                assert!(correct(&model, &mut f, &inn, &r));
            }
            let g_radial = f.p.fixed_view::<3, 3>(GRAV, GRAV)[(2, 2)];
            assert!(g_radial.abs() < 1e-18, "radial gravity variance {g_radial}");
            if k > 1250 {
                worst_late = worst_late.max(f.x.p.z.abs());
            }
        }
        assert!((f.x.ba.z - 0.005).abs() < 5e-4, "z bias {}", f.x.ba.z);
        assert!(worst_late < 2e-4, "height {worst_late} m in the last 5 s");
    }

    #[test]
    fn nis_of_a_one_sigma_offset_is_about_one() {
        let (_, f) = filter_at_rest();
        let sigma = (f.p[(POS, POS)] + 1e-4).sqrt();
        let meas = Pose::translation(sigma, 0.0, 0.0);
        let r = Covariance6::identity() * 1e-4;
        let inn = innovation(&f, &meas, &r).unwrap();
        assert!((inn.nis - 1.0).abs() < 1e-6, "{}", inn.nis);
    }

    #[test]
    fn pose_covariance_expresses_translation_in_imu_axes() {
        let (_, mut f) = filter_at_rest();
        f.x.q = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), std::f64::consts::FRAC_PI_2);
        f.p = Cov18::zeros();
        f.p[(POS, POS)] = 4.0; // MAP x variance: IMU y after a 90 deg yaw
        let c = pose_covariance(&f);
        assert!((c[(4, 4)] - 4.0).abs() < 1e-12 && c[(3, 3)].abs() < 1e-12);
    }
}
