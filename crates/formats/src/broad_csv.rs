//! The CSV layout of our BROAD trial conversion (Laidig et al., "BROAD — A Benchmark for Robust
//! Inertial Orientation Estimation", 2021): a header line, then one sample per line.
//!
//! Columns are found by header name, so trimmed copies (fewer columns, any order) read too:
//! - required: `t_s` (seconds), `acc_{x,y,z}_mps2` (m/s^2, specific force), `gyr_{x,y,z}_rps`
//!   (rad/s);
//! - optional: `mag_{x,y,z}_uT` (µT; converted to gauss), `gt_q{w,x,y,z}` (ground-truth
//!   orientation IMU -> ENU, scalar first, `nan` where the cameras lost the markers) and
//!   `movement` (1 = scored sample).
//!
//! IMU axes are the sensor's own (no mounting rotation is applied).

use std::fs::File;
use std::io::{self, BufRead, BufReader};
use std::path::Path;

use maploc_geom::{ImuSample, MonoTime};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

/// Gauss per microtesla.
const GAUSS_PER_UT: f64 = 0.01;

const REQUIRED: [&str; 7] = [
    "t_s",
    "acc_x_mps2",
    "acc_y_mps2",
    "acc_z_mps2",
    "gyr_x_rps",
    "gyr_y_rps",
    "gyr_z_rps",
];
const MAG: [&str; 3] = ["mag_x_uT", "mag_y_uT", "mag_z_uT"];
const GT: [&str; 4] = ["gt_qw", "gt_qx", "gt_qy", "gt_qz"];
const MOVEMENT: &str = "movement";

/// A BROAD trial in memory. The vectors have one entry per sample.
#[derive(Clone, Debug, Default, PartialEq)]
pub struct BroadTrial {
    /// Samples with `t` = `t_s` on the trial's clock; `mag` in gauss (`None` when the file has no
    /// magnetometer columns or the value is `nan`).
    pub samples: Vec<ImuSample>,
    /// Ground-truth `ENU_R_IMU` per sample, `None` where unknown (or no such columns).
    pub ground_truth: Vec<Option<UnitQuaternion<f64>>>,
    /// `movement == 1` per sample (all false without the column).
    pub movement: Vec<bool>,
}

/// A BROAD CSV could not be read.
#[derive(Debug, thiserror::Error)]
pub enum BroadCsvError {
    #[error("{name}: {source}")]
    Io {
        name: String,
        #[source]
        source: io::Error,
    },
    #[error(
        "{name}:1: header lacks column `{column}` (a BROAD CSV needs t_s, acc_*_mps2, gyr_*_rps)"
    )]
    MissingColumn { name: String, column: &'static str },
    #[error(
        "{name}:{line}: expected {expected} comma-separated columns as the header, found {found}"
    )]
    ColumnCount {
        name: String,
        line: usize,
        expected: usize,
        found: usize,
    },
    #[error("{name}:{line}: column `{column}` is not a number: `{text}`")]
    NotANumber {
        name: String,
        line: usize,
        column: String,
        text: String,
    },
    #[error("{name}:{line}: time `t_s` = {this} s does not increase after {previous} s")]
    TimeNotIncreasing {
        name: String,
        line: usize,
        previous: f64,
        this: f64,
    },
    #[error("{name}:{line}: accelerometer or gyro value is not finite")]
    NotFinite { name: String, line: usize },
}

/// True when `header` (the first line of a file) is a BROAD CSV header.
pub fn is_broad_header(header: &str) -> bool {
    let cols: Vec<&str> = header.trim().split(',').map(str::trim).collect();
    REQUIRED.iter().all(|r| cols.contains(r))
}

pub fn read_broad_csv(path: impl AsRef<Path>) -> Result<BroadTrial, BroadCsvError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let file = File::open(path).map_err(|source| BroadCsvError::Io {
        name: name.clone(),
        source,
    })?;
    read_broad_csv_from(BufReader::new(file), &name)
}

