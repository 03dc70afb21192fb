use std::path::Path;

use maploc_geom::{
    CloudFrame, ImuRecord, ImuSample, MonoTime, Point, PointCloud, Pose, Sequence, StampedPose,
};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

use super::*;
use crate::pcd::{write_pcd, Encoding};

fn record(t_us: i64, k: f64, mag: bool) -> ImuRecord {
    ImuRecord {
        sample: ImuSample {
            t: MonoTime::from_micros(t_us),
            accel: Vector3::new(0.01 * k, -0.02, 9.81 + 1e-3 * k),
            gyro: Vector3::new(1e-4 * k, 0.5, -0.25),
            mag: mag.then(|| Vector3::new(0.2, -0.01 * k, -0.45)),
        },
        orientation: UnitQuaternion::from_euler_angles(0.01 * k, -0.2, 1.0 + 0.001 * k),
    }
}

fn cloud(seed: f32) -> PointCloud {
    let pts = (0..12)
        .map(|i| Point::new(i as f32 * 0.1 + seed, -(i as f32) * 0.05, 1.0 + seed))
        .collect();
    PointCloud::organized(4, 3, pts).unwrap()
}

fn sample_sequence() -> Sequence {
    let origin = Isometry3::from_parts(
        Translation3::new(0.5, -1.25, 0.75),
        UnitQuaternion::from_euler_angles(0.05, -0.1, 2.0),
    );
    Sequence {
        frames: (0..3)
            .map(|i| CloudFrame {
                t: MonoTime::from_micros(1_500 + 33_333 * i),
                cloud: cloud(i as f32),
            })
            .collect(),
        imu: (0..40)
            .map(|i| record(4_000 * i + 7, i as f64, i % 3 != 0))
            .collect(),
        origin,
        calibration: (0..5)
            .map(|i| record(-100_000 + 4_000 * i, 0.0, true))
            .collect(),
        ground_truth: (0..10)
            .map(|i| StampedPose {
                t: MonoTime::from_micros(10_000 * i),
                pose: origin * Translation3::new(0.01 * i as f64, 0.0, 0.0),
            })
            .collect(),
    }
}

#[test]
fn write_then_read_is_identical() {
    let tmp = tempfile::tempdir().unwrap();
    let seq = sample_sequence();
    let counts = write_sequence(tmp.path(), 2, &seq).unwrap();
    assert_eq!(counts, SequenceCounts { frames: 3, imu: 40 });
    let (mut back, warnings) = read_sequence_with_warnings(tmp.path(), 2).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    // The origin goes through a rounded-free 3x4 matrix: equal to ~1e-15, not bit for bit.
    let (dt, dr) = maploc_geom::pose::pose_distance(&back.origin, &seq.origin);
    assert!(dt < 1e-12 && dr < 1e-12, "{dt} {dr}");
    back.origin = seq.origin;
    assert_eq!(back, seq);
    let params = std::fs::read_to_string(tmp.path().join("sequence_2/parameters.txt")).unwrap();
    assert_eq!(params, "Cld_instances: 3\nImu_instances: 40\n");
    let first = std::fs::read_to_string(tmp.path().join("sequence_2/clouds_data.txt")).unwrap();
    assert!(first.starts_with("cloud_1.pcd 1.500\n"), "{first}");
    let pcd = std::fs::read(tmp.path().join("sequence_2/clouds/cloud_1.pcd")).unwrap();
    let header = String::from_utf8_lossy(&pcd[..pcd.len().min(400)]).into_owned();
    assert!(header.contains("DATA binary_compressed"), "{header}");
}

#[test]
fn nan_points_survive_the_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let mut seq = sample_sequence();
    seq.frames[1].cloud.points[5] = maploc_geom::cloud::NAN_POINT;
    write_sequence(tmp.path(), 1, &seq).unwrap();
    let back = read_sequence(tmp.path(), 1).unwrap();
    let c = &back.frames[1].cloud;
    assert!((c.width, c.height) == (4, 3) && c.points[5].x.is_nan());
    assert_eq!(c.count_finite(), 11);
}

