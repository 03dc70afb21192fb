//! Depth projection on real and independently rendered frames: the TUM Kinect frame and the
//! Redwood living-room frames with their ground-truth poses (fixtures under
//! `tests/fixtures/`, each with its README and licence).

use std::path::PathBuf;

use kiddo::immutable::float::kdtree::ImmutableKdTree;
use kiddo::SquaredEuclidean;
use maploc_cloud::filters::{remove_nan, VoxelGrid};
use maploc_cloud::projection::{project_depth, transform_into, DepthRange};
use maploc_geom::cloud::is_finite;
use maploc_geom::{DepthFrame, Intrinsics, MonoTime, PointCloud};
use nalgebra::{Isometry3, Matrix3, Matrix4, Rotation3, Translation3, UnitQuaternion};

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures")
        .join(rel)
}

/// A 16-bit grey PNG as row-major u16 (PNG stores big-endian samples).
fn read_depth_png(rel: &str) -> (u32, u32, Vec<u16>) {
    let path = fixture(rel);
    let file = std::fs::File::open(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let mut reader = png::Decoder::new(file).read_info().unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(info.bit_depth, png::BitDepth::Sixteen, "{rel}");
    assert_eq!(info.color_type, png::ColorType::Grayscale, "{rel}");
    let data = buf[..info.buffer_size()]
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    (info.width, info.height, data)
}

/// Kinect / PrimeSense intrinsics of both datasets (TUM's "ROS default" and Redwood's
/// `camera_primesense.json`).
const KINECT: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
};

fn depth_frame(rel: &str, scale_m: f32, intrinsics: Intrinsics) -> DepthFrame {
    let (width, height, data) = read_depth_png(rel);
    DepthFrame {
        t: MonoTime::default(),
        width,
        height,
        data,
        scale_m,
        intrinsics,
    }
}

fn tum_frame() -> DepthFrame {
    depth_frame("tum_frame/TUM_depth.png", 1.0 / 5000.0, KINECT)
}

#[test]
fn tum_frame_projects_with_the_tum_scale_and_optical_axes() {
    let frame = tum_frame();
    assert_eq!((frame.width, frame.height), (640, 480));
    let range = DepthRange::default();
    let mut cloud = PointCloud::new();
    project_depth(&frame, &range, &mut cloud);
    assert_eq!(
        (cloud.width, cloud.height, cloud.len()),
        (640, 480, 640 * 480)
    );
    // Valid points are exactly the pixels whose raw value is within 0.8..3.5 m (4000..17500).
    let in_range = frame
        .data
        .iter()
        .filter(|&&d| (4000..=17500).contains(&d))
        .count();
    assert_eq!(cloud.count_finite(), in_range);
    // The README: 81 % of pixels have depth, median 2.4 m.
    let nonzero = frame.data.iter().filter(|&&d| d != 0).count();
    assert!((0.80..0.82).contains(&(nonzero as f64 / (640.0 * 480.0))));
    let mut z: Vec<f32> = cloud
        .points
        .iter()
        .filter(|p| is_finite(p))
        .map(|p| p.z)
        .collect();
    z.sort_by(f32::total_cmp);
    let median = z[z.len() / 2];
    assert!((2.2..2.6).contains(&median), "median depth {median}");
    // Every point right of the principal point has x > 0, below it y > 0; each pixel equals
    // the pinhole formula evaluated in f64 to f32 precision.
    for v in 0..480u32 {
        for u in 0..640u32 {
            let p = cloud.at(u, v);
            if !is_finite(p) {
                continue;
            }
            let z = frame.data[(v * 640 + u) as usize] as f64 / 5000.0;
            let x = (u as f64 - 319.5) * z / 525.0;
            let y = (v as f64 - 239.5) * z / 525.0;
            assert!((p.x as f64 - x).abs() < 2e-6 && (p.y as f64 - y).abs() < 2e-6);
            assert!((p.z as f64 - z).abs() < 1e-6);
            assert_eq!(p.x > 0.0, u >= 320, "u {u}");
            assert_eq!(p.y > 0.0, v >= 240, "v {v}");
        }
    }
}

/// The PCL oracle inputs are our projection of the fixture frames, every second pixel, NaN
/// removed: check they still are, bit for bit.
#[test]
fn pcl_oracle_inputs_are_reproduced_by_the_projection() {
    for (png, scale, pcd) in [
        (
            "tum_frame/TUM_depth.png",
            1.0 / 5000.0,
            "pcl_oracle/tum_stride2.pcd",
        ),
        (
            "redwood_livingroom/depth/00000.png",
            1.0 / 1000.0,
            "pcl_oracle/redwood0_stride2.pcd",
        ),
    ] {
        let frame = depth_frame(png, scale, KINECT);
        let mut cloud = PointCloud::new();
        project_depth(&frame, &DepthRange::default(), &mut cloud);
        let w = cloud.width as usize;
        let ours: Vec<_> = cloud
            .points
            .iter()
            .enumerate()
            .filter(|(i, p)| (i % w) & 1 == 0 && (i / w) & 1 == 0 && is_finite(p))
            .map(|(_, p)| *p)
            .collect();
        let committed = maploc_formats::pcd::read_pcd(fixture(pcd)).unwrap();
        assert_eq!(ours.len(), committed.len(), "{pcd}");
        assert!(
            ours == committed.points,
            "{pcd} differs from the projection of {png}"
        );
    }
}

