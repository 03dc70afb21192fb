//! Writing a sequence directory, streaming (the recorder) or whole (the simulator).
//!
//! Integrity, since a recording ends with Ctrl+C or a power cut:
//! - index lines are collected in a buffer and written to the file only as whole lines, then
//!   the file is fsynced: at most the last unflushed lines are lost, never half a line;
//! - a `clouds_data.txt` line reaches the disk only after its PCD file (each PCD is written to
//!   a temporary name, synced and renamed; the `clouds/` directory is synced before the index);
//! - `parameters.txt` is written last, by [`SequenceWriter::finish`]: its presence means the
//!   sequence is complete; its counts equal the lines written (no discarded last entry).

use std::fs::{File, OpenOptions};
use std::io::Write;
use std::path::{Path, PathBuf};

use maploc_geom::{CloudFrame, ImuRecord, MonoTime, Pose, Sequence, StampedPose};

use super::camera::DepthCamera;
use super::error::SequenceError;
use super::{files, sequence_dir};
use crate::depth_png::{write_depth_png, DepthImage};
use crate::imu_text::format_imu_line;
use crate::pcd::{Encoding, PcdWriter};
use crate::tum::write_tum;

/// IMU lines buffered before a write + fsync (~1 s at 250 Hz).
const IMU_LINES_PER_SYNC: usize = 256;
/// Cloud lines buffered before a write + fsync (~1 s at 30 Hz).
const CLOUD_LINES_PER_SYNC: usize = 30;

/// An append-only text file written in whole lines, fsynced at every flush.
struct LineFile {
    path: PathBuf,
    file: File,
    buf: String,
    pending: usize,
    per_sync: usize,
}

impl LineFile {
    fn create(path: PathBuf, per_sync: usize) -> Result<Self, SequenceError> {
        let file = OpenOptions::new()
            .write(true)
            .create_new(true)
            .open(&path)
            .map_err(SequenceError::io(&path))?;
        Ok(LineFile {
            path,
            file,
            buf: String::with_capacity(16 * 1024),
            pending: 0,
            per_sync,
        })
    }

    /// True when the buffer holds enough lines to be flushed.
    fn due(&self) -> bool {
        self.pending >= self.per_sync
    }

    fn flush(&mut self) -> Result<(), SequenceError> {
        if self.buf.is_empty() {
            return Ok(());
        }
        self.file
            .write_all(self.buf.as_bytes())
            .and_then(|()| self.file.sync_data())
            .map_err(SequenceError::io(&self.path))?;
        self.buf.clear();
        self.pending = 0;
        Ok(())
    }
}

/// Writes a whole small file, synced.
pub(super) fn write_synced(path: &Path, text: &str) -> Result<(), SequenceError> {
    let mut f = File::create(path).map_err(SequenceError::io(path))?;
    f.write_all(text.as_bytes())
        .and_then(|()| f.sync_all())
        .map_err(SequenceError::io(path))
}

fn sync_dir(dir: &Path) -> Result<(), SequenceError> {
    File::open(dir)
        .and_then(|d| d.sync_all())
        .map_err(SequenceError::io(dir))
}

/// Counts written by a finished sequence.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct SequenceCounts {
    pub frames: usize,
    pub imu: usize,
}

/// Streams a sequence to `<map_dir>/sequence_<n>/`.
///
/// Times: files hold milliseconds (with µs) relative to the sequence zero, which is the stamp of
/// the first frame or IMU record appended unless fixed with [`SequenceWriter::with_zero`]. A
/// sample older than the first one appended gets a negative time.
pub struct SequenceWriter {
    dir: PathBuf,
    zero: Option<MonoTime>,
    clouds: LineFile,
    imus: LineFile,
    frames: usize,
    imu: usize,
    pcd: PcdWriter,
    encoding: Encoding,
    line: String,
    /// PCD files renamed into `clouds/` since the directory was last synced.
    clouds_unsynced: bool,
    /// Stamps of the last frame and IMU record appended (the reader rejects time going back).
    last_frame_t: Option<MonoTime>,
    last_imu_t: Option<MonoTime>,
}

