//! IMU calibration math of the thesis (thesis-digest §4.2), pure.
//!
//! - [`MovingAverage`]: the per-axis moving average of the last `n` accelerations (thesis
//!   default 20, at most [`MovingAverage::MAX_WINDOW`] as the thesis' `-f` flag); at start it
//!   averages only the samples it has.
//! - [`six_position_offsets`]: the thesis' per-axis sensor offsets `offset = xp + xn`.
//! - [`rest_calibration`]: from a static (rest) recording, the thesis' "calibration offset" (the
//!   mean of the FIX-frame specific force `FIX_R_IMU * a`, gravity and bias together), the mean
//!   body-frame specific force, the gyro bias (mean rate) and the noise standard deviations.
//! - [`ImuCalibration`]: what `maploc calibrate` writes (TOML) and the localizer reads.
//!
//! Units: m/s^2 (specific force, +9.81 up at rest as ROS `imu/data_raw`), rad/s.

use maploc_geom::{ImuRecord, ImuSample};
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

/// Errors of the calibration math; indices are positions in the input slice.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum CalibrationError {
    #[error("moving-average size {0} is out of range 1..={max}", max = MovingAverage::MAX_WINDOW)]
    WindowSize(usize),
    #[error("{what}: no samples (record the IMU at rest for a few seconds)")]
    Empty { what: &'static str },
    #[error("{what}: sample {index} has a non-finite accelerometer, gyro or orientation value")]
    NonFinite { what: &'static str, index: usize },
    #[error("{file}: not a calibration file: {message}")]
    Toml { file: String, message: String },
    #[error(
        "six-position recording with {axis} up reads {reading:?} m/s^2 (mean): its largest \
         component is not {axis}; check which recording is which"
    )]
    WrongAxisUp {
        axis: &'static str,
        reading: [f64; 3],
    },
}

/// Moving average of 3-vectors over the last `n` pushes, in a fixed-capacity ring (no heap).
#[derive(Clone, Debug)]
pub struct MovingAverage {
    buf: [Vector3<f64>; MovingAverage::MAX_WINDOW],
    n: usize,
    len: usize,
    next: usize,
    /// Running sum of the samples held; re-summed from the buffer each time the ring wraps so
    /// add/subtract rounding cannot accumulate over a long flight.
    sum: Vector3<f64>,
}

impl MovingAverage {
    /// Largest window, the limit of the thesis processor's `-f` flag.
    pub const MAX_WINDOW: usize = 50;

    pub fn new(n: usize) -> Result<Self, CalibrationError> {
        if n == 0 || n > Self::MAX_WINDOW {
            return Err(CalibrationError::WindowSize(n));
        }
        Ok(MovingAverage {
            buf: [Vector3::zeros(); Self::MAX_WINDOW],
            n,
            len: 0,
            next: 0,
            sum: Vector3::zeros(),
        })
    }

    pub fn window(&self) -> usize {
        self.n
    }

    /// Number of samples currently averaged (`min(pushed, n)`).
    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    pub fn reset(&mut self) {
        self.len = 0;
        self.next = 0;
        self.sum = Vector3::zeros();
    }

    /// Adds a sample and returns the mean of the last `min(pushed, n)` samples.
    pub fn push(&mut self, v: Vector3<f64>) -> Vector3<f64> {
        if self.len == self.n {
            self.sum -= self.buf[self.next];
        } else {
            self.len += 1;
        }
        self.buf[self.next] = v;
        self.sum += v;
        self.next += 1;
        if self.next == self.n {
            self.next = 0;
            self.sum = self.buf[..self.len]
                .iter()
                .fold(Vector3::zeros(), |a, b| a + b);
        }
        self.mean()
    }

    /// Mean of the samples held (zero when empty).
    pub fn mean(&self) -> Vector3<f64> {
        if self.len == 0 {
            return Vector3::zeros();
        }
        self.sum / self.len as f64
    }
}

/// The thesis' six-position offsets: `offset_i = xp_i + xn_i`, where `plus_up[i]` is the mean
/// accelerometer reading (body frame, m/s^2) with body axis `+i` pointing up and `minus_up[i]`
/// with `-i` up; only component `i` of each is used.
///
/// Note: with readings `xp = g + b` and `xn = -g + b` this is `2 b`; the bias itself is
/// [`six_position_bias`]. The thesis defines the offset this way (and its code never applied it).
pub fn six_position_offsets(
    plus_up: &[Vector3<f64>; 3],
    minus_up: &[Vector3<f64>; 3],
) -> Vector3<f64> {
    Vector3::from_fn(|i, _| plus_up[i][i] + minus_up[i][i])
}

