//! The depth-image variant of the layout: `clouds/cloud_<k>.png` with `depth_camera.txt`.

use maploc_geom::{ImuRecord, ImuSample, Intrinsics, MonoTime, Pose};
use nalgebra::{UnitQuaternion, Vector3};

use super::*;
use crate::depth_png::{write_depth_png, DepthImage};

fn camera() -> DepthCamera {
    let mut c = DepthCamera::new(
        6,
        4,
        Intrinsics {
            fx: 5.0,
            fy: 4.0,
            cx: 2.5,
            cy: 1.5,
        },
    );
    c.depth_min_m = 0.8;
    c.depth_max_m = 3.5;
    c
}

fn image(seed: u16) -> DepthImage {
    DepthImage {
        width: 6,
        height: 4,
        // 0 (no depth), 500 (too near), 4000 (too far) and valid values in between.
        data: (0..24u16)
            .map(|i| match i % 6 {
                0 => 0,
                1 => 500,
                2 => 4000,
                _ => 800 + 100 * i + seed,
            })
            .collect(),
    }
}

fn write_png_sequence(dir: &Path) -> DepthCamera {
    let mut w = SequenceWriter::create(dir, 1)
        .unwrap()
        .with_zero(MonoTime::ZERO);
    let cam = camera();
    w.write_camera(&cam).unwrap();
    for k in 0..3 {
        let t = MonoTime::from_millis_f64(33.0 * k as f64);
        w.append_depth_frame(t, &image(k as u16)).unwrap();
        w.append_imu(&ImuRecord {
            sample: ImuSample {
                t,
                accel: Vector3::new(0.0, 0.0, 9.81),
                gyro: Vector3::zeros(),
                mag: None,
            },
            orientation: UnitQuaternion::identity(),
        })
        .unwrap();
    }
    w.write_origin(&Pose::identity()).unwrap();
    w.write_calibration(&[]).unwrap();
    w.finish().unwrap();
    cam
}

#[test]
fn png_frames_read_as_organized_cam_clouds_with_nan_outside_the_range() {
    let tmp = tempfile::tempdir().unwrap();
    let cam = write_png_sequence(tmp.path());
    let index = std::fs::read_to_string(tmp.path().join("sequence_1/clouds_data.txt")).unwrap();
    assert!(
        index.starts_with("cloud_1.png 0.000\ncloud_2.png 33.000\n"),
        "{index}"
    );
    let seq = read_sequence(tmp.path(), 1).unwrap();
    assert_eq!(seq.frames.len(), 3);
    let c = &seq.frames[1].cloud;
    assert_eq!((c.width, c.height), (6, 4));
    for (i, p) in c.points.iter().enumerate() {
        let raw = image(1).data[i];
        let (u, v) = ((i % 6) as f32, (i / 6) as f32);
        if !(800..=3500).contains(&raw) {
            assert!(
                p.x.is_nan() && p.y.is_nan() && p.z.is_nan(),
                "pixel {i}: {p:?}"
            );
            continue;
        }
        let z = raw as f32 * 0.001;
        assert!((p.z - z).abs() < 1e-6, "{p:?}");
        assert!((p.x - (u - 2.5) * z / 5.0).abs() < 1e-6, "{p:?}");
        assert!((p.y - (v - 1.5) * z / 4.0).abs() < 1e-6, "{p:?}");
    }
    let index = SequenceIndex::open(tmp.path(), 1).unwrap();
    assert_eq!(index.camera, Some(cam));
    assert!(index.frames.iter().all(|f| f.format == CloudFormat::Png));
}

#[test]
fn png_cloud_lines_parse_with_and_without_the_space() {
    assert_eq!(
        parse_cloud_entry("cloud_3.png 12.5").unwrap(),
        (3, CloudFormat::Png, MonoTime::from_micros(12_500))
    );
    assert_eq!(
        parse_cloud_entry("cloud_4.pcd1").unwrap(),
        (4, CloudFormat::Pcd, MonoTime::from_micros(1_000))
    );
    assert!(parse_cloud_entry("cloud_3.jpg 1").is_err());
    assert!(parse_cloud_entry("cloud_3.pn 1").is_err());
}

#[test]
fn a_png_sequence_without_its_camera_file_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    write_png_sequence(tmp.path());
    std::fs::remove_file(tmp.path().join("sequence_1/depth_camera.txt")).unwrap();
    let e = SequenceIndex::open(tmp.path(), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("clouds_data.txt:1") && e.contains("depth_camera.txt") && e.contains("missing"),
        "{e}"
    );
}

#[test]
fn a_bad_png_frame_is_named_with_its_index_line() {
    let tmp = tempfile::tempdir().unwrap();
    write_png_sequence(tmp.path());
    let bad = tmp.path().join("sequence_1/clouds/cloud_2.png");
    std::fs::write(&bad, b"garbage").unwrap();
    let e = read_sequence(tmp.path(), 1).unwrap_err().to_string();
    assert!(
        e.contains("clouds_data.txt:2")
            && e.contains("cloud_2.png")
            && e.contains("not a readable PNG"),
        "{e}"
    );
}

#[test]
fn a_png_frame_of_another_size_is_refused() {
    let tmp = tempfile::tempdir().unwrap();
    write_png_sequence(tmp.path());
    let bad = tmp.path().join("sequence_1/clouds/cloud_3.png");
    write_depth_png(
        &bad,
        &DepthImage {
            width: 3,
            height: 2,
            data: vec![1000; 6],
        },
    )
    .unwrap();
    let e = read_sequence(tmp.path(), 1).unwrap_err().to_string();
    assert!(
        e.contains("clouds_data.txt:3") && e.contains("3x2") && e.contains("6x4"),
        "{e}"
    );
}

#[test]
fn a_listed_png_that_does_not_exist_is_named() {
    let tmp = tempfile::tempdir().unwrap();
    write_png_sequence(tmp.path());
    std::fs::remove_file(tmp.path().join("sequence_1/clouds/cloud_1.png")).unwrap();
    let e = SequenceIndex::open(tmp.path(), 1)
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("cloud_1.png") && e.contains("does not exist"),
        "{e}"
    );
}
