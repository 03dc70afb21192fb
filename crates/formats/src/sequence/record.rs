//! [`SequenceRecorder`]: a sequence written live, over a [`Storage`], so that a crash or a
//! power cut at any moment leaves a folder the reader takes:
//!
//! - every small file (`origin.txt`, the rest recording, `depth_camera.txt`,
//!   `parameters.txt`) is written whole to a temporary name, synced, renamed and its folder
//!   synced: it is there complete or not at all;
//! - frames and IMU lines are appended in memory and reach the disk in [`SequenceRecorder::sync`]
//!   (the caller's batch, e.g. each 0.5 s): first the cloud files written since the last batch
//!   are synced, then `clouds/`, then the index lines are appended and synced. A listed cloud is
//!   therefore always on the disk, and an index file only ever ends in a whole line or in the
//!   torn tail of one write, which the reader drops;
//! - [`SequenceRecorder::write_parameters`] (the caller's clock, e.g. each second) counts the
//!   lines synced so far, so it lags the files by less than the time between two calls.
//!
//! Times are milliseconds after the zero given at [`SequenceRecorder::start`] (µs decimals);
//! entries are expected in time order per stream.

use std::io::Write;
use std::path::{Path, PathBuf};
use std::sync::Arc;

use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_geom::{DepthFrame, ImuRecord, MonoTime, PointCloud, Pose};

use super::camera::DepthCamera;
use super::error::SequenceError;
use super::read::CloudFormat;
use super::{files, sequence_dir};
use crate::depth_png::{write_depth_png_to, DepthImage};
use crate::imu_text::format_imu_line;
use crate::pcd::{Encoding, PcdWriter};
use crate::storage::{Storage, StorageFile};

/// Lines synced so far, as `parameters.txt` counts them.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct RecordedCounts {
    pub frames: usize,
    pub imu: usize,
}

/// An append-only index file: whole lines buffered, written and synced together.
struct IndexFile {
    path: PathBuf,
    file: Box<dyn StorageFile>,
    buf: String,
    lines: usize,
}

impl IndexFile {
    fn flush(&mut self) -> Result<usize, SequenceError> {
        if !self.buf.is_empty() {
            self.file
                .write_all(self.buf.as_bytes())
                .and_then(|()| self.file.sync())
                .map_err(SequenceError::io(&self.path))?;
            self.buf.clear();
        }
        Ok(std::mem::take(&mut self.lines))
    }
}

/// See the module docs.
pub struct SequenceRecorder {
    storage: Arc<dyn Storage>,
    dir: PathBuf,
    clouds_dir: PathBuf,
    format: CloudFormat,
    range: DepthRange,
    zero: Option<MonoTime>,
    clouds: IndexFile,
    imus: IndexFile,
    /// `phidget_trace.txt`, when the raw HID traffic is recorded too.
    trace: Option<IndexFile>,
    /// Cloud files written since the last sync, and their paths.
    unsynced: Vec<(PathBuf, Box<dyn StorageFile>)>,
    /// Frames and IMU lines appended (the next indices) and synced (the counts).
    frames: usize,
    imu: usize,
    synced: RecordedCounts,
    camera_written: bool,
    bytes: u64,
    pcd: PcdWriter,
    cloud: PointCloud,
    encoded: Vec<u8>,
    line: String,
}