/// Accelerometer bias per axis from the six-position test, `(xp + xn) / 2`, m/s^2.
pub fn six_position_bias(
    plus_up: &[Vector3<f64>; 3],
    minus_up: &[Vector3<f64>; 3],
) -> Vector3<f64> {
    six_position_offsets(plus_up, minus_up) / 2.0
}

/// Scale factor per axis from the six-position test, `(xp - xn) / (2 g)` (1 for a perfect sensor).
pub fn six_position_scale(
    plus_up: &[Vector3<f64>; 3],
    minus_up: &[Vector3<f64>; 3],
    gravity: f64,
) -> Vector3<f64> {
    Vector3::from_fn(|i, _| (plus_up[i][i] - minus_up[i][i]) / (2.0 * gravity))
}

const AXIS_NAMES: [[&str; 3]; 2] = [["+x", "+y", "+z"], ["-x", "-y", "-z"]];

/// Checks that a six-position mean has the expected axis up: component `axis` must be the
/// largest in magnitude, with the sign `positive`.
pub fn check_axis_up(
    mean: &Vector3<f64>,
    axis: usize,
    positive: bool,
) -> Result<(), CalibrationError> {
    let largest = mean.iamax();
    let sign_ok = (mean[axis] > 0.0) == positive;
    if largest == axis && sign_ok {
        Ok(())
    } else {
        Err(CalibrationError::WrongAxisUp {
            axis: AXIS_NAMES[usize::from(!positive)][axis],
            reading: [mean.x, mean.y, mean.z],
        })
    }
}

/// Mean accelerometer reading of a recording (body frame, m/s^2).
pub fn mean_accel(
    samples: &[ImuSample],
    what: &'static str,
) -> Result<Vector3<f64>, CalibrationError> {
    if samples.is_empty() {
        return Err(CalibrationError::Empty { what });
    }
    let mut sum = Vector3::zeros();
    for (index, s) in samples.iter().enumerate() {
        if !s.accel.iter().all(|x| x.is_finite()) {
            return Err(CalibrationError::NonFinite { what, index });
        }
        sum += s.accel;
    }
    Ok(sum / samples.len() as f64)
}

/// Statistics of a rest recording.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct RestCalibration {
    pub samples: usize,
    /// Duration from the first to the last sample, s.
    pub duration_s: f64,
    /// Thesis calibration offset: mean of `FIX_R_IMU * a` over the recording, m/s^2 in FIX
    /// (gravity plus the accelerometer bias seen in FIX), subtracted in FIX by thesis mode.
    pub mean_specific_force_fix: Vector3<f64>,
    /// Mean specific force in the body frame, m/s^2 (its norm is the local gravity plus bias).
    pub mean_accel_body: Vector3<f64>,
    /// Gyro bias: the mean angular rate at rest, rad/s, body frame.
    pub gyro_bias: Vector3<f64>,
    /// Per-axis standard deviation of the accelerometer (sample std, n - 1), m/s^2.
    pub accel_std: Vector3<f64>,
    /// Per-axis standard deviation of the gyro, rad/s.
    pub gyro_std: Vector3<f64>,
}

/// Rest calibration of a static recording (thesis `imu_calibration.txt`), records with the
/// orientation filter's `FIX_R_IMU`.
pub fn rest_calibration(records: &[ImuRecord]) -> Result<RestCalibration, CalibrationError> {
    const WHAT: &str = "rest recording";
    let n = records.len();
    if n == 0 {
        return Err(CalibrationError::Empty { what: WHAT });
    }
    let mut fix = Vector3::zeros();
    let mut acc = Vector3::zeros();
    let mut gyr = Vector3::zeros();
    for (index, r) in records.iter().enumerate() {
        let s = &r.sample;
        let q = r.orientation.coords;
        let ok = s
            .accel
            .iter()
            .chain(s.gyro.iter())
            .chain(q.iter())
            .all(|x| x.is_finite());
        if !ok {
            return Err(CalibrationError::NonFinite { what: WHAT, index });
        }
        fix += r.orientation * s.accel;
        acc += s.accel;
        gyr += s.gyro;
    }
    let nf = n as f64;
    let (acc, gyr) = (acc / nf, gyr / nf);
    let mut acc_var = Vector3::zeros();
    let mut gyr_var = Vector3::zeros();
    for r in records {
        acc_var += (r.sample.accel - acc).component_mul(&(r.sample.accel - acc));
        gyr_var += (r.sample.gyro - gyr).component_mul(&(r.sample.gyro - gyr));
    }
    let denom = (n.max(2) - 1) as f64;
    Ok(RestCalibration {
        samples: n,
        duration_s: records[n - 1].sample.t.secs_since(records[0].sample.t),
        mean_specific_force_fix: fix / nf,
        mean_accel_body: acc,
        gyro_bias: gyr,
        accel_std: (acc_var / denom).map(f64::sqrt),
        gyro_std: (gyr_var / denom).map(f64::sqrt),
    })
}

