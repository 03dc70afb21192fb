//! Reading a sequence directory: the index files are parsed eagerly, clouds on demand.

use std::path::{Path, PathBuf};

use maploc_geom::{CloudFrame, ImuRecord, MonoTime, PointCloud, Pose, Sequence, StampedPose};
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion};

use super::camera::DepthCamera;
use super::error::{LineError, SequenceError};
use super::{files, sequence_dir};
use crate::depth_png::{read_depth_png_into, DepthImage};
use crate::imu_text::parse_imu_line;
use crate::pcd::PcdReader;
use crate::tum::read_tum;

/// Most listed clouds at the end of `clouds_data.txt` that may be short and dropped (2 s at
/// 30 Hz; a recorder syncs its clouds at least each second).
const SHORT_TAIL_MAX: usize = 60;

/// How a frame is stored in `clouds/`.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum CloudFormat {
    /// `cloud_<k>.pcd`: the organized CAM cloud.
    Pcd,
    /// `cloud_<k>.png`: the raw depth image, projected with `depth_camera.txt`.
    Png,
}

impl CloudFormat {
    pub fn extension(self) -> &'static str {
        match self {
            CloudFormat::Pcd => "pcd",
            CloudFormat::Png => "png",
        }
    }
}

/// One line of `clouds_data.txt`.
#[derive(Clone, Debug, PartialEq)]
pub struct FrameEntry {
    /// `k` of `cloud_<k>.pcd`.
    pub index: u64,
    /// Capture time on the sequence clock.
    pub t: MonoTime,
    /// `clouds/cloud_<k>.pcd` or `clouds/cloud_<k>.png`.
    pub path: PathBuf,
    pub format: CloudFormat,
    /// 1-based line in `clouds_data.txt` (for error messages).
    pub line: usize,
}

/// A sequence with its index files read and its clouds left on disk ([`SequenceIndex::load_frame`]
/// reads one, reusing buffers), so a long recording need not fit in memory.
pub struct SequenceIndex {
    pub dir: PathBuf,
    pub frames: Vec<FrameEntry>,
    pub imu: Vec<ImuRecord>,
    /// `t_map_imu` at the start (`origin.txt`).
    pub origin: Pose,
    /// `imu_calibration.txt` (empty when the file is absent, with a warning).
    pub calibration: Vec<ImuRecord>,
    /// `groundtruth.txt` (TUM), empty when absent.
    pub ground_truth: Vec<StampedPose>,
    /// `depth_camera.txt`, present when the frames are depth images.
    pub camera: Option<DepthCamera>,
    /// Disagreements that did not stop the read (counts, missing optional files).
    pub warnings: Vec<String>,
    pcd: PcdReader,
    depth: DepthImage,
}

impl SequenceIndex {
    /// Opens `<map_dir>/sequence_<n>/`.
    pub fn open(map_dir: impl AsRef<Path>, n: u32) -> Result<Self, SequenceError> {
        Self::open_dir(sequence_dir(map_dir, n))
    }

    /// Opens a sequence directory given directly.
    pub fn open_dir(dir: impl Into<PathBuf>) -> Result<Self, SequenceError> {
        let dir = dir.into();
        let mut warnings = Vec::new();
        let params = dir.join(files::PARAMETERS);
        let (cld_count, imu_count) = if params.exists() {
            let counts = read_counts(&params, &["Cld_instances", "Imu_instances"])?;
            (Some(counts[0]), Some(counts[1]))
        } else {
            warnings.push(format!(
                "{}: missing (recording interrupted?): using every complete line",
                params.display()
            ));
            (None, None)
        };
        let clouds_path = dir.join(files::CLOUDS);
        let frames = read_clouds_index(&clouds_path, &dir, cld_count, &mut warnings)?;
        let camera_path = dir.join(files::DEPTH_CAMERA);
        let camera = match frames.iter().find(|f| f.format == CloudFormat::Png) {
            Some(_) if camera_path.exists() => Some(DepthCamera::read(&camera_path)?),
            Some(png) => {
                return Err(SequenceError::MissingCamera {
                    index: clouds_path,
                    line: png.line,
                    cloud: png.path.clone(),
                    camera_file: camera_path,
                })
            }
            None => None,
        };
        let imu_path = dir.join(files::IMUS);
        let imu = read_imu_lines(&imu_path, imu_count, &mut warnings)?;
        let origin = read_origin(dir.join(files::ORIGIN))?;

        let calibration = read_calibration_into(&dir, &mut warnings)?;
        let gt_path = dir.join(files::GROUND_TRUTH);
        let ground_truth = if gt_path.exists() {
            read_tum(&gt_path)?
        } else {
            Vec::new()
        };
        let mut index = SequenceIndex {
            dir,
            frames,
            imu,
            origin,
            calibration,
            ground_truth,
            camera,
            warnings,
            pcd: PcdReader::new(),
            depth: DepthImage::default(),
        };
        index.drop_short_tail()?;
        Ok(index)
    }

