//! `maploc import` and `maploc map build` as a user runs them: each dataset layout imported
//! (7-Scenes, the split and TUM from small folders the tests make — their data never enters the
//! repository — and the Redwood fixture), a map built from the simulator's frames checked
//! against its true surfaces, and the Redwood check: frame 4 registered to a map built from
//! frames 0-3 lands on its logged pose.

use std::path::Path;

use maploc_cloud::filters::{remove_nan, VoxelGrid};
use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_e2e::{fixture, maploc, stderr_failed, stdout_ok};
use maploc_formats::depth_png::{read_depth_png, write_depth_png, DepthImage};
use maploc_formats::pcd::{read_pcd, write_pcd, Encoding};
use maploc_formats::sequence::{read_sequence, DepthCamera, SequenceIndex};
use maploc_geom::pose::{pose_distance, to_rows_3x4};
use maploc_geom::{DepthFrame, Extrinsic, Intrinsics, MonoTime, PointCloud, Pose};
use maploc_register::{Icp, IcpParams, MapIndex, MapIndexParams};
use nalgebra::{Translation3, UnitQuaternion, Vector3};

fn path(p: &Path) -> &str {
    p.to_str().unwrap()
}

fn t_imu_cam() -> Pose {
    Extrinsic::default().pose().unwrap()
}

fn redwood() -> String {
    fixture("redwood_livingroom").display().to_string()
}

/// The Redwood world has y up: its cameras' +y (optical down) is WORLD -y.
const REDWOOD_GRAVITY: &str = "0,-1,0";

#[test]
fn redwood_frame_4_registers_to_a_map_built_from_frames_0_to_3_at_its_logged_pose() {
    let tmp = tempfile::tempdir().unwrap();
    let map_path = tmp.path().join("map.pcd");
    let gravity = format!("--gravity={REDWOOD_GRAVITY}");
    let built = stdout_ok(&maploc(&[
        "map",
        "build",
        path(&map_path),
        "--dataset",
        &redwood(),
        "--last",
        "3",
        &gravity,
    ]));
    assert!(built.contains("fused 4 frames"), "{built}");
    assert!(tmp.path().join("map.pcd.prepared.toml").is_file());
    let imported = stdout_ok(&maploc(&[
        "import",
        &redwood(),
        path(tmp.path()),
        "--first",
        "3",
        "--last",
        "4",
        &gravity,
    ]));
    assert!(
        imported.contains("imported 2 frames (redwood 3..4)"),
        "{imported}"
    );

    let map = read_pcd(&map_path).unwrap();
    let mut index = SequenceIndex::open(tmp.path(), 1).unwrap();
    let logged = index.ground_truth[1].pose * t_imu_cam();
    let mut frame = PointCloud::new();
    index.load_frame(1, &mut frame).unwrap();
    assert_eq!((frame.width, frame.height), (640, 480));
    // As `maploc register --voxel 0.02` does: NaN out, a voxel grid, point-to-plane ICP.
    let mut finite = PointCloud::new();
    remove_nan(&frame, &mut finite);
    let mut source = PointCloud::new();
    VoxelGrid::new(0.02).apply(&finite, &mut source);
    let params = IcpParams {
        max_correction: None,
        min_inlier_ratio: 0.0,
        ..IcpParams::default()
    };
    let index = MapIndex::build(&map, &MapIndexParams::default()).unwrap();
    // Started 3 cm and 2 deg off the logged pose.
    let start = logged
        * Pose::from_parts(
            Translation3::new(0.02, -0.015, 0.015),
            UnitQuaternion::from_euler_angles(0.02, -0.02, 0.02),
        );
    let r = Icp::new(params)
        .unwrap()
        .align(&index, &source, &start)
        .unwrap();
    let (dt, dr) = pose_distance(&r.transform, &logged);
    println!(
        "redwood frame 4: {:.2} mm / {:.3} deg from its logged pose ({} map points, inliers {:.1} %, RMSE {:.1} mm)",
        dt * 1e3,
        dr.to_degrees(),
        map.len(),
        r.inlier_ratio * 100.0,
        r.inlier_rmse * 1e3
    );
    assert!(
        dt < 0.01 && dr.to_degrees() < 0.5,
        "{dt} m {} deg",
        dr.to_degrees()
    );

    // The imported sequence replays against the built map.
    let out = stdout_ok(&maploc(&["replay", path(tmp.path()), "-s", "1"]));
    assert!(out.contains("frames: 2 total"), "{out}");
}

