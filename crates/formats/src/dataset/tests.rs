//! Each layout on a small folder of its own shape (made here: the 7-Scenes and TUM data stay
//! out of the repository) and on the Redwood fixture; every error names its file and line.

use std::path::{Path, PathBuf};

use maploc_geom::pose::{pose_distance, to_rows_3x4};
use maploc_geom::{MonoTime, Pose};
use nalgebra::{Translation3, UnitQuaternion};

use super::*;
use crate::depth_png::{write_depth_png, DepthImage};

fn fixture(rel: &str) -> PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures")
        .join(rel)
}

fn pose(k: u64) -> Pose {
    Pose::from_parts(
        Translation3::new(0.01 * k as f64, 0.5, -0.2),
        UnitQuaternion::from_euler_angles(0.1, 0.02 * k as f64, -0.3),
    )
}

fn matrix_text(p: &Pose) -> String {
    let m = to_rows_3x4(p);
    format!(
        "{} {} {} {}\n{} {} {} {}\n{} {} {} {}\n0 0 0 1\n",
        m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11]
    )
}

fn depth(value: u16) -> DepthImage {
    DepthImage {
        width: 4,
        height: 3,
        data: vec![
            value, 0, 1500, 2000, 65535, 1000, 1000, 1000, 1000, 1000, 1000, 1000,
        ],
    }
}

fn seven_scenes(dir: &Path, ids: &[u64]) {
    for &k in ids {
        write_depth_png(dir.join(format!("frame-{k:06}.depth.png")), &depth(1200)).unwrap();
        std::fs::write(
            dir.join(format!("frame-{k:06}.pose.txt")),
            matrix_text(&pose(k)),
        )
        .unwrap();
    }
}

fn assert_err(e: DatasetError, parts: &[&str]) {
    let e = e.to_string();
    for p in parts {
        assert!(e.contains(p), "`{p}` not in: {e}");
    }
}

#[test]
fn seven_scenes_frames_are_numbered_timed_posed_and_65535_is_no_depth() {
    let tmp = tempfile::tempdir().unwrap();
    seven_scenes(tmp.path(), &[0, 1, 2, 3, 4, 5]);
    assert_eq!(Layout::detect(tmp.path()).unwrap(), Layout::SevenScenes);
    let mut d = open(tmp.path(), Layout::SevenScenes).unwrap();
    assert_eq!(d.frames.len(), 6);
    assert_eq!(d.intrinsics.fx, 585.0);
    assert_eq!(d.frames[3].t, MonoTime::from_secs_f64(0.1));
    let (dt, dr) = pose_distance(&d.frames[3].t_world_cam, &pose(3));
    assert!(dt < 1e-12 && dr < 1e-12);
    let mut image = DepthImage::default();
    d.read_depth(0, &mut image).unwrap();
    assert_eq!(image.data[4], 0, "65535 means no depth");
    assert_eq!(image.data[0], 1200);
    d.select(Some(1), Some(4), 2);
    let ids: Vec<u64> = d.frames.iter().map(|f| f.id).collect();
    assert_eq!(ids, [1, 3]);
}

#[test]
fn seven_scenes_without_a_pose_file_names_it() {
    let tmp = tempfile::tempdir().unwrap();
    seven_scenes(tmp.path(), &[0, 1]);
    std::fs::remove_file(tmp.path().join("frame-000001.pose.txt")).unwrap();
    assert_err(
        open(tmp.path(), Layout::SevenScenes).unwrap_err(),
        &["frame-000001.pose.txt", "missing"],
    );
    std::fs::write(
        tmp.path().join("frame-000001.pose.txt"),
        "1 0 0 0\n0 1 0 0\n0 0 1 x\n",
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::SevenScenes).unwrap_err(),
        &["frame-000001.pose.txt:3", "`x` is not a finite number"],
    );
    std::fs::write(
        tmp.path().join("frame-000001.pose.txt"),
        "2 0 0 0\n0 1 0 0\n0 0 1 0\n0 0 0 1",
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::SevenScenes).unwrap_err(),
        &["frame-000001.pose.txt:4", "not a rotation"],
    );
}

#[test]
fn a_bad_depth_image_names_the_frame_and_file() {
    let tmp = tempfile::tempdir().unwrap();
    seven_scenes(tmp.path(), &[0, 1]);
    std::fs::write(tmp.path().join("frame-000001.depth.png"), "no png").unwrap();
    let d = open(tmp.path(), Layout::SevenScenes).unwrap();
    let e = d.read_depth(1, &mut DepthImage::default()).unwrap_err();
    assert_err(
        e,
        &["frame 1", "frame-000001.depth.png", "not a readable PNG"],
    );
}