impl SequenceWriter {
    /// Creates `<map_dir>/sequence_<n>/` and `clouds/` (the map directory too). Refuses a
    /// sequence directory that already has index files, so nothing is mixed or overwritten.
    pub fn create(map_dir: impl AsRef<Path>, n: u32) -> Result<Self, SequenceError> {
        let dir = sequence_dir(map_dir, n);
        for f in [files::CLOUDS, files::IMUS, files::PARAMETERS] {
            let p = dir.join(f);
            if p.exists() {
                return Err(SequenceError::Unwritable {
                    path: p,
                    what: "already exists: choose another sequence number or remove the old \
                           sequence"
                        .into(),
                });
            }
        }
        let clouds_dir = dir.join(files::CLOUDS_DIR);
        std::fs::create_dir_all(&clouds_dir).map_err(SequenceError::io(&clouds_dir))?;
        Ok(SequenceWriter {
            clouds: LineFile::create(dir.join(files::CLOUDS), CLOUD_LINES_PER_SYNC)?,
            imus: LineFile::create(dir.join(files::IMUS), IMU_LINES_PER_SYNC)?,
            dir,
            zero: None,
            frames: 0,
            imu: 0,
            pcd: PcdWriter::new(),
            encoding: Encoding::BinaryCompressed,
            line: String::with_capacity(256),
            clouds_unsynced: false,
            last_frame_t: None,
            last_imu_t: None,
        })
    }

    /// Fixes the sequence zero (host time that becomes 0 ms).
    pub fn with_zero(mut self, zero: MonoTime) -> Self {
        self.zero = Some(zero);
        self
    }

    /// PCD encoding of the frames (default binary_compressed; PCL reads all three).
    pub fn with_encoding(mut self, encoding: Encoding) -> Self {
        self.encoding = encoding;
        self
    }

    pub fn dir(&self) -> &Path {
        &self.dir
    }

    /// The sequence zero, once known.
    pub fn zero(&self) -> Option<MonoTime> {
        self.zero
    }

    fn ms(&mut self, t: MonoTime) -> f64 {
        let zero = *self.zero.get_or_insert(t);
        (t - zero) as f64 * 1e-6
    }

    /// Appends every frame and IMU record of `seq` interleaved in time order, as a recorder
    /// writes them; `on_entry` runs after each entry (for a progress bar).
    pub fn append_interleaved(
        &mut self,
        seq: &Sequence,
        mut on_entry: impl FnMut(),
    ) -> Result<(), SequenceError> {
        let (mut i, mut j) = (0, 0);
        while i < seq.frames.len() || j < seq.imu.len() {
            let frame_next = match (seq.frames.get(i), seq.imu.get(j)) {
                (Some(f), Some(r)) => f.t <= r.sample.t,
                (Some(_), None) => true,
                _ => false,
            };
            if frame_next {
                self.append_frame(&seq.frames[i])?;
                i += 1;
            } else {
                self.append_imu(&seq.imu[j])?;
                j += 1;
            }
            on_entry();
        }
        Ok(())
    }

    /// Writes the frame's cloud as `clouds/cloud_<k>.pcd` and appends its index line.
    pub fn append_frame(&mut self, frame: &CloudFrame) -> Result<(), SequenceError> {
        check_order(&self.dir.join(files::CLOUDS), self.last_frame_t, frame.t)?;
        let k = self.frames + 1;
        let name = format!("cloud_{k}.pcd");
        let path = self.dir.join(files::CLOUDS_DIR).join(&name);
        self.pcd
            .write(&path, &frame.cloud, self.encoding)
            .map_err(|e| SequenceError::Unwritable {
                path: path.clone(),
                what: e.to_string(),
            })?;
        self.push_cloud_line(&name, frame.t)
    }

    /// Writes the frame's raw depth image as `clouds/cloud_<k>.png` and appends its index line;
    /// [`SequenceWriter::write_camera`] gives the reader its intrinsics and unit.
    pub fn append_depth_frame(
        &mut self,
        t: MonoTime,
        image: &DepthImage,
    ) -> Result<(), SequenceError> {
        check_order(&self.dir.join(files::CLOUDS), self.last_frame_t, t)?;
        let k = self.frames + 1;
        let name = format!("cloud_{k}.png");
        let path = self.dir.join(files::CLOUDS_DIR).join(&name);
        write_depth_png(&path, image).map_err(|e| SequenceError::Unwritable {
            path: path.clone(),
            what: e.to_string(),
        })?;
        self.push_cloud_line(&name, t)
    }

