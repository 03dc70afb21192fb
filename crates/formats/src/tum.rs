//! TUM trajectory files, as the TUM RGB-D benchmark and evo read them.
//!
//! One pose per line: `timestamp tx ty tz qx qy qz qw`, separated by spaces or tabs.
//! - `timestamp`: seconds as a decimal number, on the sequence's clock (zero = the sequence's
//!   first sample of either sensor, design.md "Time"). It is parsed exactly to the nanosecond
//!   (no trip through `f64`), so large epoch stamps keep their microseconds.
//! - `tx ty tz`: position of the child frame in the parent frame, metres (for maploc:
//!   `t_map_imu`, the IMU body in MAP).
//! - `qx qy qz qw`: Hamilton unit quaternion of the rotation parent <- child, scalar last.
//!
//! Reading skips blank lines and lines starting with `#`. Decisions, documented here because
//! evo makes other ones:
//! - A quaternion whose norm is within [`QUATERNION_NORM_TOLERANCE`] of 1 is normalized
//!   (files carry rounded numbers: 4 decimals already leave ~1e-4); beyond that the line is an
//!   error, because such a row is a corrupt or mis-ordered file (evo would silently normalize
//!   it). A quaternion already unit within 1e-12 is kept bit for bit, so a file we wrote reads
//!   back identical.
//! - Timestamps must increase strictly: association and RPE pair selection assume time order,
//!   and a repeated stamp means two poses claim the same instant.
//!
//! Writing produces 9 decimals for time (exact nanoseconds) and the shortest decimal form that
//! reads back to the same `f64` for every pose number, so `read(write(x)) == x` exactly.

use std::fmt::Write as _;
use std::fs::File;
use std::io::{self, BufRead, BufReader, BufWriter, Write};
use std::path::Path;

use maploc_geom::{MonoTime, Pose, StampedPose};
use nalgebra::{Isometry3, Quaternion, Translation3, UnitQuaternion};

/// Largest accepted `| |q| - 1 |` before a quaternion is rejected instead of normalized.
pub const QUATERNION_NORM_TOLERANCE: f64 = 1e-3;
/// Quaternions this close to unit norm are kept as read rather than renormalized.
const UNIT_KEEP_TOLERANCE: f64 = 1e-12;

/// What is wrong with one line of a TUM file.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum TumLineError {
    #[error(
        "expected 8 columns `timestamp tx ty tz qx qy qz qw` separated by spaces, found {found}"
    )]
    ColumnCount { found: usize },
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
    #[error(
        "quaternion (qx qy qz qw) has norm {norm}, not 1 within {QUATERNION_NORM_TOLERANCE}: \
         is the column order `qx qy qz qw` (scalar last)?"
    )]
    NonUnitQuaternion { norm: f64 },
    #[error(
        "timestamp {this_s:.9} s does not increase after {previous_s:.9} s on the line before: \
         sort the file and drop duplicate stamps"
    )]
    NonIncreasingTime { previous_s: f64, this_s: f64 },
    #[error("line is not valid UTF-8 text")]
    NotUtf8,
}

/// A TUM file could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum TumError {
    #[error("{name}: {source}")]
    Io {
        name: String,
        #[source]
        source: io::Error,
    },
    #[error("{name}:{line}: {kind}")]
    Line {
        name: String,
        /// 1-based line number.
        line: usize,
        kind: TumLineError,
    },
    #[error("{name}: pose {index} (0-based) cannot be written: {what}")]
    Unwritable {
        name: String,
        index: usize,
        what: String,
    },
}

/// Reads a TUM trajectory file.
pub fn read_tum(path: impl AsRef<Path>) -> Result<Vec<StampedPose>, TumError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let file = File::open(path).map_err(|source| TumError::Io {
        name: name.clone(),
        source,
    })?;
    read_tum_from(BufReader::new(file), &name)
}

