//! IMU synthesis: exact specific force, angular rate and field in the body frame, then the
//! PhidgetSpatial 1044's errors (turn-on bias, bias random walk, white noise, count
//! resolution, range limits; see [`crate::config::ImuNoise`]).

use maploc_geom::{ImuSample, MonoTime};
use nalgebra::{Matrix3, UnitQuaternion, Vector3};
use rand::Rng;
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use serde::{Deserialize, Serialize};

use crate::config::{ImuAxisErrors, ImuConfig, STANDARD_GRAVITY};

/// The biases in effect for one sample (body frame): measured = true + bias + white noise.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct TrueBias {
    /// Stamp of the sample (sequence clock; calibration samples on their own clock).
    pub t: MonoTime,
    /// m/s^2.
    pub accel: Vector3<f64>,
    /// rad/s.
    pub gyro: Vector3<f64>,
}

/// The local field in WORLD (ENU), gauss: north is +y turned east by the declination, the
/// field dips `inclination_deg` below the horizontal.
pub fn field_world(cfg: &ImuConfig) -> Vector3<f64> {
    let inc = cfg.inclination_deg.to_radians();
    let dec = cfg.declination_deg.to_radians();
    let h = cfg.field_gauss * inc.cos();
    Vector3::new(h * dec.sin(), h * dec.cos(), -cfg.field_gauss * inc.sin())
}

/// Scale-factor and misalignment matrices drawn for one run ([`crate::config::ImuAxisErrors`]):
/// measured = `K * true` (+ bias + noise), `K = diag(1 + s) * A`, the rows of `A` the unit
/// sensing axes in body coordinates.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct AxisMatrices {
    pub accel: Matrix3<f64>,
    pub gyro: Matrix3<f64>,
}

impl AxisMatrices {
    /// The identity (ideal axes).
    pub fn ideal() -> Self {
        AxisMatrices {
            accel: Matrix3::identity(),
            gyro: Matrix3::identity(),
        }
    }

    /// Draws both triads' errors.
    pub fn draw(e: &ImuAxisErrors, rng: &mut ChaCha8Rng) -> Self {
        let mut one = || {
            let mut k = Matrix3::zeros();
            for i in 0..3 {
                let axis = Vector3::ith(i, 1.0);
                // A random direction perpendicular to the axis, tilted by exactly the angle.
                let perp = loop {
                    let v = normal3(rng);
                    let p = v - axis * v.dot(&axis);
                    if p.norm() > 1e-3 {
                        break p.normalize();
                    }
                };
                let a = e.misalignment_deg.to_radians();
                let row = axis * a.cos() + perp * a.sin();
                let mag = if e.scale_max > e.scale_min {
                    rng.random_range(e.scale_min..=e.scale_max)
                } else {
                    e.scale_min
                };
                let sign = if rng.random::<bool>() { 1.0 } else { -1.0 };
                k.set_row(i, &(row.transpose() * (1.0 + sign * mag)));
            }
            k
        };
        let accel = one();
        let gyro = one();
        AxisMatrices { accel, gyro }
    }
}

/// Produces one measured sample at a time; keeps the bias state between calls.
pub struct ImuSynth {
    cfg: ImuConfig,
    axes: AxisMatrices,
    field: Vector3<f64>,
    bias_a: Vector3<f64>,
    bias_g: Vector3<f64>,
    dt: f64,
}

fn normal3(rng: &mut ChaCha8Rng) -> Vector3<f64> {
    Vector3::from_fn(|_, _| rng.sample(StandardNormal))
}

/// Rounds to a multiple of `step`; `+ 0.0` turns a rounded `-0.0` into `0.0` for the files.
fn quantize(x: f64, step: f64) -> f64 {
    (x / step).round() * step + 0.0
}

impl ImuSynth {
    /// Draws the turn-on biases (zero when noise is off).
    pub fn new(cfg: &ImuConfig, rng: &mut ChaCha8Rng) -> ImuSynth {
        let n = &cfg.noise;
        let (bias_a, bias_g) = if n.enabled {
            (
                normal3(rng) * n.accel_turn_on_bias_mps2,
                normal3(rng) * n.gyro_turn_on_bias_radps,
            )
        } else {
            (Vector3::zeros(), Vector3::zeros())
        };
        ImuSynth {
            cfg: cfg.clone(),
            axes: AxisMatrices::ideal(),
            field: field_world(cfg),
            bias_a,
            bias_g,
            dt: 1.0 / cfg.rate_hz,
        }
    }

    /// Draws the scale-factor and misalignment errors of `imu.axis_errors` from `rng` (its own
    /// stream, so that switching them on leaves the noise draws alone); ideal axes when unset.
    pub fn with_axis_errors(mut self, rng: &mut ChaCha8Rng) -> Self {
        if let Some(e) = &self.cfg.axis_errors {
            self.axes = AxisMatrices::draw(e, rng);
        }
        self
    }

    /// The axis errors in use.
    pub fn axes(&self) -> &AxisMatrices {
        &self.axes
    }