    fn push_cloud_line(&mut self, name: &str, t: MonoTime) -> Result<(), SequenceError> {
        self.clouds_unsynced = true;
        self.last_frame_t = Some(t);
        let t_ms = self.ms(t);
        use std::fmt::Write as _;
        let _ = writeln!(self.clouds.buf, "{name} {t_ms:.3}");
        self.clouds.pending += 1;
        self.frames += 1;
        if self.clouds.due() {
            self.flush_clouds()?;
        }
        Ok(())
    }

    /// Writes `depth_camera.txt`, which the PNG frames need to be read.
    pub fn write_camera(&self, camera: &DepthCamera) -> Result<(), SequenceError> {
        camera.write(self.dir.join(files::DEPTH_CAMERA))
    }

    /// Appends one IMU record to `imus_data.txt`.
    pub fn append_imu(&mut self, rec: &ImuRecord) -> Result<(), SequenceError> {
        check_record(&self.dir.join(files::IMUS), self.imu, rec)?;
        check_order(&self.dir.join(files::IMUS), self.last_imu_t, rec.sample.t)?;
        self.last_imu_t = Some(rec.sample.t);
        let t_ms = self.ms(rec.sample.t);
        self.line.clear();
        format_imu_line(&mut self.line, self.imu as u64 + 1, t_ms, rec);
        self.imus.buf.push_str(&self.line);
        self.imus.pending += 1;
        self.imu += 1;
        if self.imus.due() {
            self.imus.flush()?;
        }
        Ok(())
    }

    fn flush_clouds(&mut self) -> Result<(), SequenceError> {
        if self.clouds_unsynced {
            sync_dir(&self.dir.join(files::CLOUDS_DIR))?;
            self.clouds_unsynced = false;
        }
        self.clouds.flush()
    }

    /// Writes everything buffered to disk now (the recorder may call this e.g. once a second).
    pub fn sync(&mut self) -> Result<(), SequenceError> {
        self.flush_clouds()?;
        self.imus.flush()
    }

    /// Writes `origin.txt` (`t_map_imu` at the start, 3x4 `[R | t]` row by row, 12 numbers).
    pub fn write_origin(&self, origin: &Pose) -> Result<(), SequenceError> {
        write_origin(self.dir.join(files::ORIGIN), origin)
    }

    /// Writes `imu_calibration.txt` and `imu_calibration_params.txt` (the rest recording).
    /// Times are relative to the sequence zero when it is known, else to the first record.
    pub fn write_calibration(&self, records: &[ImuRecord]) -> Result<(), SequenceError> {
        let zero = self
            .zero
            .or_else(|| records.first().map(|r| r.sample.t))
            .unwrap_or(MonoTime::ZERO);
        write_calibration_files(&self.dir, records, zero)
    }

    /// Writes `groundtruth.txt` (TUM, seconds on the sequence clock). Needs the zero: call after
    /// the first append or [`SequenceWriter::with_zero`].
    pub fn write_ground_truth(&self, poses: &[StampedPose]) -> Result<(), SequenceError> {
        let path = self.dir.join(files::GROUND_TRUTH);
        let zero = self.zero.ok_or_else(|| SequenceError::Unwritable {
            path: path.clone(),
            what: "the sequence zero is not known yet: append a sample or set it first".into(),
        })?;
        let shifted: Vec<StampedPose> = poses
            .iter()
            .map(|p| StampedPose {
                t: MonoTime(p.t - zero),
                pose: p.pose,
            })
            .collect();
        write_tum(&path, &shifted)?;
        Ok(())
    }

    /// Flushes and syncs everything, then writes `parameters.txt` (last: it marks the sequence
    /// complete).
    pub fn finish(mut self) -> Result<SequenceCounts, SequenceError> {
        self.sync()?;
        let params = self.dir.join(files::PARAMETERS);
        let text = format!(
            "Cld_instances: {}\nImu_instances: {}\n",
            self.frames, self.imu
        );
        write_synced(&params, &text)?;
        sync_dir(&self.dir)?;
        Ok(SequenceCounts {
            frames: self.frames,
            imu: self.imu,
        })
    }
}