#[test]
fn a_map_built_from_the_simulators_frames_lies_on_its_true_surfaces() {
    let cfg = maploc_sim::SimConfig::small(maploc_sim::TrajectoryKind::Figure8, 3.0);
    assert_eq!(
        cfg.rig().t_imu_cam,
        Extrinsic::default(),
        "map build uses the default rig"
    );
    let sim = maploc_sim::simulate(&cfg).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    maploc_formats::sequence::write_sequence(tmp.path(), 1, &sim.sequence).unwrap();
    let map_path = tmp.path().join("built.pcd");
    let seq = tmp.path().join("sequence_1");
    let out = stdout_ok(&maploc(&[
        "map",
        "build",
        path(&map_path),
        "--sequence",
        path(&seq),
    ]));
    assert!(
        out.contains(&format!("fused {} frames", sim.sequence.frames.len())),
        "{out}"
    );
    let map = read_pcd(&map_path).unwrap();
    let world_from_map = sim.t_map_world.inverse();
    let mut d: Vec<f64> = map
        .points
        .iter()
        .map(|p| {
            let w = world_from_map * nalgebra::Point3::new(p.x as f64, p.y as f64, p.z as f64);
            sim.scene.clearance(&w.coords).abs()
        })
        .collect();
    d.sort_by(f64::total_cmp);
    let median = d[d.len() / 2];
    println!(
        "simulator: {} map points, median distance to the true surfaces {:.2} mm, 90th percentile {:.2} mm",
        map.len(),
        median * 1e3,
        d[d.len() * 9 / 10] * 1e3
    );
    assert!(map.len() > 1000 && median <= 0.005, "{median}");
}

fn pose(k: u64) -> Pose {
    Pose::from_parts(
        Translation3::new(0.02 * k as f64, 0.01 * k as f64, 0.0),
        UnitQuaternion::from_euler_angles(0.0, 0.01 * k as f64, 0.0),
    )
}

fn matrix_text(p: &Pose) -> String {
    let m = to_rows_3x4(p);
    format!(
        "{} {} {} {}\n{} {} {} {}\n{} {} {} {}\n0 0 0 1\n",
        m[0], m[1], m[2], m[3], m[4], m[5], m[6], m[7], m[8], m[9], m[10], m[11]
    )
}

/// A small depth image: a slanted plane at 1-2 m in mm, a few invalid pixels.
fn depth_mm(invalid: u16) -> DepthImage {
    let (w, h) = (16u32, 12u32);
    let data = (0..w * h)
        .map(|i| {
            if i % 17 == 0 {
                invalid
            } else {
                1000 + (i % w) as u16 * 40
            }
        })
        .collect();
    DepthImage {
        width: w,
        height: h,
        data,
    }
}

fn seven_scenes(dir: &Path, frames: u64) {
    std::fs::create_dir_all(dir).unwrap();
    for k in 0..frames {
        write_depth_png(
            dir.join(format!("frame-{k:06}.depth.png")),
            &depth_mm(65535),
        )
        .unwrap();
        std::fs::write(
            dir.join(format!("frame-{k:06}.pose.txt")),
            matrix_text(&pose(k)),
        )
        .unwrap();
    }
}

/// What every imported sequence holds, whatever its layout.
fn check_sequence(map_dir: &Path, frames: usize, fx: f64) -> maploc_geom::Sequence {
    let seq = read_sequence(map_dir, 1).unwrap();
    assert_eq!(seq.frames.len(), frames);
    assert_eq!(seq.ground_truth.len(), frames);
    assert_eq!(seq.frames[0].t, MonoTime::ZERO);
    assert_eq!(seq.origin, seq.ground_truth[0].pose);
    assert!(!seq.calibration.is_empty() && seq.imu.len() > frames);
    let dir = map_dir.join("sequence_1");
    let readme = std::fs::read_to_string(dir.join("README.md")).unwrap();
    assert!(
        readme.contains("SYNTHETIC") && readme.contains("PhidgetSpatial"),
        "{readme}"
    );
    let cam = DepthCamera::read(dir.join("depth_camera.txt")).unwrap();
    assert_eq!(cam.intrinsics.fx, fx);
    // Gravity of the rest recording, through the origin, points down MAP -z: MAP is level.
    let f = seq
        .calibration
        .iter()
        .map(|r| r.sample.accel)
        .sum::<Vector3<f64>>()
        / seq.calibration.len() as f64;
    let down = -(seq.origin.rotation * f).normalize();
    assert!((down - -Vector3::z()).norm() < 0.02, "{down:?}");
    seq
}