impl SequenceRecorder {
    /// Creates `<map_dir>/sequence_<n>/` with `clouds/` and empty index files, all durable.
    /// Frames are written as `format` (PCD: binary_compressed organized clouds projected with
    /// `range`; PNG: the raw depth image, with `range` in `depth_camera.txt`). Refuses a
    /// folder that already holds a sequence.
    pub fn create(
        storage: Arc<dyn Storage>,
        map_dir: &Path,
        n: u32,
        format: CloudFormat,
        range: DepthRange,
    ) -> Result<Self, SequenceError> {
        let dir = sequence_dir(map_dir, n);
        for f in [files::CLOUDS, files::IMUS, files::PARAMETERS] {
            let p = dir.join(f);
            if storage.exists(&p) {
                return Err(SequenceError::Unwritable {
                    path: p,
                    what: "already exists: choose another --sequence number or remove the old \
                           sequence"
                        .into(),
                });
            }
        }
        let clouds_dir = dir.join(files::CLOUDS_DIR);
        storage
            .create_dir_all(&clouds_dir)
            .map_err(SequenceError::io(&clouds_dir))?;
        let index = |name: &str| -> Result<IndexFile, SequenceError> {
            let path = dir.join(name);
            let file = storage.create(&path).map_err(SequenceError::io(&path))?;
            Ok(IndexFile {
                path,
                file,
                buf: String::with_capacity(64 * 1024),
                lines: 0,
            })
        };
        let clouds = index(files::CLOUDS)?;
        let imus = index(files::IMUS)?;
        // The new names, from the map folder's parent down, reach the disk.
        let parent = match map_dir.parent() {
            Some(p) if p.as_os_str().is_empty() => Path::new("."),
            Some(p) => p,
            None => map_dir,
        };
        for d in [parent, map_dir, &dir] {
            storage.sync_dir(d).map_err(SequenceError::io(d))?;
        }
        Ok(SequenceRecorder {
            storage,
            dir,
            clouds_dir,
            format,
            range,
            zero: None,
            clouds,
            imus,
            trace: None,
            unsynced: Vec::new(),
            frames: 0,
            imu: 0,
            synced: RecordedCounts::default(),
            camera_written: false,
            bytes: 0,
            pcd: PcdWriter::new(),
            cloud: PointCloud::new(),
            encoded: Vec::new(),
            line: String::with_capacity(256),
        })
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// Creates `phidget_trace.txt` (durably) for [`SequenceRecorder::append_trace`].
    pub fn with_trace(&mut self, header: &str) -> Result<(), SequenceError> {
        let path = self.dir.join(files::PHIDGET_TRACE);
        let file = self
            .storage
            .create(&path)
            .map_err(SequenceError::io(&path))?;
        self.storage
            .sync_dir(&self.dir)
            .map_err(SequenceError::io(&self.dir))?;
        self.trace = Some(IndexFile {
            path,
            file,
            buf: header.to_owned(),
            lines: 0,
        });
        Ok(())
    }

    /// Appends whole trace lines (on the disk with the next sync).
    pub fn append_trace(&mut self, lines: &str) {
        if let Some(t) = self.trace.as_mut() {
            t.buf.push_str(lines);
        }
    }

    /// Host time that becomes 0 ms; entries are accepted once it is set.
    pub fn start(&mut self, zero: MonoTime) {
        self.zero = Some(zero);
    }

    pub fn zero(&self) -> Option<MonoTime> {
        self.zero
    }

    /// Lines synced so far.
    pub fn synced(&self) -> RecordedCounts {
        self.synced
    }

    /// Bytes handed to the storage so far.
    pub fn bytes_written(&self) -> u64 {
        self.bytes
    }

    fn ms(&self, t: MonoTime) -> Result<f64, SequenceError> {
        let zero = self.zero.ok_or_else(|| SequenceError::Unwritable {
            path: self.dir.clone(),
            what: "an entry before the recording's zero was set".into(),
        })?;
        Ok((t - zero) as f64 * 1e-6)
    }

    /// Writes a small file whole: temporary name, sync, rename, sync of the folder.
    fn write_atomic(&mut self, name: &str, text: &[u8]) -> Result<(), SequenceError> {
        let path = self.dir.join(name);
        let tmp = self.dir.join(format!("{name}.partial"));
        let io = SequenceError::io(&path);
        let mut f = self.storage.create(&tmp).map_err(SequenceError::io(&tmp))?;
        f.write_all(text)
            .and_then(|()| f.sync())
            .and_then(|()| self.storage.rename(&tmp, &path))
            .and_then(|()| self.storage.sync_dir(&self.dir))
            .map_err(io)?;
        self.bytes += text.len() as u64;
        Ok(())
    }

    /// Writes `origin.txt` (`t_map_imu` at the start).
    pub fn write_origin(&mut self, origin: &Pose) -> Result<(), SequenceError> {
        let m = maploc_geom::pose::to_rows_3x4(origin);
        if !m.iter().all(|x| x.is_finite()) {
            return Err(SequenceError::Unwritable {
                path: self.dir.join(files::ORIGIN),
                what: "origin pose is not finite".into(),
            });
        }
        let text: String = m
            .chunks(4)
            .map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3]))
            .collect();
        self.write_atomic(files::ORIGIN, text.as_bytes())
    }

    /// Writes `imu_calibration.txt` and `imu_calibration_params.txt` (the rest recording;
    /// times relative to the zero, so before it they are negative).
    pub fn write_calibration(&mut self, records: &[ImuRecord]) -> Result<(), SequenceError> {
        let zero = self
            .zero
            .or_else(|| records.last().map(|r| r.sample.t))
            .unwrap_or(MonoTime::ZERO);
        let mut text = String::with_capacity(records.len() * 160);
        for (i, r) in records.iter().enumerate() {
            format_imu_line(
                &mut text,
                i as u64 + 1,
                (r.sample.t - zero) as f64 * 1e-6,
                r,
            );
        }
        self.write_atomic(files::CALIBRATION, text.as_bytes())?;
        let params = format!("Imu_instances: {}\n", records.len());
        self.write_atomic(files::CALIBRATION_PARAMS, params.as_bytes())
    }

    /// Appends one IMU line (on the disk at the next [`SequenceRecorder::sync`]).
    pub fn append_imu(&mut self, rec: &ImuRecord) -> Result<(), SequenceError> {
        let t_ms = self.ms(rec.sample.t)?;
        self.line.clear();
        format_imu_line(&mut self.line, self.imu as u64 + 1, t_ms, rec);
        self.imus.buf.push_str(&self.line);
        self.imus.lines += 1;
        self.imu += 1;
        Ok(())
    }

    /// Writes the frame's file (not yet synced) and appends its index line.
    pub fn append_frame(&mut self, frame: &mut DepthFrame) -> Result<(), SequenceError> {
        let t_ms = self.ms(frame.t)?;
        let k = self.frames + 1;
        let name = format!("cloud_{k}.{}", self.format.extension());
        let path = self.clouds_dir.join(&name);
        self.encode(frame, &path)?;
        if self.format == CloudFormat::Png && !self.camera_written {
            let mut camera = DepthCamera::new(frame.width, frame.height, frame.intrinsics);
            camera.depth_unit_m = frame.scale_m;
            camera.depth_min_m = self.range.min_m;
            camera.depth_max_m = self.range.max_m;
            let text = camera.to_text(&self.dir.join(files::DEPTH_CAMERA))?;
            self.write_atomic(files::DEPTH_CAMERA, text.as_bytes())?;
            self.camera_written = true;
        }
        let mut file = self
            .storage
            .create(&path)
            .map_err(SequenceError::io(&path))?;
        file.write_all(&self.encoded)
            .map_err(SequenceError::io(&path))?;
        self.bytes += self.encoded.len() as u64;
        self.unsynced.push((path, file));
        use std::fmt::Write as _;
        let _ = writeln!(self.clouds.buf, "{name} {t_ms:.3}");
        self.clouds.lines += 1;
        self.frames += 1;
        Ok(())
    }

    /// Encodes the frame's file into `self.encoded`.
    fn encode(&mut self, frame: &mut DepthFrame, path: &Path) -> Result<(), SequenceError> {
        self.encoded.clear();
        let unwritable = |what: String| SequenceError::Unwritable {
            path: path.to_owned(),
            what,
        };
        match self.format {
            CloudFormat::Pcd => {
                project_depth(frame, &self.range, &mut self.cloud);
                let name = path.display().to_string();
                self.pcd
                    .write_to(
                        &mut self.encoded,
                        &name,
                        &self.cloud,
                        Encoding::BinaryCompressed,
                    )
                    .map_err(|e| unwritable(e.to_string()))
            }
            CloudFormat::Png => {
                // The image borrows the frame's pixels for the call (no copy).
                let image = DepthImage {
                    width: frame.width,
                    height: frame.height,
                    data: std::mem::take(&mut frame.data),
                };
                let r = write_depth_png_to(&mut self.encoded, path, &image);
                frame.data = image.data;
                r.map_err(|e| unwritable(e.to_string()))
            }
        }
    }

    /// Makes everything appended durable: the new cloud files, `clouds/`, then the index lines.
    pub fn sync(&mut self) -> Result<RecordedCounts, SequenceError> {
        if !self.unsynced.is_empty() {
            for (path, file) in &mut self.unsynced {
                file.sync().map_err(SequenceError::io(path.as_path()))?;
            }
            self.unsynced.clear();
            self.storage
                .sync_dir(&self.clouds_dir)
                .map_err(SequenceError::io(&self.clouds_dir))?;
        }
        let trace_len = self.trace.as_ref().map_or(0, |t| t.buf.len());
        self.bytes += (self.clouds.buf.len() + self.imus.buf.len() + trace_len) as u64;
        self.synced.frames += self.clouds.flush()?;
        self.synced.imu += self.imus.flush()?;
        if let Some(t) = self.trace.as_mut() {
            t.flush()?;
        }
        Ok(self.synced)
    }

    /// Rewrites `parameters.txt` with the counts synced so far.
    pub fn write_parameters(&mut self) -> Result<(), SequenceError> {
        let text = format!(
            "Cld_instances: {}\nImu_instances: {}\n",
            self.synced.frames, self.synced.imu
        );
        self.write_atomic(files::PARAMETERS, text.as_bytes())
    }

    /// Syncs everything and writes the final `parameters.txt`.
    pub fn finish(&mut self) -> Result<RecordedCounts, SequenceError> {
        self.sync()?;
        self.write_parameters()?;
        Ok(self.synced)
    }
}
