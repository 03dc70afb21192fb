//! The live recorder against the reader: both frame formats read back as the frames
//! projected, and a power cut between any two steps leaves a readable folder.

use std::path::Path;
use std::sync::Arc;

use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_geom::{DepthFrame, ImuRecord, ImuSample, Intrinsics, MonoTime, PointCloud, Pose};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::storage::{PowerCut, RealStorage, Storage};

const ZERO: i64 = 5_000_000_000;

fn frame(i: i64) -> DepthFrame {
    let (w, h) = (8u32, 6u32);
    DepthFrame {
        t: MonoTime(ZERO + i * 33_333_333 + 1_000),
        width: w,
        height: h,
        data: (0..w * h)
            .map(|p| {
                if p % 7 == 0 {
                    0
                } else {
                    900 + (p as u16) * 10 + i as u16
                }
            })
            .collect(),
        scale_m: 0.001,
        intrinsics: Intrinsics {
            fx: 7.5,
            fy: 7.25,
            cx: 3.5,
            cy: 2.5,
        },
    }
}

fn imu(i: i64) -> ImuRecord {
    ImuRecord {
        sample: ImuSample {
            t: MonoTime(ZERO + i * 4_000_000),
            accel: Vector3::new(0.01 * i as f64, -0.02, 9.81),
            gyro: Vector3::new(1e-3, -2e-3, 0.5),
            mag: None,
        },
        orientation: UnitQuaternion::from_euler_angles(0.01, -0.02, 0.001 * i as f64),
    }
}

fn range() -> DepthRange {
    DepthRange {
        min_m: 0.8,
        max_m: 1.3,
    }
}

/// Records 0.5 s (125 IMU samples, 15 frames), syncing every `sync_every` IMU samples and
/// writing parameters every other sync; `at_step` sees the storage after every step.
fn record(
    storage: Arc<dyn Storage>,
    map_dir: &Path,
    format: CloudFormat,
    mut at_step: impl FnMut(usize),
) -> RecordedCounts {
    let mut r = SequenceRecorder::create(storage, map_dir, 1, format, range()).unwrap();
    let origin: Pose = Pose::from_parts(
        Translation3::new(0.5, 1.0, -0.25),
        UnitQuaternion::from_euler_angles(0.1, 0.0, 0.3),
    );
    r.write_origin(&origin).unwrap();
    r.start(MonoTime(ZERO));
    r.write_calibration(&(0..10).map(|i| imu(i - 10)).collect::<Vec<_>>())
        .unwrap();
    let mut syncs = 0;
    for i in 0..125 {
        r.append_imu(&imu(i)).unwrap();
        if i % 8 == 4 {
            r.append_frame(&mut frame(i / 8)).unwrap();
        }
        if i % 20 == 19 {
            r.sync().unwrap();
            syncs += 1;
            if syncs % 2 == 0 {
                r.write_parameters().unwrap();
            }
        }
        at_step(i as usize);
    }
    r.finish().unwrap()
}

#[test]
fn both_formats_read_back_as_the_frames_projected() {
    for format in [CloudFormat::Pcd, CloudFormat::Png] {
        let tmp = tempfile::tempdir().unwrap();
        let counts = record(Arc::new(RealStorage), tmp.path(), format, |_| {});
        assert_eq!(
            counts,
            RecordedCounts {
                frames: 16,
                imu: 125
            }
        );
        let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
        assert!(warnings.is_empty(), "{format:?}: {warnings:?}");
        assert_eq!(seq.frames.len(), 16);
        assert_eq!(seq.imu.len(), 125);
        assert_eq!(seq.calibration.len(), 10);
        assert_eq!(seq.imu[3].sample.t, MonoTime(12_000_000));
        assert_eq!(seq.calibration[0].sample.t, MonoTime(-40_000_000));
        assert_eq!(seq.imu[3].sample.accel, imu(3).sample.accel);
        // Files hold µs: 66.667666 ms is written 66.668.
        assert_eq!(seq.frames[2].t, MonoTime(66_668_000));
        let mut want = PointCloud::new();
        project_depth(&frame(2), &range(), &mut want);
        // NaN-aware equality: compare the bit patterns.
        let bits = |c: &PointCloud| -> Vec<[u32; 3]> {
            c.points
                .iter()
                .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
                .collect()
        };
        assert_eq!(bits(&seq.frames[2].cloud), bits(&want), "{format:?}");
        assert_eq!(
            (seq.frames[2].cloud.width, seq.frames[2].cloud.height),
            (8, 6)
        );
        let params = std::fs::read_to_string(tmp.path().join("sequence_1/parameters.txt")).unwrap();
        assert_eq!(params, "Cld_instances: 16\nImu_instances: 125\n");
    }
}