    /// Drops listed clouds at the very end whose file does not load (short: the recording was
    /// cut while it was written), with a warning each; at most [`SHORT_TAIL_MAX`] of them,
    /// beyond that the last one's error is returned (that is damage, not a cut).
    fn drop_short_tail(&mut self) -> Result<(), SequenceError> {
        let mut scratch = PointCloud::new();
        let mut dropped = 0;
        while let Some(last) = self.frames.len().checked_sub(1) {
            match self.load_frame(last, &mut scratch) {
                Ok(_) => return Ok(()),
                // A file that does not decode; a whole image of another size is no cut.
                Err(e @ (SequenceError::Cloud { .. } | SequenceError::DepthImage { .. }))
                    if dropped < SHORT_TAIL_MAX =>
                {
                    let f = self.frames.pop().expect("non-empty");
                    self.warnings.push(format!(
                        "{e}: the last listed cloud does not load (short: a recording cut \
                         while writing it): entry cloud_{} dropped",
                        f.index
                    ));
                    dropped += 1;
                }
                Err(e) => return Err(e),
            }
        }
        Ok(())
    }

    /// Reads frame `i` (0-based position in `frames`) into `cloud`, reusing its allocation.
    pub fn load_frame(
        &mut self,
        i: usize,
        cloud: &mut PointCloud,
    ) -> Result<MonoTime, SequenceError> {
        let entry = &self.frames[i];
        let index = || self.dir.join(files::CLOUDS);
        match (entry.format, &self.camera) {
            (CloudFormat::Pcd, _) => {
                self.pcd
                    .read_into(&entry.path, cloud)
                    .map_err(|source| SequenceError::Cloud {
                        index: index(),
                        line: entry.line,
                        cloud: entry.path.clone(),
                        source,
                    })?
            }
            (CloudFormat::Png, Some(camera)) => {
                read_depth_png_into(&entry.path, &mut self.depth).map_err(|source| {
                    SequenceError::DepthImage {
                        index: index(),
                        line: entry.line,
                        cloud: entry.path.clone(),
                        source,
                    }
                })?;
                if (self.depth.width, self.depth.height) != (camera.width, camera.height) {
                    return Err(SequenceError::DepthImageSize {
                        index: index(),
                        line: entry.line,
                        cloud: entry.path.clone(),
                        camera_file: self.dir.join(files::DEPTH_CAMERA),
                        found_w: self.depth.width,
                        found_h: self.depth.height,
                        camera_w: camera.width,
                        camera_h: camera.height,
                    });
                }
                camera.project_into(&mut self.depth, cloud);
            }
            (CloudFormat::Png, None) => {
                return Err(SequenceError::MissingCamera {
                    index: index(),
                    line: entry.line,
                    cloud: entry.path.clone(),
                    camera_file: self.dir.join(files::DEPTH_CAMERA),
                })
            }
        }
        Ok(entry.t)
    }

    /// Loads every cloud: the whole sequence in memory.
    pub fn load_all(mut self) -> Result<(Sequence, Vec<String>), SequenceError> {
        let mut frames = Vec::with_capacity(self.frames.len());
        for i in 0..self.frames.len() {
            let mut cloud = PointCloud::new();
            let t = self.load_frame(i, &mut cloud)?;
            frames.push(CloudFrame { t, cloud });
        }
        let seq = Sequence {
            frames,
            imu: self.imu,
            origin: self.origin,
            calibration: self.calibration,
            ground_truth: self.ground_truth,
        };
        Ok((seq, self.warnings))
    }
}

/// Reads `<map_dir>/sequence_<n>/` entirely into memory (warnings dropped: see
/// [`read_sequence_with_warnings`]).
pub fn read_sequence(map_dir: impl AsRef<Path>, n: u32) -> Result<Sequence, SequenceError> {
    Ok(read_sequence_with_warnings(map_dir, n)?.0)
}

/// Reads `<map_dir>/sequence_<n>/` entirely into memory, with the warnings a caller should show.
pub fn read_sequence_with_warnings(
    map_dir: impl AsRef<Path>,
    n: u32,
) -> Result<(Sequence, Vec<String>), SequenceError> {
    SequenceIndex::open(map_dir, n)?.load_all()
}

