//! One line of a thesis IMU file (`imus_data.txt`, `imu_calibration.txt`):
//!
//! `imu_<k> <t_ms> qx qy qz qw wx wy wz ax ay az [mx my mz]`
//!
//! - `k`: 1-based sample index; `t_ms`: milliseconds on the sequence clock (integers in the
//!   thesis' files, decimals with µs in ours);
//! - `qx qy qz qw`: `FIX_R_IMU`, the orientation filter's attitude (Hamilton, scalar last);
//! - `wx wy wz`: angular rate, rad/s; `ax ay az`: specific force, m/s^2 (ROS units, body frame);
//! - our 3 optional trailing columns: magnetic field in gauss, `nan nan nan` when the sample had
//!   none. The thesis' parser reads 12 fields and ignores the rest.

use std::fmt::Write as _;

use maploc_geom::{ImuRecord, ImuSample, MonoTime};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Largest accepted `| |q| - 1 |` before an orientation is rejected instead of normalized
/// (files carry ~6 significant digits).
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;

const COLUMN_NAMES: [&str; 15] = [
    "imu_<k>", "t_ms", "qx", "qy", "qz", "qw", "wx", "wy", "wz", "ax", "ay", "az", "mx", "my", "mz",
];

/// What is wrong with one IMU line (the caller adds file and line number).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ImuLineError {
    #[error(
        "expected 12 columns `imu_<k> t_ms qx qy qz qw wx wy wz ax ay az` (or 15 with `mx my mz`), \
         found {found}"
    )]
    ColumnCount { found: usize },
    #[error("first column must be `imu_<k>` with an integer k, found `{text}`")]
    BadName { text: String },
    #[error("column {column} ({what}) is not a number: `{text}`")]
    NotANumber {
        column: usize,
        what: &'static str,
        text: String,
    },
    #[error("column {column} ({what}) is not finite: `{text}`")]
    NotFinite {
        column: usize,
        what: &'static str,
        text: String,
    },
    #[error("magnetometer columns must be three numbers or three `nan`, found `{text}`")]
    MixedMag { text: String },
    #[error(
        "orientation (qx qy qz qw) has norm {norm}, not 1 within {QUATERNION_NORM_TOLERANCE}: \
         is the column order `qx qy qz qw` (scalar last)?"
    )]
    NonUnitQuaternion { norm: f64 },
}

/// Parses one IMU line into its index `k` and the record (time = `t_ms` as is).
pub fn parse_imu_line(line: &str) -> Result<(u64, ImuRecord), ImuLineError> {
    let mut cols = [""; 15];
    let mut found = 0;
    for tok in line.split_ascii_whitespace() {
        if found < cols.len() {
            cols[found] = tok;
        }
        found += 1;
    }
    if found != 12 && found != 15 {
        return Err(ImuLineError::ColumnCount { found });
    }
    let k = cols[0]
        .strip_prefix("imu_")
        .and_then(|d| d.parse::<u64>().ok())
        .ok_or_else(|| ImuLineError::BadName {
            text: cols[0].to_owned(),
        })?;
    let num = |i: usize| -> Result<f64, ImuLineError> {
        let v: f64 = cols[i].parse().map_err(|_| ImuLineError::NotANumber {
            column: i + 1,
            what: COLUMN_NAMES[i],
            text: cols[i].to_owned(),
        })?;
        if v.is_finite() {
            Ok(v)
        } else {
            Err(ImuLineError::NotFinite {
                column: i + 1,
                what: COLUMN_NAMES[i],
                text: cols[i].to_owned(),
            })
        }
    };
    let t = MonoTime::from_millis_f64(num(1)?);
    let q = Quaternion::new(num(5)?, num(2)?, num(3)?, num(4)?);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(ImuLineError::NonUnitQuaternion { norm });
    }
    // Keep an already-unit quaternion bit for bit so our own files read back identical.
    let orientation = if (norm - 1.0).abs() < 1e-12 {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::from_quaternion(q)
    };
    let gyro = Vector3::new(num(6)?, num(7)?, num(8)?);
    let accel = Vector3::new(num(9)?, num(10)?, num(11)?);
    let mag = if found == 15 {
        let nan = |s: &str| s.eq_ignore_ascii_case("nan");
        if cols[12..15].iter().all(|c| nan(c)) {
            None
        } else if cols[12..15].iter().any(|c| nan(c)) {
            return Err(ImuLineError::MixedMag {
                text: cols[12..15].join(" "),
            });
        } else {
            Some(Vector3::new(num(12)?, num(13)?, num(14)?))
        }
    } else {
        None
    };
    Ok((
        k,
        ImuRecord {
            sample: ImuSample {
                t,
                accel,
                gyro,
                mag,
            },
            orientation,
        },
    ))
}

