//! The recorder's drop policy with a writer that cannot keep up: its first frame write blocks
//! (a stalled card) while a whole second of IMU samples and frames arrives. The taps never
//! wait; frames beyond the buffers are dropped and counted, and not one IMU sample is lost.

use std::io::{self, Write};
use std::path::Path;
use std::sync::{Arc, Condvar, Mutex};

use maploc_formats::sequence::CloudFormat;
use maploc_formats::storage::{RealStorage, Storage, StorageFile};
use maploc_geom::{DepthFrame, ImuRecord, ImuSample, Intrinsics, MonoTime};
use maploc_rt::record::{self, RecordParams, FRAME_BUFFERS};
use nalgebra::{UnitQuaternion, Vector3};

/// Real files, but writes into `clouds/` wait until the gate opens.
struct Gated {
    open: Arc<(Mutex<bool>, Condvar)>,
}

struct GatedFile {
    inner: Box<dyn StorageFile>,
    open: Arc<(Mutex<bool>, Condvar)>,
}

impl Write for GatedFile {
    fn write(&mut self, buf: &[u8]) -> io::Result<usize> {
        let (lock, cv) = &*self.open;
        let mut open = lock.lock().unwrap();
        while !*open {
            open = cv.wait(open).unwrap();
        }
        self.inner.write(buf)
    }
    fn flush(&mut self) -> io::Result<()> {
        self.inner.flush()
    }
}

impl StorageFile for GatedFile {
    fn sync(&mut self) -> io::Result<()> {
        self.inner.sync()
    }
}

impl Storage for Gated {
    fn create_dir_all(&self, dir: &Path) -> io::Result<()> {
        RealStorage.create_dir_all(dir)
    }
    fn create(&self, path: &Path) -> io::Result<Box<dyn StorageFile>> {
        let inner = RealStorage.create(path)?;
        if path.parent().and_then(Path::file_name) == Some("clouds".as_ref()) {
            Ok(Box::new(GatedFile {
                inner,
                open: self.open.clone(),
            }))
        } else {
            Ok(inner)
        }
    }
    fn rename(&self, from: &Path, to: &Path) -> io::Result<()> {
        RealStorage.rename(from, to)
    }
    fn sync_dir(&self, dir: &Path) -> io::Result<()> {
        RealStorage.sync_dir(dir)
    }
    fn exists(&self, path: &Path) -> bool {
        RealStorage.exists(path)
    }
}

fn frame(i: i64) -> DepthFrame {
    DepthFrame {
        t: MonoTime(i * 33_333_333 + 1),
        width: 4,
        height: 3,
        data: vec![1000; 12],
        scale_m: 0.001,
        intrinsics: Intrinsics {
            fx: 4.0,
            fy: 4.0,
            cx: 1.5,
            cy: 1.0,
        },
    }
}

fn imu(i: i64) -> ImuRecord {
    ImuRecord {
        sample: ImuSample {
            t: MonoTime(i * 4_000_000),
            accel: Vector3::new(0.0, 0.0, 9.81),
            gyro: Vector3::zeros(),
            mag: None,
        },
        orientation: UnitQuaternion::identity(),
    }
}

#[test]
fn a_stalled_writer_drops_frames_never_imu_samples() {
    let tmp = tempfile::tempdir().unwrap();
    let open = Arc::new((Mutex::new(false), Condvar::new()));
    let rec = record::start(
        RecordParams {
            map_dir: tmp.path().to_owned(),
            sequence: 1,
            format: CloudFormat::Pcd,
            range: Default::default(),
            rest_s: 0.0,
            origin: Some(maploc_geom::Pose::identity()),
            frame_size: (4, 3),
            given_rest: Vec::new(),
            traces: false,
        },
        Arc::new(Gated { open: open.clone() }),
        |_| {},
    )
    .unwrap();
    let (mut imu_tap, mut frame_tap) = (rec.imu, rec.frames);
    // One second: 250 samples, 30 frames, interleaved in time order. The first frame's file
    // write blocks the writer; everything after it queues or is dropped.
    let (n_imu, n_frames) = (250, 30);
    for i in 0..n_imu {
        imu_tap.offer(&imu(i));
        if i % 8 == 0 && i / 8 < n_frames {
            frame_tap.offer(&frame(i / 8));
        }
    }
    let c = rec.counters.clone();
    let dropped = c.frames_dropped.load(std::sync::atomic::Ordering::SeqCst);
    // The writer holds at most one frame; the others wait in the buffers.
    assert!(
        dropped >= (n_frames as usize - FRAME_BUFFERS - 1) as u64,
        "{dropped} frames dropped"
    );
    assert_eq!(c.imu_dropped.load(std::sync::atomic::Ordering::SeqCst), 0);
    *open.0.lock().unwrap() = true;
    open.1.notify_all();
    drop((imu_tap, frame_tap));
    let summary = record::wait(rec.writer);
    assert_eq!(summary.stopped, None);
    assert_eq!(summary.imu, n_imu as u64, "every IMU sample on disk");
    // (A frame that reached the writer before the first IMU sample is before the start.)
    assert_eq!(
        summary.frames + summary.frames_dropped + summary.frames_before_start,
        n_frames as u64
    );
    assert_eq!(summary.frames_dropped, dropped);
    let (seq, _) = maploc_formats::sequence::read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert_eq!(seq.imu.len(), n_imu as usize);
    assert_eq!(seq.frames.len() as u64, summary.frames);
}