    /// One measurement at stamp `t` from the true specific force and body rate, and the true
    /// attitude `R_world_imu` for the magnetometer (`with_mag`: this sample carries a
    /// reading). Returns the sample and the biases it contains, then advances the walk.
    pub fn measure(
        &mut self,
        t: MonoTime,
        specific_force: &Vector3<f64>,
        omega_body: &Vector3<f64>,
        r_world_imu: &UnitQuaternion<f64>,
        with_mag: bool,
        rng: &mut ChaCha8Rng,
    ) -> (ImuSample, TrueBias) {
        let n = &self.cfg.noise;
        let mag_true = r_world_imu.inverse() * self.field;
        let bias = TrueBias {
            t,
            accel: self.bias_a,
            gyro: self.bias_g,
        };
        let specific_force = &(self.axes.accel * specific_force);
        let omega_body = &(self.axes.gyro * omega_body);
        if !n.enabled {
            let s = ImuSample {
                t,
                accel: *specific_force,
                gyro: *omega_body,
                mag: with_mag.then_some(mag_true),
            };
            return (s, bias);
        }
        let mut accel = specific_force + self.bias_a + normal3(rng) * n.accel_white_mps2;
        let mut gyro = omega_body + self.bias_g + normal3(rng) * n.gyro_white_radps;
        let mag_noise = normal3(rng) * n.mag_white_gauss;
        let mut mag = mag_true + mag_noise;
        if n.quantize {
            accel = accel.map(quantize_accel);
            gyro = Vector3::new(
                quantize_gyro(gyro.x, false),
                quantize_gyro(gyro.y, false),
                quantize_gyro(gyro.z, true),
            );
            mag = mag.map(|m| quantize(m.clamp(-MAG_LIMIT_G, MAG_LIMIT_G), MAG_STEP_G));
        }
        let sq = self.dt.sqrt();
        self.bias_a += normal3(rng) * (n.accel_bias_walk * sq);
        self.bias_g += normal3(rng) * (n.gyro_bias_walk * sq);
        let s = ImuSample {
            t,
            accel,
            gyro,
            mag: with_mag.then_some(mag),
        };
        (s, bias)
    }
}

/// 1044 counts (phidgetspatial-usb.md section 4): the device switches to its precision range
/// below 2 g and 100 deg/s by itself.
const ACCEL_FINE_G: f64 = 76.3e-6;
const ACCEL_COARSE_G: f64 = 0.977e-3;
const ACCEL_LIMIT_G: f64 = 8.0;
const GYRO_FINE_XY_DPS: f64 = 0.0201;
const GYRO_FINE_Z_DPS: f64 = 0.0134;
const GYRO_COARSE_DPS: f64 = 0.07;
const GYRO_LIMIT_DPS: f64 = 2000.0;
const MAG_STEP_G: f64 = 3.03e-3;
const MAG_LIMIT_G: f64 = 5.6;

fn quantize_accel(a: f64) -> f64 {
    let g = a / STANDARD_GRAVITY;
    let step = if g.abs() < 2.0 {
        ACCEL_FINE_G
    } else {
        ACCEL_COARSE_G
    };
    quantize(g, step).clamp(-ACCEL_LIMIT_G, ACCEL_LIMIT_G) * STANDARD_GRAVITY
}

fn quantize_gyro(w: f64, z_axis: bool) -> f64 {
    let d = w.to_degrees();
    let step = match (d.abs() < 100.0, z_axis) {
        (true, false) => GYRO_FINE_XY_DPS,
        (true, true) => GYRO_FINE_Z_DPS,
        (false, _) => GYRO_COARSE_DPS,
    };
    quantize(d, step)
        .clamp(-GYRO_LIMIT_DPS, GYRO_LIMIT_DPS)
        .to_radians()
}

#[cfg(test)]
mod tests {
    use super::*;
    use rand::SeedableRng;

    #[test]
    fn field_has_its_strength_and_dip() {
        let cfg = ImuConfig::default();
        let f = field_world(&cfg);
        assert!((f.norm() - 0.5).abs() < 1e-12);
        assert!((f.z / f.norm() + 60f64.to_radians().sin()).abs() < 1e-12);
        assert!(f.x.abs() < 1e-12 && f.y > 0.0);
    }

    #[test]
    fn quantization_uses_the_devices_counts() {
        // 1.0 g is in the precision range: multiples of 76.3 ug.
        let q = quantize_accel(9.80665 * 1.00004);
        assert!(
            ((q / 9.80665) / ACCEL_FINE_G - ((q / 9.80665) / ACCEL_FINE_G).round()).abs() < 1e-6
        );
        assert!((quantize_accel(100.0 * 9.80665) - 8.0 * 9.80665).abs() < 1e-12);
        assert!((quantize_gyro(150f64.to_radians(), false).to_degrees() - 150.01).abs() < 0.036);
        assert!((quantize_gyro(0.01f64.to_radians(), true).to_degrees() - 0.0134).abs() < 1e-9);
    }

    #[test]
    fn noise_statistics_match_the_configuration() {
        let mut cfg = ImuConfig::default();
        cfg.noise.accel_turn_on_bias_mps2 = 0.0;
        cfg.noise.accel_bias_walk = 0.0;
        cfg.noise.quantize = false;
        let mut rng = ChaCha8Rng::seed_from_u64(7);
        let mut s = ImuSynth::new(&cfg, &mut rng);
        let f = Vector3::new(0.0, 0.0, 9.81);
        let n = 20_000;
        let mut sum2 = 0.0;
        for k in 0..n {
            let (m, _) = s.measure(
                MonoTime(k),
                &f,
                &Vector3::zeros(),
                &UnitQuaternion::identity(),
                false,
                &mut rng,
            );
            sum2 += (m.accel.x).powi(2);
        }
        let sigma = (sum2 / n as f64).sqrt();
        let expect = cfg.noise.accel_white_mps2;
        assert!((sigma / expect - 1.0).abs() < 0.03, "{sigma} vs {expect}");
    }
}