#[test]
fn streaming_writer_zeroes_time_at_the_first_sample() {
    let tmp = tempfile::tempdir().unwrap();
    let host = MonoTime::from_nanos(5_000_000_000_123);
    let mut w = SequenceWriter::create(tmp.path(), 1).unwrap();
    assert!(
        w.write_ground_truth(&[]).is_err(),
        "ground truth needs the zero"
    );
    let mut r = record(0, 1.0, false);
    r.sample.t = host;
    w.append_imu(&r).unwrap();
    r.sample.t = host + 4_000_000;
    w.append_imu(&r).unwrap();
    w.append_frame(&CloudFrame {
        t: host + 2_500_000,
        cloud: cloud(0.0),
    })
    .unwrap();
    w.write_origin(&Pose::identity()).unwrap();
    let cal: Vec<ImuRecord> = (0..3)
        .map(|i| {
            let mut c = record(0, 0.0, true);
            c.sample.t = host + (i - 10) * 4_000_000;
            c
        })
        .collect();
    w.write_calibration(&cal).unwrap();
    assert_eq!(w.finish().unwrap(), SequenceCounts { frames: 1, imu: 2 });
    let seq = read_sequence(tmp.path(), 1).unwrap();
    assert_eq!(seq.imu[0].sample.t, MonoTime::ZERO);
    assert_eq!(seq.imu[1].sample.t, MonoTime::from_micros(4_000));
    assert_eq!(seq.frames[0].t, MonoTime::from_micros(2_500));
    assert_eq!(seq.calibration[0].sample.t, MonoTime::from_micros(-40_000));
    // A second writer on the same sequence refuses to mix files.
    let e = SequenceWriter::create(tmp.path(), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("clouds_data.txt") && e.contains("already exists"),
        "{e}"
    );
}

#[test]
fn writer_refuses_nan_records_before_writing_them() {
    let tmp = tempfile::tempdir().unwrap();
    let mut w = SequenceWriter::create(tmp.path(), 1).unwrap();
    let mut r = record(0, 1.0, false);
    r.sample.mag = Some(Vector3::new(f64::NAN, 0.0, 0.0));
    let e = w.append_imu(&r).unwrap_err().to_string();
    assert!(e.contains("imus_data.txt") && e.contains("record 0"), "{e}");
    // Out of time order, per stream.
    let r = record(10_000, 1.0, false);
    w.append_imu(&r).unwrap();
    let e = w
        .append_imu(&record(9_000, 1.0, false))
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("imus_data.txt") && e.contains("time order"),
        "{e}"
    );
    let f = |t_us| CloudFrame {
        t: MonoTime::from_micros(t_us),
        cloud: cloud(0.0),
    };
    w.append_frame(&f(5_000)).unwrap();
    let e = w.append_frame(&f(4_000)).unwrap_err().to_string();
    assert!(
        e.contains("clouds_data.txt") && e.contains("time order"),
        "{e}"
    );
}

// --- the thesis' own files -------------------------------------------------------------------

const THESIS_IMU: &str = "\
imu_1 0 -0.00707902 0.00783342 -0.948014 0.318055 -0.00492148 0.00492148 0 0.0478728 -0.180406 9.71857
imu_2 4 -0.00707902 0.00783342 -0.948014 0.318055 -0.00492148 0.00492148 0 0.0478728 -0.180406 9.71857
imu_3 8 -0.00707902 0.00783342 -0.948014 0.318055 -0.00492148 0.00492148 0 0.0478728 -0.180406 9.71857
imu_4 12 -0.00707902 0.0078";

/// Writes a sequence as the thesis' recorder left it: integer ms, 12 columns, no space in the
/// cloud lines, counts one short of the lines (the last IMU line torn), 12-number origin.
fn thesis_dir(map_dir: &Path) -> std::path::PathBuf {
    let dir = map_dir.join("sequence_1");
    std::fs::create_dir_all(dir.join("clouds")).unwrap();
    for k in 1..=3 {
        let path = dir.join(format!("clouds/cloud_{k}.pcd"));
        write_pcd(path, &cloud(k as f32), Encoding::Ascii).unwrap();
    }
    let w = |name: &str, text: &str| std::fs::write(dir.join(name), text).unwrap();
    w(
        "clouds_data.txt",
        "cloud_1.pcd2\ncloud_2.pcd35\ncloud_3.pcd68\n",
    );
    w("imus_data.txt", THESIS_IMU);
    w("parameters.txt", "Cld_instances: 2\nImu_instances: 3\n");
    w("origin.txt", "1 0 0 0.5\n0 1 0 -0.25\n0 0 1 1.0\n");
    w(
        "imu_calibration.txt",
        &THESIS_IMU[..THESIS_IMU.find("imu_3").unwrap()],
    );
    w("imu_calibration_params.txt", "Imu_instances: 2\n");
    dir
}