/// Reads a sequence directory's rest recording (`imu_calibration.txt`, honouring
/// `imu_calibration_params.txt`), with warnings; empty with a warning when it is absent.
pub fn read_calibration(
    seq_dir: impl AsRef<Path>,
) -> Result<(Vec<ImuRecord>, Vec<String>), SequenceError> {
    let mut warnings = Vec::new();
    let records = read_calibration_into(seq_dir.as_ref(), &mut warnings)?;
    Ok((records, warnings))
}

fn read_calibration_into(
    dir: &Path,
    warnings: &mut Vec<String>,
) -> Result<Vec<ImuRecord>, SequenceError> {
    let cal_path = dir.join(files::CALIBRATION);
    if !cal_path.exists() {
        warnings.push(format!(
            "{}: missing: no rest recording (calibration will need another source)",
            cal_path.display()
        ));
        return Ok(Vec::new());
    }
    let cal_params = dir.join(files::CALIBRATION_PARAMS);
    let count = if cal_params.exists() {
        Some(read_counts(&cal_params, &["Imu_instances"])?[0])
    } else {
        warnings.push(format!(
            "{}: missing: using every complete line of {}",
            cal_params.display(),
            files::CALIBRATION
        ));
        None
    };
    read_imu_lines(&cal_path, count, warnings)
}

/// Reads a standalone thesis IMU file (`imus_data.txt` or `imu_calibration.txt` format): every
/// line, strictly (no count file is consulted).
pub fn read_imu_file(path: impl AsRef<Path>) -> Result<Vec<ImuRecord>, SequenceError> {
    let mut warnings = Vec::new();
    read_imu_lines(path.as_ref(), Some(usize::MAX), &mut warnings)
}

/// Reads a standalone thesis IMU file as a recording left it: an unterminated last line (the
/// thesis recorder's possibly torn final entry) is dropped with a warning; every other line
/// must parse.
pub fn read_imu_file_with_warnings(
    path: impl AsRef<Path>,
) -> Result<(Vec<ImuRecord>, Vec<String>), SequenceError> {
    let mut warnings = Vec::new();
    let records = read_imu_lines(path.as_ref(), None, &mut warnings)?;
    Ok((records, warnings))
}

/// The lines of a text file with their 1-based numbers, blank lines skipped. An unterminated
/// last line is flagged (`false`) so a caller can drop a half-written entry. NUL bytes at the
/// very end are cut off first: a file system that extended the file before a power cut wrote
/// its data leaves them, and they hold no entry.
pub(super) fn read_lines(path: &Path) -> Result<Vec<(usize, String, bool)>, SequenceError> {
    let bytes = std::fs::read(path).map_err(SequenceError::io(path))?;
    let end = bytes.iter().rposition(|&b| b != 0).map_or(0, |i| i + 1);
    let mut out = Vec::new();
    let mut rest: &[u8] = &bytes[..end];
    let mut line_no = 0;
    while !rest.is_empty() {
        line_no += 1;
        let (line, terminated, next) = match rest.iter().position(|&b| b == b'\n') {
            Some(i) => (&rest[..i], true, &rest[i + 1..]),
            None => (rest, false, &rest[rest.len()..]),
        };
        rest = next;
        let text = std::str::from_utf8(line)
            .map_err(|_| SequenceError::line(path, line_no, LineError::NotUtf8))?;
        let text = text.trim();
        if !text.is_empty() {
            out.push((line_no, text.to_owned(), terminated));
        }
    }
    Ok(out)
}

/// Applies a parameters count to the lines of a stream, warning when they disagree.
/// An unterminated last line is a torn entry (the recording was cut while writing it): it is
/// dropped, with a warning naming file and line unless the count already leaves it out (the
/// thesis recorder's uncounted last entry). `count == None` (no parameters file): every whole
/// line; `Some(usize::MAX)`: every line, strictly.
fn take_counted(
    path: &Path,
    mut lines: Vec<(usize, String, bool)>,
    count: Option<usize>,
    what: &str,
    warnings: &mut Vec<String>,
) -> Vec<(usize, String, bool)> {
    if count != Some(usize::MAX) && lines.last().is_some_and(|l| !l.2) {
        let (line, _, _) = lines.pop().expect("non-empty");
        if count.is_none_or(|n| lines.len() < n) {
            warnings.push(format!(
                "{}:{line}: unterminated last line dropped (a torn, half-written entry)",
                path.display()
            ));
        }
    }
    if let Some(n) = count.filter(|&n| n != usize::MAX) {
        let found = lines.len();
        // The thesis recorder writes one more entry than it counts (its last may be torn);
        // ours rewrites parameters.txt each second, so a cut recording has up to a second of
        // whole lines more than counted.
        if found < n {
            warnings.push(format!(
                "{}: parameters.txt counts {n} {what} but the file has {found}: using {found}",
                path.display()
            ));
        } else if found > n + 1 {
            warnings.push(format!(
                "{}: has {found} {what}, more than the {n} (+1 unrecorded last entry) \
                 parameters.txt counts (a recording cut before its last count): using the \
                 first {n}",
                path.display()
            ));
        }
        lines.truncate(n);
    }
    lines
}