/// Reads TUM lines from any reader; `name` is used in error messages (a path, or e.g. `<stdin>`).
pub fn read_tum_from(mut reader: impl BufRead, name: &str) -> Result<Vec<StampedPose>, TumError> {
    let mut poses: Vec<StampedPose> = Vec::new();
    let mut raw = Vec::new();
    let mut line_no = 0usize;
    loop {
        raw.clear();
        let n = reader
            .read_until(b'\n', &mut raw)
            .map_err(|source| TumError::Io {
                name: name.to_owned(),
                source,
            })?;
        if n == 0 {
            break;
        }
        line_no += 1;
        let line_err = |kind| TumError::Line {
            name: name.to_owned(),
            line: line_no,
            kind,
        };
        let text = std::str::from_utf8(&raw).map_err(|_| line_err(TumLineError::NotUtf8))?;
        let text = text.trim();
        if text.is_empty() || text.starts_with('#') {
            continue;
        }
        let pose = parse_line(text).map_err(line_err)?;
        if let Some(prev) = poses.last() {
            if pose.t <= prev.t {
                return Err(line_err(TumLineError::NonIncreasingTime {
                    previous_s: prev.t.as_secs_f64(),
                    this_s: pose.t.as_secs_f64(),
                }));
            }
        }
        poses.push(pose);
    }
    Ok(poses)
}

const COLUMN_NAMES: [&str; 8] = ["timestamp", "tx", "ty", "tz", "qx", "qy", "qz", "qw"];

fn parse_line(text: &str) -> Result<StampedPose, TumLineError> {
    let mut fields = [""; 8];
    let mut found = 0usize;
    for (i, f) in text.split_ascii_whitespace().enumerate() {
        if i < 8 {
            fields[i] = f;
        }
        found = i + 1;
    }
    if found != 8 {
        return Err(TumLineError::ColumnCount { found });
    }
    let t = parse_seconds(fields[0]).ok_or_else(|| TumLineError::NotANumber {
        column: 1,
        what: COLUMN_NAMES[0],
        text: fields[0].to_owned(),
    })?;
    let mut v = [0.0f64; 7];
    for (k, slot) in v.iter_mut().enumerate() {
        let col = k + 1;
        let f = fields[col];
        let x: f64 = f.parse().map_err(|_| TumLineError::NotANumber {
            column: col + 1,
            what: COLUMN_NAMES[col],
            text: f.to_owned(),
        })?;
        if !x.is_finite() {
            return Err(TumLineError::NotFinite {
                column: col + 1,
                what: COLUMN_NAMES[col],
                text: f.to_owned(),
            });
        }
        *slot = x;
    }
    let q = Quaternion::new(v[6], v[3], v[4], v[5]);
    let norm = q.norm();
    if (norm - 1.0).abs() > QUATERNION_NORM_TOLERANCE {
        return Err(TumLineError::NonUnitQuaternion { norm });
    }
    // Unit up to the last few digits a writer produces: keep the numbers as written, so our own
    // files read back bit for bit (an error of 1e-12 is far below any pose we measure).
    let rotation = if (norm - 1.0).abs() <= UNIT_KEEP_TOLERANCE {
        UnitQuaternion::new_unchecked(q)
    } else {
        UnitQuaternion::from_quaternion(q)
    };
    let pose: Pose = Isometry3::from_parts(Translation3::new(v[0], v[1], v[2]), rotation);
    Ok(StampedPose { t, pose })
}

/// Parses decimal seconds exactly to nanoseconds (rounding half away from zero beyond the 9th
/// decimal). Exponent forms (`1.3e9`) go through `f64`, which keeps microseconds for any stamp
/// below ~285 years. `None` when the text is not a finite number in range.
fn parse_seconds(s: &str) -> Option<MonoTime> {
    if s.contains(['e', 'E']) {
        let x: f64 = s.parse().ok()?;
        let ns = x * 1e9;
        if !ns.is_finite() || ns.abs() >= i64::MAX as f64 {
            return None;
        }
        return Some(MonoTime::from_secs_f64(x));
    }
    let (negative, body) = match s.as_bytes().first()? {
        b'-' => (true, &s[1..]),
        b'+' => (false, &s[1..]),
        _ => (false, s),
    };
    let (int_part, frac_part) = match body.split_once('.') {
        Some((i, f)) => (i, f),
        None => (body, ""),
    };
    if int_part.is_empty() && frac_part.is_empty() {
        return None;
    }
    let all_digits = |p: &str| p.bytes().all(|b| b.is_ascii_digit());
    if !all_digits(int_part) || !all_digits(frac_part) {
        return None;
    }
    let mut ns: i64 = 0;
    for b in int_part.bytes() {
        ns = ns.checked_mul(10)?.checked_add(i64::from(b - b'0'))?;
    }
    ns = ns.checked_mul(1_000_000_000)?;
    let frac = frac_part.as_bytes();
    let mut scale = 100_000_000i64;
    for &b in frac.iter().take(9) {
        ns = ns.checked_add(i64::from(b - b'0') * scale)?;
        scale /= 10;
    }
    if frac.len() > 9 && frac[9] >= b'5' {
        ns = ns.checked_add(1)?;
    }
    Some(MonoTime(if negative { -ns } else { ns }))
}