/// Six-position results, when the test was done.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct SixPosition {
    /// Thesis offsets `xp + xn` per axis, m/s^2 (see [`six_position_offsets`]).
    pub offsets: Vector3<f64>,
    /// Accelerometer bias `(xp + xn) / 2` per axis, m/s^2.
    pub accel_bias: Vector3<f64>,
    /// Scale factor `(xp - xn) / 2g` per axis.
    pub scale: Vector3<f64>,
}

/// The calibration file (TOML) that `maploc calibrate` writes and the localizer reads.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ImuCalibration {
    /// What the file was computed from (paths), for the record.
    pub source: String,
    pub rest: RestCalibration,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub six_position: Option<SixPosition>,
}

impl ImuCalibration {
    /// Parses the TOML text of a calibration file; `source` names it in errors (a path).
    /// Unknown keys are errors, so a typo does not silently fall back to defaults.
    pub fn from_toml(text: &str, source: &str) -> Result<Self, CalibrationError> {
        toml::from_str(text).map_err(|e| CalibrationError::Toml {
            file: source.to_owned(),
            message: e.to_string(),
        })
    }

    /// The TOML text of the calibration file.
    pub fn to_toml(&self) -> String {
        // Plain numbers, strings and arrays: serialization cannot fail.
        toml::to_string_pretty(self).expect("calibration serializes to TOML")
    }

    /// Builds the six-position part from the six mean readings (`plus_up[i]`: `+i` up).
    pub fn six_position_from_means(
        plus_up: &[Vector3<f64>; 3],
        minus_up: &[Vector3<f64>; 3],
        gravity: f64,
    ) -> Result<SixPosition, CalibrationError> {
        for i in 0..3 {
            check_axis_up(&plus_up[i], i, true)?;
            check_axis_up(&minus_up[i], i, false)?;
        }
        Ok(SixPosition {
            offsets: six_position_offsets(plus_up, minus_up),
            accel_bias: six_position_bias(plus_up, minus_up),
            scale: six_position_scale(plus_up, minus_up, gravity),
        })
    }
}

/// Limits beyond which a rest recording is taken to have moved (see [`rest_moved`]). They sit
/// well above a MEMS unit's noise at rest (the PhidgetSpatial 1044 specifies 280 µg and
/// 0.095 deg/s RMS: 0.003 m/s^2, 0.0017 rad/s) and its turn-on gyro bias (about 0.2 deg/s),
/// and below a hand's tremor or a rig being carried.
pub const REST_ACCEL_STD_MAX_MPS2: f64 = 0.05;
pub const REST_GYRO_STD_MAX_RPS: f64 = 0.01;
pub const REST_GYRO_MEAN_MAX_RPS: f64 = 0.05;