#[test]
fn seven_scenes_imports_with_65535_as_no_depth_and_a_given_gravity() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("redkitchen/seq-01");
    seven_scenes(&data, 12);
    let out = tmp.path().join("out");
    let printed = stdout_ok(&maploc(&[
        "import",
        path(&data),
        path(&out),
        "--first",
        "2",
        "--step",
        "3",
        "--gravity",
        "0,1,0",
    ]));
    assert!(
        printed.contains("imported 4 frames (7scenes 2..11)"),
        "{printed}"
    );
    let seq = check_sequence(&out, 4, 585.0);
    // Frame ids 2, 5, 8, 11 at 30 Hz, timed from the first.
    assert_eq!(seq.frames[1].t, MonoTime::from_secs_f64(0.1));
    // 65535 pixels became NaN points; depth range 0.8-3.5 m kept the rest.
    let c = &seq.frames[0].cloud;
    assert!(c.points[0].x.is_nan() && c.points[17].z.is_nan());
    assert!((c.points[1].z - 1.04).abs() < 1e-6);
    // Gravity along the cameras' +y (world +y here): the start camera's down is MAP -z.
    let t_map_cam0 = seq.origin * t_imu_cam();
    let down = t_map_cam0.rotation * Vector3::y();
    assert!((down - -Vector3::z()).norm() < 1e-9, "{down:?}");
}

#[test]
fn seven_scenes_without_a_gravity_direction_asks_for_one() {
    let tmp = tempfile::tempdir().unwrap();
    seven_scenes(tmp.path(), 3);
    let e = stderr_failed(&maploc(&[
        "import",
        path(tmp.path()),
        path(&tmp.path().join("o")),
    ]));
    assert!(
        e.contains("no gravity direction") && e.contains("--gravity"),
        "{e}"
    );
    let e = stderr_failed(&maploc(&[
        "import",
        path(tmp.path()),
        path(&tmp.path().join("o")),
        "--first",
        "2",
        "--gravity",
        "0,1,0",
    ]));
    assert!(e.contains("at least 2"), "{e}");
    let e = stderr_failed(&maploc(&[
        "import",
        path(tmp.path()),
        path(&tmp.path().join("o")),
        "--gravity",
        "0,0,0",
    ]));
    assert!(e.contains("not all zero"), "{e}");
}

#[test]
fn the_split_layout_imports_with_its_gravity_direction() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("split");
    std::fs::create_dir_all(data.join("depth")).unwrap();
    std::fs::create_dir_all(data.join("pose")).unwrap();
    for k in [100u64, 105, 110, 115] {
        write_depth_png(
            data.join(format!("depth/frame-{k:06}.depth.png")),
            &depth_mm(0),
        )
        .unwrap();
        std::fs::write(
            data.join(format!("pose/frame-{k:06}.pose.txt")),
            matrix_text(&pose(k - 100)),
        )
        .unwrap();
    }
    std::fs::write(
        data.join("camera-intrinsics.txt"),
        "585 0 320\n0 585 240\n0 0 1\n",
    )
    .unwrap();
    // A tilted world: gravity 30 deg off its -z.
    let g = Vector3::new(0.0, -0.5, -(0.75f64).sqrt());
    std::fs::write(
        data.join("gravity-direction.txt"),
        format!("{}\n{}\n{}\n", g.x, g.y, g.z),
    )
    .unwrap();
    let out = tmp.path().join("out");
    let printed = stdout_ok(&maploc(&["import", path(&data), path(&out)]));
    assert!(
        printed.contains("gravity-direction.txt (turned 30.0 deg)"),
        "{printed}"
    );
    let seq = check_sequence(&out, 4, 585.0);
    assert_eq!(seq.frames[3].t, MonoTime::from_secs_f64(0.5));
}