/// `camera_primesense.json`: the column-major 3x3 `intrinsic_matrix`.
fn redwood_intrinsics() -> Intrinsics {
    let text =
        std::fs::read_to_string(fixture("redwood_livingroom/camera_primesense.json")).unwrap();
    let json: serde_json::Value = serde_json::from_str(&text).unwrap();
    let k: Vec<f64> = json["intrinsic_matrix"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    assert_eq!(
        (json["width"].as_u64(), json["height"].as_u64()),
        (Some(640), Some(480))
    );
    Intrinsics {
        fx: k[0],
        fy: k[4],
        cx: k[6],
        cy: k[7],
    }
}

/// `trajectory.log`: per frame a line `i i i+1` then the 4x4 camera-to-world matrix.
fn redwood_poses() -> Vec<Isometry3<f32>> {
    let text = std::fs::read_to_string(fixture("redwood_livingroom/trajectory.log")).unwrap();
    let lines: Vec<&str> = text.lines().filter(|l| !l.trim().is_empty()).collect();
    lines
        .chunks_exact(5)
        .map(|c| {
            let m: Vec<f64> = c[1..]
                .iter()
                .flat_map(|l| l.split_whitespace().map(|v| v.parse::<f64>().unwrap()))
                .collect();
            let m = Matrix4::from_row_slice(&m);
            let r: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0).into();
            let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
            let t = Translation3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]);
            Isometry3::from_parts(t, rot).cast::<f32>()
        })
        .collect()
}

/// Frame `i` projected, NaN removed, moved into the world frame with `pose`.
fn redwood_world(i: usize, pose: &Isometry3<f32>) -> PointCloud {
    let frame = depth_frame(
        &format!("redwood_livingroom/depth/{i:05}.png"),
        0.001,
        redwood_intrinsics(),
    );
    let mut cam = PointCloud::new();
    project_depth(&frame, &DepthRange::default(), &mut cam);
    let mut dense = PointCloud::new();
    remove_nan(&cam, &mut dense);
    let mut world = PointCloud::new();
    transform_into(pose, &dense, &mut world);
    world
}

/// Median distance from every 5th point of `query` to its nearest neighbour in `reference`.
fn median_nn_distance(query: &PointCloud, reference: &PointCloud) -> f32 {
    let coords: Vec<[f32; 3]> = reference.points.iter().map(|p| [p.x, p.y, p.z]).collect();
    let tree: ImmutableKdTree<f32, u32, 3, 32> = ImmutableKdTree::new_from_slice(&coords);
    let mut d: Vec<f32> = query
        .points
        .iter()
        .step_by(5)
        .map(|p| {
            tree.nearest_one::<SquaredEuclidean>(&[p.x, p.y, p.z])
                .distance
                .sqrt()
        })
        .collect();
    d.sort_by(f32::total_cmp);
    d[d.len() / 2]
}

#[test]
fn redwood_frames_overlap_with_their_ground_truth_poses() {
    let k = redwood_intrinsics();
    assert_eq!((k.fx, k.fy, k.cx, k.cy), (525.0, 525.0, 319.5, 239.5));
    let poses = redwood_poses();
    assert_eq!(poses.len(), 5);
    let first = redwood_world(0, &poses[0]);
    let last = redwood_world(4, &poses[4]);
    let aligned = median_nn_distance(&last, &first);
    // The same frames with the pose of frame 0 for both (i.e. ignoring the motion).
    let unmoved = median_nn_distance(&redwood_world(4, &poses[0]), &first);
    eprintln!("median NN distance frame 4 -> 0: {aligned} m with poses, {unmoved} m without");
    // Pixel footprint at the scene's 2-3 m is 4-6 mm, so two samplings of one surface are a
    // few mm apart even with perfect poses (README: 5.4 mm); 8 mm leaves margin for the
    // depth range used here, and the unmoved case (README: 21 mm) must be clearly worse.
    assert!(aligned < 0.008, "aligned median {aligned} m");
    assert!(
        unmoved > 2.0 * aligned,
        "unmoved {unmoved} m vs aligned {aligned} m"
    );
    // The voxel grid does not break the overlap either: centroids of both frames at 2.5 cm
    // are within a voxel of each other.
    let (mut va, mut vb) = (PointCloud::new(), PointCloud::new());
    let mut vg = VoxelGrid::new(0.025);
    vg.apply(&first, &mut va);
    vg.apply(&last, &mut vb);
    let voxelized = median_nn_distance(&vb, &va);
    assert!(voxelized < 0.0125, "voxelized median {voxelized} m");
}