/// Writes a TUM trajectory file (buffered, flushed and synced to disk before returning).
pub fn write_tum(path: impl AsRef<Path>, poses: &[StampedPose]) -> Result<(), TumError> {
    let path = path.as_ref();
    let name = path.display().to_string();
    let io_err = |source| TumError::Io {
        name: name.clone(),
        source,
    };
    let file = File::create(path).map_err(io_err)?;
    let mut w = BufWriter::new(file);
    write_tum_to(&mut w, &name, poses)?;
    let file = w.into_inner().map_err(|e| io_err(e.into_error()))?;
    file.sync_all().map_err(io_err)
}

/// Writes TUM lines to any writer; `name` is used in error messages. Refuses (before writing
/// anything) poses the reader would reject: non-increasing stamps or non-finite numbers.
pub fn write_tum_to(
    mut writer: impl Write,
    name: &str,
    poses: &[StampedPose],
) -> Result<(), TumError> {
    let unwritable = |index, what: String| TumError::Unwritable {
        name: name.to_owned(),
        index,
        what,
    };
    for (i, p) in poses.iter().enumerate() {
        if i > 0 && p.t <= poses[i - 1].t {
            return Err(unwritable(
                i,
                format!(
                    "timestamp {} ns does not increase after {} ns",
                    p.t.nanos(),
                    poses[i - 1].t.nanos()
                ),
            ));
        }
        if !pose_numbers(&p.pose).iter().all(|x| x.is_finite()) {
            return Err(unwritable(i, "the pose has a non-finite number".into()));
        }
    }
    let io_err = |source| TumError::Io {
        name: name.to_owned(),
        source,
    };
    let mut line = String::with_capacity(160);
    for p in poses {
        line.clear();
        push_seconds(&mut line, p.t);
        for x in pose_numbers(&p.pose) {
            line.push(' ');
            push_number(&mut line, x);
        }
        line.push('\n');
        writer.write_all(line.as_bytes()).map_err(io_err)?;
    }
    writer.flush().map_err(io_err)
}

fn pose_numbers(p: &Pose) -> [f64; 7] {
    let t = p.translation.vector;
    let q = p.rotation.quaternion();
    [t.x, t.y, t.z, q.i, q.j, q.k, q.w]
}

/// Seconds with exactly 9 decimals from the integer nanoseconds (no rounding).
fn push_seconds(out: &mut String, t: MonoTime) {
    let ns = t.nanos();
    let sign = if ns < 0 { "-" } else { "" };
    let abs = ns.unsigned_abs();
    // Writing to a String cannot fail.
    let _ = write!(
        out,
        "{sign}{}.{:09}",
        abs / 1_000_000_000,
        abs % 1_000_000_000
    );
}