#[test]
fn tum_imports_with_gravity_from_its_accelerometer() {
    let tmp = tempfile::tempdir().unwrap();
    let data = tmp.path().join("rgbd_dataset_freiburg1_xyz");
    std::fs::create_dir_all(data.join("depth")).unwrap();
    let t0 = 1305031102.0;
    let mut index = String::from("# depth maps\n");
    for k in 0..6 {
        let t = t0 + k as f64 / 30.0;
        // TUM units: 5000 per metre.
        let mut d = depth_mm(0);
        d.data.iter_mut().for_each(|v| *v *= 5);
        write_depth_png(data.join(format!("depth/{t:.6}.png")), &d).unwrap();
        index.push_str(&format!("{t:.6} depth/{t:.6}.png\n"));
    }
    std::fs::write(data.join("depth.txt"), index).unwrap();
    let mut gt = String::from("# ground truth\n");
    for k in 0..=30 {
        let t = t0 - 0.05 + k as f64 / 100.0;
        gt.push_str(&format!("{t:.4} {} 0 1 0 0 0 1\n", 0.1 * k as f64 / 30.0));
    }
    std::fs::write(data.join("groundtruth.txt"), gt).unwrap();
    // The Kinect held level reads the specific force up, along its optical -y.
    let mut acc = String::from("# accelerometer\n");
    for k in 0..20 {
        acc.push_str(&format!("{:.4} 0.0 -9.8 0.0\n", t0 + k as f64 / 100.0));
    }
    std::fs::write(data.join("accelerometer.txt"), acc).unwrap();
    let out = tmp.path().join("out");
    let printed = stdout_ok(&maploc(&[
        "import",
        path(&data),
        path(&out),
        "--layout",
        "tum",
    ]));
    assert!(
        printed.contains("accelerometer.txt (17 samples"),
        "{printed}"
    );
    let seq = check_sequence(&out, 6, 525.0);
    let c = &seq.frames[0].cloud;
    assert!((c.points[1].z - 1.04).abs() < 1e-6, "{:?}", c.points[1]);
    let down = (seq.origin * t_imu_cam()).rotation * Vector3::y();
    assert!((down - -Vector3::z()).norm() < 1e-9, "{down:?}");
}

#[test]
fn a_png_cloud_sequence_reads_back_as_the_pcd_of_the_projected_frame() {
    let tmp = tempfile::tempdir().unwrap();
    let gravity = format!("--gravity={REDWOOD_GRAVITY}");
    stdout_ok(&maploc(&[
        "import",
        &redwood(),
        path(tmp.path()),
        "--last",
        "1",
        &gravity,
    ]));
    let from_png = read_sequence(tmp.path(), 1).unwrap();
    // The same frame as a recorder projects it (default [camera.depth_range]) and writes it.
    let raw = read_depth_png(fixture("redwood_livingroom/depth/00001.png")).unwrap();
    let frame = DepthFrame {
        t: MonoTime::ZERO,
        width: raw.width,
        height: raw.height,
        data: raw.data,
        scale_m: 0.001,
        intrinsics: Intrinsics {
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
        },
    };
    let mut projected = PointCloud::new();
    project_depth(&frame, &DepthRange::default(), &mut projected);
    let pcd = tmp.path().join("frame.pcd");
    write_pcd(&pcd, &projected, Encoding::BinaryCompressed).unwrap();
    let from_pcd = read_pcd(&pcd).unwrap();
    let png = &from_png.frames[1].cloud;
    assert_eq!((png.width, png.height), (from_pcd.width, from_pcd.height));
    let bits = |c: &PointCloud| -> Vec<[u32; 3]> {
        c.points
            .iter()
            .map(|p| [p.x.to_bits(), p.y.to_bits(), p.z.to_bits()])
            .collect()
    };
    assert_eq!(bits(png), bits(&from_pcd));
    assert!(png.count_finite() > 200_000);
}

#[test]
fn map_build_and_import_errors_name_what_is_wrong() {
    let tmp = tempfile::tempdir().unwrap();
    let e = stderr_failed(&maploc(&[
        "import",
        path(tmp.path()),
        path(&tmp.path().join("o")),
    ]));
    assert!(
        e.contains("cannot tell the layout") && e.contains(path(tmp.path())),
        "{e}"
    );
    let e = stderr_failed(&maploc(&[
        "map",
        "build",
        path(&tmp.path().join("m.pcd")),
        "--sequence",
        path(tmp.path()),
    ]));
    assert!(e.contains("clouds_data.txt"), "{e}");
    let e = stderr_failed(&maploc(&[
        "map",
        "build",
        "m.pcd",
        "--sequence",
        path(tmp.path()),
        "--first",
        "3",
    ]));
    assert!(
        e.contains("--first") && e.contains("cannot be used with"),
        "{e}"
    );
    let e = stderr_failed(&maploc(&[
        "map",
        "build",
        path(&tmp.path().join("m.pcd")),
        "--dataset",
        &redwood(),
        "--gravity",
        REDWOOD_GRAVITY,
        "--voxel",
        "0",
    ]));
    assert!(e.contains("--voxel 0"), "{e}");
    // A sequence whose frames the trajectory does not cover.
    let build_with_trajectory = |trajectory: &std::path::Path| {
        stderr_failed(&maploc(&[
            "map",
            "build",
            path(&tmp.path().join("m.pcd")),
            "--sequence",
            path(&tmp.path().join("sequence_1")),
            "--trajectory",
            path(trajectory),
        ]))
    };
    let cfg = maploc_sim::SimConfig::small(maploc_sim::TrajectoryKind::Figure8, 0.5);
    let sim = maploc_sim::simulate(&cfg).unwrap();
    maploc_formats::sequence::write_sequence(tmp.path(), 1, &sim.sequence).unwrap();
    let late = tmp.path().join("late.txt");
    std::fs::write(&late, "100 0 0 0 0 0 0 1\n101 0 0 0 0 0 0 1\n").unwrap();
    let e = build_with_trajectory(&late);
    assert!(
        e.contains("late.txt") && e.contains("none of the sequence's"),
        "{e}"
    );
    std::fs::write(&late, "100 0 0 0 0 0 0\n").unwrap();
    let e = build_with_trajectory(&late);
    assert!(e.contains("late.txt:1"), "{e}");
}