/// Refuses a stamp older than the previous one of the same stream (the reader would reject it).
fn check_order(path: &Path, last: Option<MonoTime>, t: MonoTime) -> Result<(), SequenceError> {
    match last {
        Some(l) if t < l => Err(SequenceError::Unwritable {
            path: path.to_owned(),
            what: format!(
                "stamp {} ns is older than the previous entry's {} ns: append in time order",
                t.nanos(),
                l.nanos()
            ),
        }),
        _ => Ok(()),
    }
}

/// Refuses records the reader would reject, before anything is written for them.
fn check_record(path: &Path, index: usize, rec: &ImuRecord) -> Result<(), SequenceError> {
    let s = &rec.sample;
    let finite = s
        .accel
        .iter()
        .chain(s.gyro.iter())
        .chain(rec.orientation.coords.iter())
        .all(|x| x.is_finite());
    let mag_ok = s.mag.is_none_or(|m| m.iter().all(|x| x.is_finite()));
    if finite && mag_ok {
        Ok(())
    } else {
        Err(SequenceError::Unwritable {
            path: path.to_owned(),
            what: format!(
                "IMU record {index} (0-based) has a non-finite value (a missing magnetometer \
                 is `None`, not NaN)"
            ),
        })
    }
}

/// Writes `imu_calibration.txt` (times relative to `zero`) and `imu_calibration_params.txt`.
fn write_calibration_files(
    dir: &Path,
    records: &[ImuRecord],
    zero: MonoTime,
) -> Result<(), SequenceError> {
    let path = dir.join(files::CALIBRATION);
    write_imu_records(&path, records, zero)?;
    let params = dir.join(files::CALIBRATION_PARAMS);
    write_synced(&params, &format!("Imu_instances: {}\n", records.len()))
}

/// Writes a thesis IMU file (`imu_1 ...` from 1), times in ms relative to `zero`.
pub fn write_imu_records(
    path: impl AsRef<Path>,
    records: &[ImuRecord],
    zero: MonoTime,
) -> Result<(), SequenceError> {
    let path = path.as_ref();
    for (i, r) in records.iter().enumerate() {
        check_record(path, i, r)?;
    }
    let mut text = String::with_capacity(records.len() * 160);
    for (i, r) in records.iter().enumerate() {
        format_imu_line(
            &mut text,
            i as u64 + 1,
            (r.sample.t - zero) as f64 * 1e-6,
            r,
        );
    }
    write_synced(path, &text)
}

/// Writes a thesis IMU file with the records' times as they are (already on the sequence clock).
pub fn write_imu_file(path: impl AsRef<Path>, records: &[ImuRecord]) -> Result<(), SequenceError> {
    write_imu_records(path, records, MonoTime::ZERO)
}

/// Writes `origin.txt`: 3 lines of 4 numbers, `[R | t]` row by row, shortest exact decimals.
pub fn write_origin(path: impl AsRef<Path>, origin: &Pose) -> Result<(), SequenceError> {
    let path = path.as_ref();
    let m = maploc_geom::pose::to_rows_3x4(origin);
    if !m.iter().all(|x| x.is_finite()) {
        return Err(SequenceError::Unwritable {
            path: path.to_owned(),
            what: "origin pose is not finite".into(),
        });
    }
    let rows: Vec<String> = m
        .chunks(4)
        .map(|r| format!("{} {} {} {}\n", r[0], r[1], r[2], r[3]))
        .collect();
    write_synced(path, &rows.concat())
}

/// Writes a whole in-memory sequence to `<map_dir>/sequence_<n>/`. Its times are already on the
/// sequence clock, so they are written unchanged (rounded to µs); ground truth goes to
/// `groundtruth.txt` when present.
pub fn write_sequence(
    map_dir: impl AsRef<Path>,
    n: u32,
    seq: &Sequence,
) -> Result<SequenceCounts, SequenceError> {
    let mut w = SequenceWriter::create(map_dir, n)?.with_zero(MonoTime::ZERO);
    w.append_interleaved(seq, || {})?;
    w.write_origin(&seq.origin)?;
    w.write_calibration(&seq.calibration)?;
    if !seq.ground_truth.is_empty() {
        w.write_ground_truth(&seq.ground_truth)?;
    }
    w.finish()
}
