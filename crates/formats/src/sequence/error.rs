//! [`SequenceError`]: what can be wrong with a sequence directory, with the file and line.

use std::io;
use std::path::PathBuf;

use crate::depth_png::DepthPngError;
use crate::imu_text::ImuLineError;
use crate::pcd::PcdError;
use crate::tum::TumError;

/// What is wrong with one line of a sequence file (the error adds file and line).
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum LineError {
    #[error(transparent)]
    Imu(#[from] ImuLineError),
    #[error(
        "expected `cloud_<k>.pcd <t_ms>` or `cloud_<k>.png <t_ms>` (the thesis recorder's \
         `cloud_<k>.pcd<t_ms>` too), found `{text}`"
    )]
    CloudLine { text: String },
    #[error("time `{text}` is not a finite number of milliseconds")]
    CloudTime { text: String },
    #[error("time {this_ms} ms goes backwards after {previous_ms} ms on an earlier line")]
    TimeBackwards { previous_ms: f64, this_ms: f64 },
    #[error("index {this} does not increase after {previous} on an earlier line")]
    IndexNotIncreasing { previous: u64, this: u64 },
    #[error("expected `{expected}: <count>` with a non-negative integer count, found `{text}`")]
    Parameter {
        expected: &'static str,
        text: String,
    },
    #[error("`{text}` is not a number")]
    OriginNumber { text: String },
    #[error(
        "origin has {found} numbers: expected 12 (3x4 [R | t] row by row: \
         r00 r01 r02 x r10 r11 r12 y r20 r21 r22 z) or 16 (4x4 with last row 0 0 0 1)"
    )]
    OriginCount { found: usize },
    #[error("origin is a 4x4 matrix whose last row is {row:?}, not [0, 0, 0, 1]")]
    OriginBottomRow { row: [f64; 4] },
    #[error(
        "origin's 3x3 part is not a rotation (|R^T R - I| = {orthogonality_error:.2e}, \
         det = {det:.6}): check the row order r00 r01 r02 x ..."
    )]
    OriginNotRotation { orthogonality_error: f64, det: f64 },
    #[error("line is not valid UTF-8 text")]
    NotUtf8,
    #[error("expected `key: value`, found `{text}`")]
    CameraLine { text: String },
    #[error(
        "unknown key `{key}`: the keys are width, height, fx, fy, cx, cy, depth_unit_m, \
         depth_min_m, depth_max_m"
    )]
    CameraKey { key: String },
    #[error("`{key}` is given twice")]
    CameraDuplicate { key: &'static str },
    #[error("`{key}: {text}`: the value is not a number")]
    CameraValue { key: &'static str, text: String },
    #[error("`{key}` is missing (width, height, fx, fy, cx and cy are required)")]
    CameraMissing { key: &'static str },
    #[error("`{key}: {value}`: must be {want}")]
    CameraRange {
        key: &'static str,
        value: f64,
        want: &'static str,
    },
}

/// A sequence could not be read or written.
#[derive(Debug, thiserror::Error)]
pub enum SequenceError {
    #[error("{}: {source}", path.display())]
    Io {
        path: PathBuf,
        #[source]
        source: io::Error,
    },
    #[error("{}:{line}: {kind}", path.display())]
    Line {
        path: PathBuf,
        /// 1-based line number.
        line: usize,
        kind: LineError,
    },
    #[error("{}:{line}: cloud file {}: {source}", index.display(), cloud.display())]
    Cloud {
        /// `clouds_data.txt`.
        index: PathBuf,
        line: usize,
        cloud: PathBuf,
        #[source]
        source: PcdError,
    },
    #[error("{}:{line}: depth image {}: {source}", index.display(), cloud.display())]
    DepthImage {
        index: PathBuf,
        line: usize,
        cloud: PathBuf,
        #[source]
        source: DepthPngError,
    },
    #[error(
        "{}:{line}: depth image {} is {found_w}x{found_h} but {} says {camera_w}x{camera_h}",
        index.display(), cloud.display(), camera_file.display()
    )]
    DepthImageSize {
        index: PathBuf,
        line: usize,
        cloud: PathBuf,
        camera_file: PathBuf,
        found_w: u32,
        found_h: u32,
        camera_w: u32,
        camera_h: u32,
    },
    #[error(
        "{}:{line}: cloud {} is a depth image but {} is missing: it gives the intrinsics and \
         depth unit (see maploc_formats::sequence::camera)",
        index.display(), cloud.display(), camera_file.display()
    )]
    MissingCamera {
        index: PathBuf,
        line: usize,
        cloud: PathBuf,
        camera_file: PathBuf,
    },
    #[error("{}:{line}: cloud file {} does not exist", index.display(), cloud.display())]
    MissingCloud {
        index: PathBuf,
        line: usize,
        cloud: PathBuf,
    },
    #[error(transparent)]
    Tum(#[from] TumError),
    #[error("{}: {what}", path.display())]
    Unwritable { path: PathBuf, what: String },
}

impl SequenceError {
    pub(crate) fn io(path: impl Into<PathBuf>) -> impl FnOnce(io::Error) -> SequenceError {
        let path = path.into();
        move |source| SequenceError::Io { path, source }
    }

    pub(crate) fn line(path: impl Into<PathBuf>, line: usize, kind: impl Into<LineError>) -> Self {
        SequenceError::Line {
            path: path.into(),
            line,
            kind: kind.into(),
        }
    }
}