/// The shortest text that parses back to the same `f64`; plain decimals in the usual range,
/// exponent form for tiny or huge magnitudes so a line never grows to hundreds of digits.
fn push_number(out: &mut String, x: f64) {
    let a = x.abs();
    let _ = if x == 0.0 {
        write!(out, "0")
    } else if (1e-5..1e15).contains(&a) {
        write!(out, "{x}")
    } else {
        write!(out, "{x:e}")
    };
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Vector3;
    use proptest::prelude::*;

    fn read_str(s: &str) -> Result<Vec<StampedPose>, TumError> {
        read_tum_from(s.as_bytes(), "traj.txt")
    }

    fn line_error(s: &str) -> (usize, TumLineError, String) {
        match read_str(s) {
            Err(e @ TumError::Line { .. }) => {
                let msg = e.to_string();
                match e {
                    TumError::Line { line, kind, .. } => (line, kind, msg),
                    _ => unreachable!("matched above"),
                }
            }
            other => panic!("expected a line error, got {other:?}"),
        }
    }

    #[test]
    fn reads_comments_blank_lines_and_tabs() {
        let text = "# timestamp tx ty tz qx qy qz qw\n\n\
                    1.5 1 2 3 0 0 0 1\r\n\
                    \t2.000001\t-1\t0.5\t0\t0\t0\t0.7071067811865476\t0.7071067811865476\n";
        let poses = read_str(text).unwrap();
        assert_eq!(poses.len(), 2);
        assert_eq!(poses[0].t, MonoTime(1_500_000_000));
        assert_eq!(poses[1].t, MonoTime(2_000_001_000));
        assert_eq!(
            poses[0].pose.translation.vector,
            Vector3::new(1.0, 2.0, 3.0)
        );
        let yaw = poses[1].pose.rotation.euler_angles().2;
        assert!((yaw - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn timestamps_parse_exactly_to_the_nanosecond() {
        assert_eq!(
            parse_seconds("1305031102.175304"),
            Some(MonoTime(1_305_031_102_175_304_000))
        );
        assert_eq!(parse_seconds("0.0000000015"), Some(MonoTime(2)));
        assert_eq!(parse_seconds("0.0000000014"), Some(MonoTime(1)));
        assert_eq!(parse_seconds("-1.25"), Some(MonoTime(-1_250_000_000)));
        assert_eq!(parse_seconds(".5"), Some(MonoTime(500_000_000)));
        assert_eq!(parse_seconds("3"), Some(MonoTime(3_000_000_000)));
        assert_eq!(parse_seconds("1.5e3"), Some(MonoTime(1_500_000_000_000)));
        assert_eq!(parse_seconds("."), None);
        assert_eq!(parse_seconds("1.2.3"), None);
        assert_eq!(parse_seconds("abc"), None);
        assert_eq!(parse_seconds("99999999999999999999"), None);
        assert_eq!(parse_seconds("1e300"), None);
    }

    #[test]
    fn slightly_off_quaternion_is_normalized() {
        // 4 decimals, as the TUM RGB-D ground truth files have them.
        let poses = read_str("0 0 0 0 0.7071 0 0 0.7071\n").unwrap();
        assert!((poses[0].pose.rotation.quaternion().norm() - 1.0).abs() < 1e-15);
        assert!((poses[0].pose.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    }

    #[test]
    fn wrong_column_count_names_file_and_line() {
        let (line, kind, msg) = line_error("# header\n1 0 0 0 0 0 0 1\n2 0 0 0 0 0 1\n");
        assert_eq!(line, 3);
        assert_eq!(kind, TumLineError::ColumnCount { found: 7 });
        assert!(msg.starts_with("traj.txt:3: expected 8 columns"), "{msg}");
        let (line, kind, _) = line_error("1 0 0 0 0 0 0 1 9\n");
        assert_eq!((line, kind), (1, TumLineError::ColumnCount { found: 9 }));
        // Commas are not separators in TUM files.
        let (_, kind, _) = line_error("1,0,0,0,0,0,0,1\n");
        assert_eq!(kind, TumLineError::ColumnCount { found: 1 });
    }

    #[test]
    fn non_numeric_names_file_line_and_column() {
        let (line, kind, msg) = line_error("1 0 0 0 0 0 0 1\n\n2 0 zero 0 0 0 0 1\n");
        assert_eq!(line, 3);
        assert_eq!(
            kind,
            TumLineError::NotANumber {
                column: 3,
                what: "ty",
                text: "zero".into()
            }
        );
        assert!(
            msg.starts_with("traj.txt:3: column 3 (ty) is not a number: `zero`"),
            "{msg}"
        );
        let (line, kind, msg) = line_error("1s 0 0 0 0 0 0 1\n");
        assert_eq!(line, 1);
        assert!(matches!(kind, TumLineError::NotANumber { column: 1, .. }));
        assert!(msg.contains("(timestamp)"), "{msg}");
    }

    #[test]
    fn non_finite_names_file_and_line() {
        let (line, kind, msg) = line_error("1 0 0 nan 0 0 0 1\n");
        assert_eq!(line, 1);
        assert!(matches!(kind, TumLineError::NotFinite { column: 4, .. }));
        assert!(
            msg.starts_with("traj.txt:1: column 4 (tz) is not finite"),
            "{msg}"
        );
    }

    #[test]
    fn non_unit_quaternion_names_file_and_line() {
        let (line, kind, msg) = line_error("1 0 0 0 0 0 0 1\n2 0 0 0 0 0 0 2\n");
        assert_eq!(line, 2);
        assert_eq!(kind, TumLineError::NonUnitQuaternion { norm: 2.0 });
        assert!(msg.starts_with("traj.txt:2: quaternion"), "{msg}");
        assert!(msg.contains("scalar last"), "{msg}");
    }

    #[test]
    fn non_increasing_time_names_file_and_line() {
        let (line, kind, msg) = line_error("1 0 0 0 0 0 0 1\n1 0 0 0 0 0 0 1\n");
        assert_eq!(line, 2);
        assert_eq!(
            kind,
            TumLineError::NonIncreasingTime {
                previous_s: 1.0,
                this_s: 1.0
            }
        );
        assert!(
            msg.starts_with("traj.txt:2: timestamp 1.000000000 s"),
            "{msg}"
        );
        let (line, _, _) = line_error("2 0 0 0 0 0 0 1\n# c\n1.5 0 0 0 0 0 0 1\n");
        assert_eq!(line, 3);
    }

    #[test]
    fn invalid_utf8_names_file_and_line() {
        let bytes = b"1 0 0 0 0 0 0 1\n2 0 0 \xff 0 0 0 1\n";
        let err = read_tum_from(&bytes[..], "bin.txt").unwrap_err();
        assert_eq!(err.to_string(), "bin.txt:2: line is not valid UTF-8 text");
    }

    #[test]
    fn missing_file_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("absent.txt");
        let msg = read_tum(&path).unwrap_err().to_string();
        assert!(msg.contains("absent.txt"), "{msg}");
    }

    #[test]
    fn unwritable_path_names_the_path() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("no_such_dir").join("est.txt");
        let msg = write_tum(&path, &[]).unwrap_err().to_string();
        assert!(msg.contains("no_such_dir/est.txt"), "{msg}");
    }

    #[test]
    fn writer_refuses_what_the_reader_would_reject() {
        let p = |ns| StampedPose {
            t: MonoTime(ns),
            pose: Pose::identity(),
        };
        let mut out = Vec::new();
        let err = write_tum_to(&mut out, "est.txt", &[p(5), p(5)]).unwrap_err();
        assert_eq!(
            err.to_string(),
            "est.txt: pose 1 (0-based) cannot be written: timestamp 5 ns does not increase after 5 ns"
        );
        assert!(out.is_empty(), "nothing is written before the check");
        let mut bad = p(1);
        bad.pose.translation.vector.x = f64::INFINITY;
        let err = write_tum_to(&mut out, "est.txt", &[bad]).unwrap_err();
        assert!(err.to_string().contains("pose 0 (0-based)"), "{err}");
    }

    #[test]
    fn writes_the_documented_layout() {
        let poses = [StampedPose {
            t: MonoTime(1_000_001),
            pose: Isometry3::from_parts(
                Translation3::new(1.0, -2.5, 1e-7),
                UnitQuaternion::identity(),
            ),
        }];
        let mut out = Vec::new();
        write_tum_to(&mut out, "x", &poses).unwrap();
        assert_eq!(
            String::from_utf8(out).unwrap(),
            "0.001000001 1 -2.5 1e-7 0 0 0 1\n"
        );
        let mut out = Vec::new();
        write_tum_to(
            &mut out,
            "x",
            &[StampedPose {
                t: MonoTime(-1_500_000_000),
                ..poses[0]
            }],
        )
        .unwrap();
        assert!(String::from_utf8(out).unwrap().starts_with("-1.500000000 "));
    }

    #[test]
    fn file_round_trip_is_exact() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("gt.txt");
        let poses: Vec<StampedPose> = (0..50)
            .map(|k| {
                let a = k as f64 * 0.37;
                StampedPose {
                    t: MonoTime(k * 4_000_123 + 7),
                    pose: Isometry3::from_parts(
                        Translation3::new(a.sin() * 3.1, a.cos() / 7.0, 1e-9 * a),
                        UnitQuaternion::from_euler_angles(a, -0.5 * a, 2.0 * a),
                    ),
                }
            })
            .collect();
        write_tum(&path, &poses).unwrap();
        assert_eq!(read_tum(&path).unwrap(), poses);
    }

    proptest! {
        #[test]
        fn round_trip_is_exact(
            stamps in proptest::collection::btree_set(-10_000_000_000_000i64..10_000_000_000_000, 1..20),
            x in -1e4f64..1e4, y in -1e-6f64..1e-6, z in -1e20f64..1e20,
            r in -3.0f64..3.0, p in -1.5f64..1.5, w in -3.0f64..3.0,
        ) {
            let poses: Vec<StampedPose> = stamps
                .iter()
                .map(|&ns| StampedPose {
                    t: MonoTime(ns),
                    pose: Isometry3::from_parts(
                        Translation3::new(x, y, z),
                        UnitQuaternion::from_euler_angles(r, p, w),
                    ),
                })
                .collect();
            let mut out = Vec::new();
            write_tum_to(&mut out, "p", &poses).unwrap();
            let back = read_tum_from(&out[..], "p").unwrap();
            prop_assert_eq!(back, poses);
        }
    }
}