/// Why the rest recording looks like the rig moved (so its gravity and gyro bias are off),
/// or `None` when it looks still.
pub fn rest_moved(rest: &RestCalibration) -> Option<String> {
    let mut why = Vec::new();
    let a = rest.accel_std.max();
    if a > REST_ACCEL_STD_MAX_MPS2 {
        why.push(format!(
            "accelerometer std {a:.3} m/s^2 > {REST_ACCEL_STD_MAX_MPS2}"
        ));
    }
    let g = rest.gyro_std.max();
    if g > REST_GYRO_STD_MAX_RPS {
        why.push(format!("gyro std {g:.4} rad/s > {REST_GYRO_STD_MAX_RPS}"));
    }
    let m = rest.gyro_bias.norm();
    if m > REST_GYRO_MEAN_MAX_RPS {
        why.push(format!(
            "mean rotation rate {m:.3} rad/s > {REST_GYRO_MEAN_MAX_RPS}"
        ));
    }
    (!why.is_empty()).then(|| why.join(", "))
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::MonoTime;
    use nalgebra::UnitQuaternion;

    fn rec(
        t_ms: i64,
        accel: Vector3<f64>,
        gyro: Vector3<f64>,
        q: UnitQuaternion<f64>,
    ) -> ImuRecord {
        ImuRecord {
            sample: ImuSample {
                t: MonoTime::from_micros(t_ms * 1000),
                accel,
                gyro,
                mag: None,
            },
            orientation: q,
        }
    }

    #[test]
    fn moving_average_averages_only_what_it_has_then_the_last_n() {
        let mut m = MovingAverage::new(3).unwrap();
        assert_eq!(m.mean(), Vector3::zeros());
        assert_eq!(m.push(Vector3::new(3.0, 0.0, 0.0)).x, 3.0);
        assert_eq!(m.push(Vector3::new(6.0, 0.0, 0.0)).x, 4.5);
        assert_eq!(m.push(Vector3::new(9.0, 0.0, 0.0)).x, 6.0);
        // The first sample leaves the window.
        assert_eq!(
            m.push(Vector3::new(12.0, 3.0, -3.0)),
            Vector3::new(9.0, 1.0, -1.0)
        );
        assert_eq!(m.len(), 3);
        m.reset();
        assert_eq!(
            m.push(Vector3::new(1.0, 2.0, 3.0)),
            Vector3::new(1.0, 2.0, 3.0)
        );
    }

    #[test]
    fn moving_average_matches_a_direct_mean_over_a_long_run() {
        let mut m = MovingAverage::new(7).unwrap();
        let xs: Vec<Vector3<f64>> = (0..10_000)
            .map(|i| Vector3::new((i as f64 * 0.37).sin() * 1e3, i as f64 * 1e-3, 9.81))
            .collect();
        for (i, x) in xs.iter().enumerate() {
            let got = m.push(*x);
            let lo = i.saturating_sub(6);
            let want: Vector3<f64> =
                xs[lo..=i].iter().fold(Vector3::zeros(), |a, b| a + b) / (i - lo + 1) as f64;
            assert!(
                (got - want).norm() < 1e-9,
                "sample {i}: {got:?} vs {want:?}"
            );
        }
    }

    #[test]
    fn moving_average_window_bounds() {
        assert_eq!(
            MovingAverage::new(0).unwrap_err(),
            CalibrationError::WindowSize(0)
        );
        assert!(MovingAverage::new(51)
            .unwrap_err()
            .to_string()
            .contains("1..=50"));
        assert_eq!(MovingAverage::new(50).unwrap().window(), 50);
    }

    #[test]
    fn six_position_known_answer() {
        // Bias (-0.06, -0.09, -0.075) and scale 1.01 on x: the thesis' measured offsets
        // (-0.12, -0.18, -0.15) are twice the bias.
        let g = 9.81;
        let b = Vector3::new(-0.06, -0.09, -0.075);
        let plus = [
            Vector3::new(g * 1.01 + b.x, 0.01, 0.02),
            Vector3::new(0.0, g + b.y, -0.01),
            Vector3::new(0.03, 0.0, g + b.z),
        ];
        let minus = [
            Vector3::new(-g * 1.01 + b.x, 0.0, 0.0),
            Vector3::new(0.0, -g + b.y, 0.0),
            Vector3::new(0.0, 0.0, -g + b.z),
        ];
        let off = six_position_offsets(&plus, &minus);
        assert!((off - Vector3::new(-0.12, -0.18, -0.15)).norm() < 1e-12);
        let six = ImuCalibration::six_position_from_means(&plus, &minus, g).unwrap();
        assert!((six.accel_bias - b).norm() < 1e-12);
        assert!((six.scale - Vector3::new(1.01, 1.0, 1.0)).norm() < 1e-12);
    }

    #[test]
    fn six_position_rejects_a_swapped_recording() {
        let g = 9.81;
        let plus = [
            Vector3::new(g, 0.0, 0.0),
            Vector3::new(0.0, 0.0, g), // +z up where +y was expected
            Vector3::new(0.0, 0.0, g),
        ];
        let minus = [
            Vector3::new(-g, 0.0, 0.0),
            Vector3::new(0.0, -g, 0.0),
            Vector3::new(0.0, 0.0, -g),
        ];
        let e = ImuCalibration::six_position_from_means(&plus, &minus, g).unwrap_err();
        assert!(e.to_string().contains("+y up"), "{e}");
        assert!(check_axis_up(&Vector3::new(-g, 0.0, 0.0), 0, true).is_err());
        assert!(check_axis_up(&Vector3::new(-g, 0.0, 0.0), 0, false).is_ok());
    }

    #[test]
    fn rest_calibration_known_answer() {
        // Tilted 90 deg about x (body y up): FIX_R_IMU maps body y to FIX z.
        let q = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::FRAC_PI_2);
        let recs = [
            rec(
                0,
                Vector3::new(0.1, 9.7, 0.0),
                Vector3::new(0.01, 0.0, 0.0),
                q,
            ),
            rec(
                4,
                Vector3::new(0.1, 9.9, 0.2),
                Vector3::new(0.03, -0.02, 0.0),
                q,
            ),
        ];
        let c = rest_calibration(&recs).unwrap();
        assert_eq!(c.samples, 2);
        assert!((c.duration_s - 0.004).abs() < 1e-12);
        assert!((c.mean_accel_body - Vector3::new(0.1, 9.8, 0.1)).norm() < 1e-12);
        // body (0.1, 9.8, 0.1) -> FIX (0.1, -0.1, 9.8).
        assert!((c.mean_specific_force_fix - Vector3::new(0.1, -0.1, 9.8)).norm() < 1e-12);
        assert!((c.gyro_bias - Vector3::new(0.02, -0.01, 0.0)).norm() < 1e-12);
        // Sample std of two values a, b is |a - b| / sqrt 2.
        let s2 = std::f64::consts::SQRT_2;
        assert!((c.accel_std - Vector3::new(0.0, 0.2 / s2, 0.2 / s2)).norm() < 1e-12);
        assert!((c.gyro_std - Vector3::new(0.02 / s2, 0.02 / s2, 0.0)).norm() < 1e-12);
    }

    #[test]
    fn rest_calibration_errors_name_the_sample() {
        assert_eq!(
            rest_calibration(&[]).unwrap_err(),
            CalibrationError::Empty {
                what: "rest recording"
            }
        );
        let q = UnitQuaternion::identity();
        let recs = [
            rec(0, Vector3::z() * 9.8, Vector3::zeros(), q),
            rec(4, Vector3::new(f64::NAN, 0.0, 9.8), Vector3::zeros(), q),
        ];
        let e = rest_calibration(&recs).unwrap_err();
        assert!(e.to_string().contains("sample 1"), "{e}");
        assert!(mean_accel(&[], "+x up")
            .unwrap_err()
            .to_string()
            .contains("+x up"));
    }

    #[test]
    fn calibration_file_round_trips_through_toml() {
        let q = UnitQuaternion::identity();
        let rest = rest_calibration(&[
            rec(
                0,
                Vector3::new(0.0, 0.0, 9.8),
                Vector3::new(0.001, 0.0, 0.0),
                q,
            ),
            rec(
                4,
                Vector3::new(0.0, 0.1, 9.8),
                Vector3::new(0.0, 0.002, 0.0),
                q,
            ),
        ])
        .unwrap();
        let cal = ImuCalibration {
            source: "sequence_1/imu_calibration.txt".into(),
            rest,
            six_position: None,
        };
        let text = cal.to_toml();
        assert_eq!(ImuCalibration::from_toml(&text, "cal.toml").unwrap(), cal);
        let bad = text.replace("source", "sauce");
        let e = ImuCalibration::from_toml(&bad, "cal.toml")
            .unwrap_err()
            .to_string();
        assert!(
            e.starts_with("cal.toml: not a calibration file") && e.contains("sauce"),
            "{e}"
        );
    }
}