#[test]
fn a_map_built_from_an_imported_sequence_equals_the_one_built_from_its_dataset() {
    let tmp = tempfile::tempdir().unwrap();
    let gravity = format!("--gravity={REDWOOD_GRAVITY}");
    let from_dataset = tmp.path().join("dataset.pcd");
    stdout_ok(&maploc(&[
        "map",
        "build",
        path(&from_dataset),
        "--dataset",
        &redwood(),
        &gravity,
    ]));
    stdout_ok(&maploc(&["import", &redwood(), path(tmp.path()), &gravity]));
    let from_sequence = tmp.path().join("sequence.pcd");
    let seq = tmp.path().join("sequence_1");
    stdout_ok(&maploc(&[
        "map",
        "build",
        path(&from_sequence),
        "--sequence",
        path(&seq),
    ]));
    let (a, b) = (
        read_pcd(&from_dataset).unwrap(),
        read_pcd(&from_sequence).unwrap(),
    );
    // Same frames and poses (through t_map_imu and back, ~1e-16): the same voxels, to rounding.
    assert!(
        a.len().abs_diff(b.len()) <= a.len() / 1000,
        "{} vs {}",
        a.len(),
        b.len()
    );
    let close = a
        .points
        .iter()
        .zip(&b.points)
        .filter(|(p, q)| (*p - *q).norm() < 1e-4)
        .count();
    assert!(close >= a.len() * 99 / 100, "{close} of {}", a.len());
}

#[test]
fn import_refuses_to_overwrite_a_sequence() {
    let tmp = tempfile::tempdir().unwrap();
    let gravity = format!("--gravity={REDWOOD_GRAVITY}");
    stdout_ok(&maploc(&["import", &redwood(), path(tmp.path()), &gravity]));
    let e = stderr_failed(&maploc(&["import", &redwood(), path(tmp.path()), &gravity]));
    assert!(
        e.contains("clouds_data.txt") && e.contains("already exists"),
        "{e}"
    );
    stdout_ok(&maploc(&[
        "import",
        &redwood(),
        path(tmp.path()),
        &gravity,
        "-s",
        "2",
    ]));
    assert!(tmp.path().join("sequence_2/parameters.txt").is_file());
}

#[test]
fn map_build_writes_normals_when_asked() {
    let tmp = tempfile::tempdir().unwrap();
    let gravity = format!("--gravity={REDWOOD_GRAVITY}");
    let (plain, with) = (tmp.path().join("plain.pcd"), tmp.path().join("normals.pcd"));
    let data = redwood();
    for (p, extra) in [(&plain, None), (&with, Some("--normals"))] {
        let mut a = vec!["map", "build", path(p), "--dataset", &data, &gravity];
        a.extend(extra);
        stdout_ok(&maploc(&a));
    }
    let bytes = std::fs::read(&with).unwrap();
    let header = String::from_utf8_lossy(&bytes[..300]);
    assert!(
        header.contains("FIELDS x y z normal_x normal_y normal_z"),
        "{header}"
    );
    assert_eq!(
        read_pcd(&with).unwrap().points,
        read_pcd(&plain).unwrap().points
    );
    // replay's loader takes the map as is: its sidecar matches the file with normals.
    let sidecar = std::fs::read_to_string(tmp.path().join("normals.pcd.prepared.toml")).unwrap();
    assert!(
        sidecar.contains(&format!("map_bytes = {}", bytes.len())),
        "{sidecar}"
    );
}