#[test]
fn thesis_sequence_reads_with_its_counts() {
    let tmp = tempfile::tempdir().unwrap();
    thesis_dir(tmp.path());
    let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert!(warnings.is_empty(), "{warnings:?}");
    assert_eq!(
        seq.frames.len(),
        2,
        "parameters.txt counts 2 of the 3 clouds"
    );
    assert_eq!(seq.frames[1].t, MonoTime::from_micros(35_000));
    assert_eq!(seq.frames[1].cloud, cloud(2.0));
    assert_eq!(seq.imu.len(), 3, "the torn 4th line is not counted");
    assert_eq!(seq.imu[2].sample.t, MonoTime::from_micros(8_000));
    assert_eq!(
        seq.imu[0].sample.accel,
        Vector3::new(0.0478728, -0.180406, 9.71857)
    );
    assert_eq!(seq.calibration.len(), 2);
    assert_eq!(seq.origin.translation.vector, Vector3::new(0.5, -0.25, 1.0));
    assert!(seq.ground_truth.is_empty());
}

#[test]
fn count_disagreements_are_warnings() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = thesis_dir(tmp.path());
    std::fs::write(
        dir.join("parameters.txt"),
        "Cld_instances: 5\nImu_instances: 1\n",
    )
    .unwrap();
    let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert_eq!((seq.frames.len(), seq.imu.len()), (3, 1));
    assert_eq!(warnings.len(), 2, "{warnings:?}");
    assert!(warnings[0].contains("clouds_data.txt") && warnings[0].contains("counts 5"));
    assert!(warnings[1].contains("imus_data.txt") && warnings[1].contains("using the first 1"));

    // No parameters.txt: every complete line, the torn last IMU line dropped with a warning.
    std::fs::remove_file(dir.join("parameters.txt")).unwrap();
    let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert_eq!((seq.frames.len(), seq.imu.len()), (3, 3));
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("parameters.txt: missing")),
        "{warnings:?}"
    );
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("imus_data.txt:4: unterminated")),
        "{warnings:?}"
    );
}

/// Replaces one file of a valid thesis sequence and returns the read error's message.
fn error_with(name: &str, text: &[u8]) -> String {
    let tmp = tempfile::tempdir().unwrap();
    let dir = thesis_dir(tmp.path());
    std::fs::write(dir.join(name), text).unwrap();
    let e = read_sequence(tmp.path(), 1).unwrap_err();
    e.to_string()
}