fn split(dir: &Path) {
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    std::fs::create_dir_all(dir.join("pose")).unwrap();
    for k in [100, 105, 110] {
        write_depth_png(
            dir.join(format!("depth/frame-{k:06}.depth.png")),
            &depth(900),
        )
        .unwrap();
        std::fs::write(
            dir.join(format!("pose/frame-{k:06}.pose.txt")),
            matrix_text(&pose(k)),
        )
        .unwrap();
    }
    std::fs::write(
        dir.join("camera-intrinsics.txt"),
        "5.85e+02 0 3.2e+02\n0 5.85e+02 2.4e+02\n0 0 1\n",
    )
    .unwrap();
    std::fs::write(dir.join("gravity-direction.txt"), "0\n2\n0\n").unwrap();
}

#[test]
fn the_split_layout_reads_its_intrinsics_gravity_and_frame_times() {
    let tmp = tempfile::tempdir().unwrap();
    split(tmp.path());
    assert_eq!(Layout::detect(tmp.path()).unwrap(), Layout::Split);
    let d = open(tmp.path(), Layout::Split).unwrap();
    assert_eq!(
        d.frames.iter().map(|f| f.id).collect::<Vec<_>>(),
        [100, 105, 110]
    );
    assert_eq!(d.frames[1].t, MonoTime::from_secs_f64(105.0 / 30.0));
    assert_eq!(
        (d.intrinsics.fx, d.intrinsics.cx, d.intrinsics.cy),
        (585.0, 320.0, 240.0)
    );
    assert_eq!(d.gravity_world.as_ref().unwrap().0, nalgebra::Vector3::y());
    assert_eq!(d.invalid, None);

    std::fs::write(
        tmp.path().join("camera-intrinsics.txt"),
        "585 0 320\n0 585 240\n",
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::Split).unwrap_err(),
        &["camera-intrinsics.txt", "3x3 intrinsic matrix", "6 numbers"],
    );
    split(tmp.path());
    std::fs::write(tmp.path().join("gravity-direction.txt"), "0 0 0").unwrap();
    assert_err(
        open(tmp.path(), Layout::Split).unwrap_err(),
        &["gravity-direction.txt", "not all 0"],
    );
}

fn tum(dir: &Path) {
    std::fs::create_dir_all(dir.join("depth")).unwrap();
    let mut index = String::from("# depth maps\n# file: 'x.bag'\n# timestamp filename\n");
    for k in 0..4 {
        let t = 1305031102.0 + k as f64 / 30.0;
        write_depth_png(dir.join(format!("depth/{t:.6}.png")), &depth(5000)).unwrap();
        index.push_str(&format!("{t:.6} depth/{t:.6}.png\n"));
    }
    std::fs::write(dir.join("depth.txt"), index).unwrap();
    // Ground truth at 100 Hz over the first three frames only.
    let mut gt = String::from("# ground truth trajectory\n");
    for k in 0..=8 {
        let t = 1305031102.0 + k as f64 / 100.0;
        gt.push_str(&format!("{t:.4} {} 0.5 1.0 0 0 0 1\n", k as f64 * 0.01));
    }
    std::fs::write(dir.join("groundtruth.txt"), gt).unwrap();
    std::fs::write(
        dir.join("accelerometer.txt"),
        "# accelerometer data\n1305031102.0 -0.1 -9.7 -1.2\n1305031102.1 -0.1 -9.8 -1.1\n",
    )
    .unwrap();
}