#[cfg(test)]
mod rest_moved_tests {
    use super::*;
    use maploc_geom::MonoTime;
    use nalgebra::UnitQuaternion;

    fn rest(shake: f64, spin: f64) -> RestCalibration {
        let records: Vec<ImuRecord> = (0..500)
            .map(|i| {
                // Deterministic, zero-mean, std ~ amplitude / sqrt(2).
                let w = (i as f64 * 0.7).sin();
                ImuRecord {
                    sample: ImuSample {
                        t: MonoTime(i * 4_000_000),
                        accel: Vector3::new(0.003 * w + shake * w, -0.003 * w, 9.81),
                        gyro: Vector3::new(0.0017 * w, spin, -0.0017 * w),
                        mag: None,
                    },
                    orientation: UnitQuaternion::identity(),
                }
            })
            .collect();
        rest_calibration(&records).unwrap()
    }

    #[test]
    fn a_still_rig_passes_and_shaking_or_turning_is_named() {
        assert_eq!(rest_moved(&rest(0.0, 0.0)), None);
        let shaken = rest_moved(&rest(0.2, 0.0)).unwrap();
        assert!(shaken.contains("accelerometer std"), "{shaken}");
        let turning = rest_moved(&rest(0.0, 0.2)).unwrap();
        assert!(turning.contains("mean rotation rate 0.200"), "{turning}");
    }
}