/// Appends one IMU line (with its `\n`) to `out`: time in ms with µs (3 decimals), every other
/// number in the shortest form that reads back to the same `f64`, and the 3 mag columns
/// (`nan` when none). `t_ms` is the record's time relative to the sequence zero.
pub fn format_imu_line(out: &mut String, k: u64, t_ms: f64, r: &ImuRecord) {
    let q = r.orientation.coords; // (x, y, z, w)
    let s = &r.sample;
    // Writing to a String cannot fail.
    let _ = write!(
        out,
        "imu_{k} {t_ms:.3} {} {} {} {} {} {} {} {} {} {}",
        q.x, q.y, q.z, q.w, s.gyro.x, s.gyro.y, s.gyro.z, s.accel.x, s.accel.y, s.accel.z
    );
    match s.mag {
        Some(m) => {
            let _ = write!(out, " {} {} {}", m.x, m.y, m.z);
        }
        None => out.push_str(" nan nan nan"),
    }
    out.push('\n');
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The sample line of thesis-digest §3 (integer ms, 12 columns).
    const THESIS_LINE: &str = "imu_1 0 -0.00707902 0.00783342 -0.948014 0.318055 -0.00492148 \
                               0.00492148 0 0.0478728 -0.180406 9.71857";

    #[test]
    fn thesis_sample_line_parses() {
        let (k, r) = parse_imu_line(THESIS_LINE).unwrap();
        assert_eq!(k, 1);
        assert_eq!(r.sample.t, MonoTime::ZERO);
        let q = r.orientation;
        assert!((q.norm() - 1.0).abs() < 1e-12);
        assert!((q.k - -0.948014).abs() < 1e-5 && (q.w - 0.318055).abs() < 1e-5);
        assert_eq!(r.sample.gyro, Vector3::new(-0.00492148, 0.00492148, 0.0));
        assert_eq!(r.sample.accel, Vector3::new(0.0478728, -0.180406, 9.71857));
        assert_eq!(r.sample.mag, None);
    }

    #[test]
    fn our_line_round_trips_with_and_without_mag() {
        let q = UnitQuaternion::from_euler_angles(0.1, -0.2, 2.5);
        let mut r = ImuRecord {
            sample: ImuSample {
                t: MonoTime::from_micros(1_234_567),
                accel: Vector3::new(0.1, -0.2, 9.81),
                gyro: Vector3::new(1e-7, -3.0, 0.25),
                mag: Some(Vector3::new(0.21, -0.03, -0.44)),
            },
            orientation: q,
        };
        for mag in [r.sample.mag, None] {
            r.sample.mag = mag;
            let mut line = String::new();
            format_imu_line(&mut line, 7, r.sample.t.as_millis_f64(), &r);
            assert!(
                line.starts_with("imu_7 1234.567 ") && line.ends_with('\n'),
                "{line}"
            );
            let (k, back) = parse_imu_line(&line).unwrap();
            assert_eq!((k, back), (7, r));
        }
    }

    #[test]
    fn malformed_lines_say_what_is_wrong() {
        let cases: [(&str, &str); 7] = [
            ("imu_1 0 0 0 0 1 0 0 0 0 0", "found 11"),
            ("imu_x 0 0 0 0 1 0 0 0 0 0 9.8", "imu_<k>"),
            ("imu_1 0 0 0 0 1 0 zero 0 0 0 9.8", "column 8 (wy)"),
            (
                "imu_1 inf 0 0 0 1 0 0 0 0 0 9.8",
                "column 2 (t_ms) is not finite",
            ),
            ("imu_1 0 0 0 0 1 0 0 0 0 0 9.8 0.1 nan 0.2", "three `nan`"),
            ("imu_1 0 0 0 0 2 0 0 0 0 0 9.8", "norm 2"),
            ("imu_1 0 0 0 0 1 0 0 0 0 0 9.8 a b c", "column 13 (mx)"),
        ];
        for (line, want) in cases {
            let e = parse_imu_line(line).unwrap_err().to_string();
            assert!(e.contains(want), "{line:?}: {e}");
        }
    }
}