#[test]
fn tum_interpolates_ground_truth_at_depth_stamps_and_skips_frames_without() {
    let tmp = tempfile::tempdir().unwrap();
    tum(tmp.path());
    assert_eq!(Layout::detect(tmp.path()).unwrap(), Layout::Tum);
    let d = open(tmp.path(), Layout::Tum).unwrap();
    // Frame 3 (t0 + 0.1 s) comes after the last pose (t0 + 0.08 s): no pose follows it, so it
    // is left out rather than extrapolated.
    assert_eq!(d.frames.iter().map(|f| f.id).collect::<Vec<_>>(), [0, 1, 2]);
    let x = d.frames[1].t_world_cam.translation.x;
    assert!((x - 1.0 / 30.0).abs() < 1e-4, "{x}");
    assert_eq!(d.depth_unit_m, 1.0 / 5000.0);
    assert_eq!(d.accelerometer.len(), 2);
    assert_eq!(d.accelerometer[1].1.y, -9.8);

    std::fs::write(
        tmp.path().join("accelerometer.txt"),
        "1305031102.0 -0.1 -9.7\n",
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::Tum).unwrap_err(),
        &["accelerometer.txt:1", "<timestamp s> ax ay az"],
    );
    tum(tmp.path());
    let index = std::fs::read_to_string(tmp.path().join("depth.txt")).unwrap();
    std::fs::write(
        tmp.path().join("depth.txt"),
        index.replace("depth/1305031102.000000.png", "depth/gone.png"),
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::Tum).unwrap_err(),
        &["depth.txt:4", "gone.png", "does not exist"],
    );
    std::fs::write(tmp.path().join("depth.txt"), "abc depth/x.png\n").unwrap();
    assert_err(
        open(tmp.path(), Layout::Tum).unwrap_err(),
        &["depth.txt:1", "<timestamp s>"],
    );
    std::fs::remove_file(tmp.path().join("groundtruth.txt")).unwrap();
    assert_err(
        open(tmp.path(), Layout::Tum).unwrap_err(),
        &["groundtruth.txt", "missing"],
    );
}

#[test]
fn redwood_fixture_reads_its_five_posed_frames() {
    let dir = fixture("redwood_livingroom");
    assert_eq!(Layout::detect(&dir).unwrap(), Layout::Redwood);
    let d = open(&dir, Layout::Redwood).unwrap();
    assert_eq!(d.frames.len(), 5);
    assert_eq!(
        (d.intrinsics.fx, d.intrinsics.cx, d.intrinsics.cy),
        (525.0, 319.5, 239.5)
    );
    assert!((d.frames[4].t_world_cam.translation.z - 2.1203973483573484).abs() < 1e-12);
    assert!(d.frames[4].depth.ends_with("depth/00004.png"));
}

#[test]
fn redwood_log_errors_name_the_line() {
    let tmp = tempfile::tempdir().unwrap();
    let src = fixture("redwood_livingroom");
    std::fs::create_dir_all(tmp.path().join("depth")).unwrap();
    for f in [
        "camera_primesense.json",
        "depth/00000.png",
        "depth/00001.png",
    ] {
        std::fs::copy(src.join(f), tmp.path().join(f)).unwrap();
    }
    let log: String = std::fs::read_to_string(src.join("trajectory.log"))
        .unwrap()
        .lines()
        .take(10)
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(tmp.path().join("trajectory.log"), &log).unwrap();
    assert_eq!(open(tmp.path(), Layout::Redwood).unwrap().frames.len(), 2);
    std::fs::write(
        tmp.path().join("trajectory.log"),
        log.replacen("1 1 2", "one 1 2", 1),
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::Redwood).unwrap_err(),
        &["trajectory.log:6", "`one`"],
    );
    let lines: Vec<&str> = log.lines().collect();
    std::fs::write(tmp.path().join("trajectory.log"), lines[..9].join("\n")).unwrap();
    assert_err(
        open(tmp.path(), Layout::Redwood).unwrap_err(),
        &["trajectory.log:9", "multiple of 5"],
    );
    std::fs::write(
        tmp.path().join("trajectory.log"),
        log.replacen("1 1 2", "7 7 8", 1),
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::Redwood).unwrap_err(),
        &["trajectory.log:6", "00007.png", "does not exist"],
    );
    std::fs::write(
        tmp.path().join("camera_primesense.json"),
        "{\"width\": 640}",
    )
    .unwrap();
    assert_err(
        open(tmp.path(), Layout::Redwood).unwrap_err(),
        &["camera_primesense.json", "intrinsic_matrix"],
    );
}

#[test]
fn an_unknown_or_ambiguous_folder_asks_for_the_layout() {
    let tmp = tempfile::tempdir().unwrap();
    assert_err(
        Layout::detect(tmp.path()).unwrap_err(),
        &["cannot tell the layout", "--layout"],
    );
    std::fs::write(tmp.path().join("depth.txt"), "").unwrap();
    std::fs::write(tmp.path().join("trajectory.log"), "").unwrap();
    assert_err(
        Layout::detect(tmp.path()).unwrap_err(),
        &["tum and redwood"],
    );
    assert_err(
        open(&tmp.path().join("nope"), Layout::Tum).unwrap_err(),
        &["nope", "missing"],
    );
    assert_err(
        open(tmp.path(), Layout::Redwood).unwrap_err(),
        &["camera_primesense.json"],
    );
}