fn read_imu_lines(
    path: &Path,
    count: Option<usize>,
    warnings: &mut Vec<String>,
) -> Result<Vec<ImuRecord>, SequenceError> {
    let lines = take_counted(path, read_lines(path)?, count, "IMU lines", warnings);
    let mut out = Vec::with_capacity(lines.len());
    let mut previous: Option<(u64, MonoTime)> = None;
    for (line_no, text, _) in lines {
        let (k, rec) = parse_imu_line(&text).map_err(|e| SequenceError::line(path, line_no, e))?;
        if let Some((pk, pt)) = previous {
            if k <= pk {
                let kind = LineError::IndexNotIncreasing {
                    previous: pk,
                    this: k,
                };
                return Err(SequenceError::line(path, line_no, kind));
            }
            if rec.sample.t < pt {
                let kind = LineError::TimeBackwards {
                    previous_ms: pt.as_millis_f64(),
                    this_ms: rec.sample.t.as_millis_f64(),
                };
                return Err(SequenceError::line(path, line_no, kind));
            }
        }
        previous = Some((k, rec.sample.t));
        out.push(rec);
    }
    Ok(out)
}

/// Parses `cloud_<k>.pcd <t_ms>`, also without the space (the thesis recorder's defect).
pub fn parse_cloud_line(text: &str) -> Result<(u64, MonoTime), LineError> {
    parse_cloud_entry(text).map(|(k, _, t)| (k, t))
}

/// Parses `cloud_<k>.pcd <t_ms>` or `cloud_<k>.png <t_ms>` (the space optional, as the thesis
/// recorder left it out).
pub fn parse_cloud_entry(text: &str) -> Result<(u64, CloudFormat, MonoTime), LineError> {
    let bad = || LineError::CloudLine {
        text: text.to_owned(),
    };
    let rest = text.strip_prefix("cloud_").ok_or_else(bad)?;
    let digits = rest.bytes().take_while(u8::is_ascii_digit).count();
    let k: u64 = rest[..digits].parse().map_err(|_| bad())?;
    let rest = &rest[digits..];
    let (format, time) = [CloudFormat::Pcd, CloudFormat::Png]
        .into_iter()
        .find_map(|f| {
            rest.strip_prefix('.')
                .and_then(|r| r.strip_prefix(f.extension()))
                .map(|t| (f, t.trim()))
        })
        .ok_or_else(bad)?;
    if time.is_empty() || time.split_ascii_whitespace().count() != 1 {
        return Err(bad());
    }
    let ms: f64 = time.parse().map_err(|_| LineError::CloudTime {
        text: time.to_owned(),
    })?;
    if !ms.is_finite() {
        return Err(LineError::CloudTime {
            text: time.to_owned(),
        });
    }
    Ok((k, format, MonoTime::from_millis_f64(ms)))
}

fn read_clouds_index(
    path: &Path,
    dir: &Path,
    count: Option<usize>,
    warnings: &mut Vec<String>,
) -> Result<Vec<FrameEntry>, SequenceError> {
    let lines = take_counted(path, read_lines(path)?, count, "cloud lines", warnings);
    let mut out: Vec<FrameEntry> = Vec::with_capacity(lines.len());
    for (line_no, text, _) in lines {
        let (k, format, t) =
            parse_cloud_entry(&text).map_err(|e| SequenceError::line(path, line_no, e))?;
        if let Some(p) = out.last() {
            if k <= p.index {
                let kind = LineError::IndexNotIncreasing {
                    previous: p.index,
                    this: k,
                };
                return Err(SequenceError::line(path, line_no, kind));
            }
            if t < p.t {
                let kind = LineError::TimeBackwards {
                    previous_ms: p.t.as_millis_f64(),
                    this_ms: t.as_millis_f64(),
                };
                return Err(SequenceError::line(path, line_no, kind));
            }
        }
        let cloud = dir
            .join(files::CLOUDS_DIR)
            .join(format!("cloud_{k}.{}", format.extension()));
        out.push(FrameEntry {
            index: k,
            t,
            path: cloud,
            format,
            line: line_no,
        });
    }
    // Listed clouds missing at the very end: the recording was cut before their files
    // reached the disk. Missing anywhere else is an error.
    while let Some(last) = out.last().filter(|f| !f.path.is_file()) {
        warnings.push(format!(
            "{}:{}: cloud file {} does not exist: a recording cut at its end, entry dropped",
            path.display(),
            last.line,
            last.path.display()
        ));
        out.pop();
    }
    if let Some(missing) = out.iter().find(|f| !f.path.is_file()) {
        return Err(SequenceError::MissingCloud {
            index: path.to_owned(),
            line: missing.line,
            cloud: missing.path.clone(),
        });
    }
    Ok(out)
}