#[test]
fn each_malformed_line_class_names_file_and_line() {
    let imu_ok = "imu_1 0 0 0 0 1 0 0 0 0 0 9.8\n";
    let cases: Vec<(&str, String, &str)> = vec![
        (
            "imus_data.txt",
            format!("{imu_ok}imu_2 4 0 0 0 1 0 0 0 0 0\n"),
            "imus_data.txt:2: expected 12 columns",
        ),
        (
            "imus_data.txt",
            format!("{imu_ok}imu_2 4 0 0 0 1 0 0 0 0 0 x\n"),
            "imus_data.txt:2: column 12 (az)",
        ),
        (
            "imus_data.txt",
            format!("{imu_ok}\nimu_2 -4 0 0 0 1 0 0 0 0 0 9.8\n"),
            "imus_data.txt:3: time -4 ms goes backwards",
        ),
        (
            "imus_data.txt",
            format!("{imu_ok}imu_1 4 0 0 0 1 0 0 0 0 0 9.8\n"),
            "imus_data.txt:2: index 1 does not increase",
        ),
        (
            "imus_data.txt",
            format!("{imu_ok}imu_2 4 0 0 0 3 0 0 0 0 0 9.8\n"),
            "imus_data.txt:2: orientation",
        ),
        (
            "clouds_data.txt",
            "cloud_1.pcd 2\ncloud_x.pcd 3\n".into(),
            "clouds_data.txt:2: expected `cloud_<k>.pcd <t_ms>`",
        ),
        (
            "clouds_data.txt",
            "cloud_1.pcd 2 3\n".into(),
            "clouds_data.txt:1: expected",
        ),
        (
            "clouds_data.txt",
            "cloud_1.pcd 2\ncloud_2.pcd abc\n".into(),
            "clouds_data.txt:2: time `abc`",
        ),
        (
            "clouds_data.txt",
            "cloud_1.pcd 2\ncloud_2.pcd 1\n".into(),
            "clouds_data.txt:2: time 1 ms goes backwards",
        ),
        (
            "clouds_data.txt",
            "cloud_2.pcd 2\ncloud_1.pcd 3\n".into(),
            "clouds_data.txt:2: index 1",
        ),
        (
            "clouds_data.txt",
            "cloud_0.pcd 1\ncloud_1.pcd 2\n".into(),
            "clouds_data.txt:1: cloud file",
        ),
        (
            "parameters.txt",
            "Cld_instances: 2\nImu_instances: many\n".into(),
            "parameters.txt:2: expected `Imu_instances: <count>`",
        ),
        (
            "parameters.txt",
            "Cld_instances: 2\n".into(),
            "parameters.txt:2: expected `Imu_instances",
        ),
        (
            "imu_calibration_params.txt",
            "Imu: 2\n".into(),
            "imu_calibration_params.txt:1: expected `Imu_instances",
        ),
        (
            "imu_calibration.txt",
            "imu_1 0 0 0 0 1 0 0 0 0 0 9.8 1 2\n".into(),
            "imu_calibration.txt:1: expected 12 columns",
        ),
        (
            "origin.txt",
            "1 0 0 0\n0 1 0 0\n0 0 1\n".into(),
            "origin.txt:3: origin has 11 numbers",
        ),
        (
            "origin.txt",
            "1 0 0 0\n0 one 0 0\n0 0 1 0\n".into(),
            "origin.txt:2: `one` is not a number",
        ),
        (
            "origin.txt",
            "1 0 0 0\n0 1 0 0\n0 0 -1 0\n".into(),
            "origin.txt:3: origin's 3x3 part is not a rotation",
        ),
        (
            "origin.txt",
            "1 0 0 0 0 1 0 0 0 0 1 0 0 0 1 1".into(),
            "origin.txt:1: origin is a 4x4 matrix",
        ),
    ];
    for (name, text, want) in cases {
        let e = error_with(name, text.as_bytes());
        assert!(
            e.contains(want),
            "{name}: {text:?}\n  got: {e}\n  want: {want}"
        );
        assert!(e.contains("sequence_1"), "{e}");
    }
    let e = error_with(
        "imus_data.txt",
        b"imu_1 0 0 0 0 1 0 0 0 0 0 9.8\n\xff\xfe\n",
    );
    assert!(
        e.contains("imus_data.txt:2: line is not valid UTF-8"),
        "{e}"
    );
}

#[test]
fn broken_cloud_file_names_index_line_and_cloud() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = thesis_dir(tmp.path());
    // Not the last listed cloud: damage, not a recording cut at its end.
    std::fs::write(
        dir.join("clouds/cloud_1.pcd"),
        "VERSION 0.7\nFIELDS x y z\n",
    )
    .unwrap();
    let e = read_sequence(tmp.path(), 1).unwrap_err().to_string();
    assert!(
        e.contains("clouds_data.txt:1: cloud file") && e.contains("cloud_1.pcd"),
        "{e}"
    );
}

/// A recording cut mid-write, as our recorder's writes can leave it: whole lines counted a
/// second behind, a torn last line, a listed cloud missing or short at the very end.
#[test]
fn a_cut_recording_reads_without_its_torn_tail() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = thesis_dir(tmp.path());
    std::fs::write(
        dir.join("parameters.txt"),
        "Cld_instances: 3\nImu_instances: 4\n",
    )
    .unwrap();
    // Torn within the count (parameters.txt written after the line started): dropped with
    // a warning naming file and line.
    let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert_eq!((seq.frames.len(), seq.imu.len()), (3, 3));
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("sequence_1/imus_data.txt:4: unterminated last line dropped")),
        "{warnings:?}"
    );
    // NUL bytes after the torn line (a file extended before its data reached the disk).
    let mut imu = THESIS_IMU.as_bytes().to_vec();
    imu.extend_from_slice(&[0; 300]);
    std::fs::write(dir.join("imus_data.txt"), &imu).unwrap();
    let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert_eq!(seq.imu.len(), 3, "{warnings:?}");
    assert!(warnings
        .iter()
        .any(|w| w.contains("imus_data.txt:4: unterminated")));

    // The last listed cloud is short: dropped with a warning naming index line and file.
    let full = std::fs::read(dir.join("clouds/cloud_3.pcd")).unwrap();
    std::fs::write(dir.join("clouds/cloud_3.pcd"), &full[..full.len() - 20]).unwrap();
    let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert_eq!(seq.frames.len(), 2, "{warnings:?}");
    assert_eq!(seq.frames[1].cloud, cloud(2.0));
    assert!(
        warnings
            .iter()
            .any(|w| w.contains("clouds_data.txt:3: cloud file")
                && w.contains("cloud_3.pcd")
                && w.contains("entry cloud_3 dropped")),
        "{warnings:?}"
    );
    // Missing at the very end (two of them): both dropped, each with a warning.
    std::fs::write(
        dir.join("clouds_data.txt"),
        "cloud_1.pcd2\ncloud_2.pcd35\ncloud_7.pcd68\ncloud_8.pcd 90\n",
    )
    .unwrap();
    std::fs::write(
        dir.join("parameters.txt"),
        "Cld_instances: 4\nImu_instances: 3\n",
    )
    .unwrap();
    let (seq, warnings) = read_sequence_with_warnings(tmp.path(), 1).unwrap();
    assert_eq!(seq.frames.len(), 2, "{warnings:?}");
    for line in [":3: cloud file", ":4: cloud file"] {
        assert!(
            warnings
                .iter()
                .any(|w| w.contains(line) && w.contains("does not exist")),
            "{line} in {warnings:?}"
        );
    }
}