/// Reads a BROAD CSV from any reader; `name` appears in errors.
pub fn read_broad_csv_from(reader: impl BufRead, name: &str) -> Result<BroadTrial, BroadCsvError> {
    let io_err = |source| BroadCsvError::Io {
        name: name.to_owned(),
        source,
    };
    let mut lines = reader.lines();
    let header = match lines.next() {
        Some(h) => h.map_err(io_err)?,
        None => String::new(),
    };
    let cols: Vec<String> = header
        .trim()
        .split(',')
        .map(|c| c.trim().to_owned())
        .collect();
    let find = |c: &str| cols.iter().position(|h| h == c);
    let mut req = [0usize; 7];
    for (slot, c) in req.iter_mut().zip(REQUIRED) {
        *slot = find(c).ok_or_else(|| BroadCsvError::MissingColumn {
            name: name.to_owned(),
            column: c,
        })?;
    }
    let mag: Option<Vec<usize>> = MAG.iter().map(|c| find(c)).collect();
    let gt: Option<Vec<usize>> = GT.iter().map(|c| find(c)).collect();
    let movement = find(MOVEMENT);

    let mut trial = BroadTrial::default();
    let mut values = vec![0.0f64; cols.len()];
    let mut previous: Option<f64> = None;
    for (i, line) in lines.enumerate() {
        let line_no = i + 2;
        let line = line.map_err(io_err)?;
        if line.trim().is_empty() {
            continue;
        }
        let mut found = 0;
        for (j, tok) in line.split(',').enumerate() {
            found = j + 1;
            if j >= values.len() {
                continue;
            }
            let tok = tok.trim();
            values[j] = tok.parse().map_err(|_| BroadCsvError::NotANumber {
                name: name.to_owned(),
                line: line_no,
                column: cols[j].clone(),
                text: tok.to_owned(),
            })?;
        }
        if found != cols.len() {
            return Err(BroadCsvError::ColumnCount {
                name: name.to_owned(),
                line: line_no,
                expected: cols.len(),
                found,
            });
        }
        let v = |k: usize| values[req[k]];
        let t = v(0);
        if !req.iter().all(|&k| values[k].is_finite()) {
            return Err(BroadCsvError::NotFinite {
                name: name.to_owned(),
                line: line_no,
            });
        }
        if let Some(p) = previous.filter(|&p| t <= p) {
            return Err(BroadCsvError::TimeNotIncreasing {
                name: name.to_owned(),
                line: line_no,
                previous: p,
                this: t,
            });
        }
        previous = Some(t);
        let m = mag
            .as_ref()
            .map(|m| Vector3::new(values[m[0]], values[m[1]], values[m[2]]) * GAUSS_PER_UT)
            .filter(|m| m.iter().all(|x| x.is_finite()));
        trial.samples.push(ImuSample {
            t: MonoTime::from_secs_f64(t),
            accel: Vector3::new(v(1), v(2), v(3)),
            gyro: Vector3::new(v(4), v(5), v(6)),
            mag: m,
        });
        let q = gt
            .as_ref()
            .map(|g| Quaternion::new(values[g[0]], values[g[1]], values[g[2]], values[g[3]]))
            .filter(|q| q.coords.iter().all(|x| x.is_finite()) && q.norm() > 0.5)
            .map(UnitQuaternion::from_quaternion);
        trial.ground_truth.push(q);
        trial
            .movement
            .push(movement.is_some_and(|k| values[k] == 1.0));
    }
    Ok(trial)
}

#[cfg(test)]
mod tests {
    use super::*;

    const SAMPLE: &str = "t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyr_x_rps,gyr_y_rps,gyr_z_rps,\
mag_x_uT,mag_y_uT,mag_z_uT,gt_qw,gt_qx,gt_qy,gt_qz,movement
0,0.087017288,0.112934212,9.85026113,0.00319569786,0.00319569786,0,0.405826149,16.1633417,-42.7047423,nan,nan,nan,nan,0
0.0035,0.087,0.1129,9.7836,0.00426,0.00213,-0.00533,-0.04,16.47,-42.11,0.72315,0.03391,0.04657,0.68828,1
";

    #[test]
    fn reads_the_dataset_layout_in_gauss() {
        assert!(is_broad_header(SAMPLE.lines().next().unwrap()));
        assert!(!is_broad_header("imu_1 0 0 0 0 1 0 0 0 0 0 9.8"));
        let t = read_broad_csv_from(SAMPLE.as_bytes(), "trial.csv").unwrap();
        assert_eq!(t.samples.len(), 2);
        assert_eq!(t.samples[1].t, MonoTime::from_micros(3500));
        assert_eq!(t.samples[0].accel.z, 9.85026113);
        let m = t.samples[0].mag.unwrap();
        assert!((m - Vector3::new(0.00405826149, 0.161633417, -0.427047423)).norm() < 1e-12);
        assert_eq!(t.ground_truth[0], None);
        assert!((t.ground_truth[1].unwrap().w - 0.72315).abs() < 1e-4);
        assert_eq!(t.movement, vec![false, true]);
    }

    #[test]
    fn trimmed_columns_read_without_optional_parts() {
        let csv = "gyr_x_rps,gyr_y_rps,gyr_z_rps,t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2\n0,0,1,0.5,0,0,9.8\n";
        let t = read_broad_csv_from(csv.as_bytes(), "x.csv").unwrap();
        assert_eq!(t.samples[0].gyro.z, 1.0);
        assert_eq!(t.samples[0].t, MonoTime::from_micros(500_000));
        assert_eq!((t.samples[0].mag, t.ground_truth[0]), (None, None));
    }

    #[test]
    fn errors_name_file_and_line() {
        let head = "t_s,acc_x_mps2,acc_y_mps2,acc_z_mps2,gyr_x_rps,gyr_y_rps,gyr_z_rps\n";
        let cases = [
            (
                "t_s,acc_x_mps2\n0,1\n".to_owned(),
                "x.csv:1: header lacks column `acc_y_mps2`",
            ),
            (
                format!("{head}0,0,0,9.8,0,0,0\n0.1,0,0,9.8,0,0\n"),
                "x.csv:3: expected 7",
            ),
            (
                format!("{head}0,0,0,9.8,0,zero,0\n"),
                "x.csv:2: column `gyr_y_rps`",
            ),
            (
                format!("{head}0.1,0,0,9.8,0,0,0\n0.1,0,0,9.8,0,0,0\n"),
                "x.csv:3: time",
            ),
            (
                format!("{head}0,0,nan,9.8,0,0,0\n"),
                "x.csv:2: accelerometer",
            ),
        ];
        for (csv, want) in cases {
            let e = read_broad_csv_from(csv.as_bytes(), "x.csv")
                .unwrap_err()
                .to_string();
            assert!(e.contains(want), "{e}");
        }
    }
}