/// Reads `Key: <count>` lines in the given order (`parameters.txt`, `imu_calibration_params.txt`).
fn read_counts(path: &Path, keys: &[&'static str]) -> Result<Vec<usize>, SequenceError> {
    let lines = read_lines(path)?;
    let mut out = Vec::with_capacity(keys.len());
    for (i, key) in keys.iter().enumerate() {
        let Some((line_no, text, _)) = lines.get(i) else {
            let line = lines.last().map_or(1, |l| l.0 + 1);
            let kind = LineError::Parameter {
                expected: key,
                text: String::new(),
            };
            return Err(SequenceError::line(path, line, kind));
        };
        let value = text
            .strip_prefix(key)
            .and_then(|r| r.trim_start().strip_prefix(':'))
            .and_then(|v| v.trim().parse::<usize>().ok());
        match value {
            Some(v) => out.push(v),
            None => {
                let kind = LineError::Parameter {
                    expected: key,
                    text: text.clone(),
                };
                return Err(SequenceError::line(path, *line_no, kind));
            }
        }
    }
    Ok(out)
}

/// Reads `origin.txt`: 12 numbers (3x4 `[R | t]` row by row) or 16 (4x4, last row 0 0 0 1),
/// separated by any whitespace, over any number of lines. The rotation must be orthonormal
/// within 1e-3 (rounded files) and is then projected onto SO(3).
pub fn read_origin(path: impl AsRef<Path>) -> Result<Pose, SequenceError> {
    let path = path.as_ref();
    let lines = read_lines(path)?;
    let mut numbers = Vec::with_capacity(16);
    for (line_no, text, _) in &lines {
        for tok in text.split_ascii_whitespace() {
            let v: f64 = tok
                .parse()
                .ok()
                .filter(|v: &f64| v.is_finite())
                .ok_or_else(|| {
                    SequenceError::line(
                        path,
                        *line_no,
                        LineError::OriginNumber { text: tok.into() },
                    )
                })?;
            numbers.push(v);
        }
    }
    let last_line = lines.last().map_or(1, |l| l.0);
    if numbers.len() != 12 && numbers.len() != 16 {
        let kind = LineError::OriginCount {
            found: numbers.len(),
        };
        return Err(SequenceError::line(path, last_line, kind));
    }
    if numbers.len() == 16 {
        let row = [numbers[12], numbers[13], numbers[14], numbers[15]];
        let ok = row
            .iter()
            .zip([0.0, 0.0, 0.0, 1.0])
            .all(|(a, b)| (a - b).abs() <= 1e-9);
        if !ok {
            return Err(SequenceError::line(
                path,
                last_line,
                LineError::OriginBottomRow { row },
            ));
        }
    }
    let m: [f64; 12] = numbers[..12].try_into().expect("12 numbers");
    let r = Matrix3::new(m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]);
    let orthogonality_error = (r.transpose() * r - Matrix3::identity()).norm();
    let det = r.determinant();
    if orthogonality_error > 1e-3 || det <= 0.0 {
        let kind = LineError::OriginNotRotation {
            orthogonality_error,
            det,
        };
        return Err(SequenceError::line(path, last_line, kind));
    }
    // Nearest rotation, iterated from the direct conversion so an exact rotation stays exact
    // to rounding (geom's `from_rows_3x4` starts from identity and stops at 1e-12).
    let guess = Rotation3::from(UnitQuaternion::from_rotation_matrix(
        &Rotation3::from_matrix_unchecked(r),
    ));
    let rot = Rotation3::from_matrix_eps(&r, f64::EPSILON, 100, guess);
    Ok(Isometry3::from_parts(
        Translation3::new(m[3], m[7], m[11]),
        UnitQuaternion::from_rotation_matrix(&rot),
    ))
}