#[test]
fn missing_required_files_name_the_path() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = thesis_dir(tmp.path());
    std::fs::remove_file(dir.join("origin.txt")).unwrap();
    let e = read_sequence(tmp.path(), 1).unwrap_err().to_string();
    assert!(e.contains("sequence_1/origin.txt"), "{e}");
    let e = read_sequence(tmp.path(), 7).unwrap_err().to_string();
    assert!(e.contains("sequence_7/clouds_data.txt"), "{e}");
}

#[test]
fn origin_reads_12_or_16_numbers_and_writes_12() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("origin.txt");
    std::fs::write(&p, "0 -1 0 1\n1 0 0 2\n0 0 1 3\n0 0 0 1\n").unwrap();
    let o = read_origin(&p).unwrap();
    assert_eq!(o.translation.vector, Vector3::new(1.0, 2.0, 3.0));
    assert!((o.rotation.angle() - std::f64::consts::FRAC_PI_2).abs() < 1e-12);
    write_origin(&p, &o).unwrap();
    let text = std::fs::read_to_string(&p).unwrap();
    assert_eq!(text.lines().count(), 3);
    assert_eq!(text.split_ascii_whitespace().count(), 12);
    let back = read_origin(&p).unwrap();
    assert!(maploc_geom::pose::pose_distance(&o, &back).1 < 1e-15);
}

#[test]
fn imu_file_round_trip_and_strict_standalone_read() {
    let tmp = tempfile::tempdir().unwrap();
    let p = tmp.path().join("imus_data.txt");
    let recs: Vec<ImuRecord> = (0..4)
        .map(|i| record(i * 4_000, i as f64, i != 2))
        .collect();
    write_imu_file(&p, &recs).unwrap();
    assert_eq!(read_imu_file(&p).unwrap(), recs);
    std::fs::write(&p, THESIS_IMU).unwrap();
    let e = read_imu_file(&p).unwrap_err().to_string();
    assert!(e.contains("imus_data.txt:4: expected 12 columns"), "{e}");
    let (recs, warnings) = read_imu_file_with_warnings(&p).unwrap();
    assert_eq!(recs.len(), 3);
    assert!(
        warnings[0].contains("imus_data.txt:4: unterminated"),
        "{warnings:?}"
    );
    // A malformed line that is terminated is still an error.
    std::fs::write(&p, format!("{THESIS_IMU}\n")).unwrap();
    let e = read_imu_file_with_warnings(&p).unwrap_err().to_string();
    assert!(e.contains("imus_data.txt:4: expected 12 columns"), "{e}");
}

#[test]
fn cloud_line_forms() {
    assert_eq!(
        parse_cloud_line("cloud_3.pcd1234").unwrap(),
        (3, MonoTime::from_micros(1_234_000))
    );
    assert_eq!(
        parse_cloud_line("cloud_12.pcd 33.367").unwrap(),
        (12, MonoTime::from_micros(33_367))
    );
    assert!(parse_cloud_line("cloud_3.pcd").is_err());
    assert!(parse_cloud_line("cloud_.pcd 1").is_err());
    assert!(parse_cloud_line("image_3.pcd 1").is_err());
}

#[test]
fn map_round_trip() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path().join("new_map");
    let map = PointCloud::from_points(cloud(1.0).points);
    write_map(&dir, &map, Encoding::Binary).unwrap();
    assert_eq!(read_map(&dir).unwrap(), map);
    let e = read_map(tmp.path()).unwrap_err().to_string();
    assert!(e.contains("map.pcd"), "{e}");
}