#[test]
fn a_power_cut_after_any_step_leaves_a_folder_that_reads_with_counts_behind_the_files() {
    let root = Path::new("/virtual/map");
    let fs = PowerCut::new("/virtual");
    let mut cuts = 0;
    let mut lost_something = false;
    let fs2 = fs.clone();
    record(Arc::new(fs.clone()), root, CloudFormat::Pcd, |step| {
        if step % 7 != 3 {
            return;
        }
        lost_something |= fs2.unsynced_bytes() > 0;
        let out = tempfile::tempdir().unwrap();
        fs2.materialize(out.path()).unwrap();
        let dir = out.path().join("map/sequence_1");
        let (seq, _warnings) = read_sequence_with_warnings(out.path().join("map"), 1)
            .unwrap_or_else(|e| panic!("cut after step {step}: {e}"));
        // Every line whole, counted lines only; up to one sync of lines past the count.
        let lines = |f: &str| {
            let text = std::fs::read_to_string(dir.join(f)).unwrap();
            assert!(
                text.is_empty() || text.ends_with('\n'),
                "{f} ends in a whole line"
            );
            text.lines().count()
        };
        let imu_lines = lines("imus_data.txt");
        assert!(imu_lines >= seq.imu.len() && imu_lines - seq.imu.len() <= 40);
        // The unsynced last 20 samples at most are lost (+ the 20 the count lags by).
        assert!(step + 1 - imu_lines <= 20, "step {step}: {imu_lines} lines");
        assert!(lines("clouds_data.txt") >= seq.frames.len());
        cuts += 1;
    });
    assert!(cuts >= 15 && lost_something);
}

#[test]
fn a_full_disk_fails_the_step_and_leaves_what_was_synced_readable() {
    let tmp = tempfile::tempdir().unwrap();
    let storage = crate::storage::ByteBudget::new(RealStorage, 6_000);
    let mut r =
        SequenceRecorder::create(Arc::new(storage), tmp.path(), 1, CloudFormat::Pcd, range())
            .unwrap();
    r.write_origin(&Pose::identity()).unwrap();
    r.start(MonoTime(ZERO));
    let mut failed = None;
    for i in 0..400 {
        let step = r.append_imu(&imu(i)).and_then(|()| {
            if i % 8 == 4 {
                r.append_frame(&mut frame(i / 8))?;
            }
            if i % 20 == 19 {
                r.sync()?;
                r.write_parameters()?;
            }
            Ok(())
        });
        if let Err(e) = step {
            failed = Some(e.to_string());
            break;
        }
    }
    let e = failed.expect("6000 bytes run out");
    assert!(e.contains("no space left on device"), "{e}");
    let (seq, _) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert!(
        seq.imu.len() <= r.synced().imu,
        "only synced, counted lines"
    );
    assert!(!seq.imu.is_empty());

    // A second recorder on the same sequence is refused, naming the file.
    let e = SequenceRecorder::create(
        Arc::new(RealStorage),
        tmp.path(),
        1,
        CloudFormat::Pcd,
        range(),
    )
    .err()
    .unwrap()
    .to_string();
    assert!(
        e.contains("sequence_1/clouds_data.txt") && e.contains("already exists"),
        "{e}"
    );
}
