//! Real scan pairs: PCL's own ICP result on the Stanford bunny, the fast_gicp LiDAR pair's
//! reference pose, and the thesis' self-registration of a real TUM frame.

mod common;

use common::err;
use maploc_cloud::filters::VoxelGrid;
use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_formats::pcd::read_pcd;
use maploc_geom::pose::from_rows_3x4;
use maploc_geom::{DepthFrame, Intrinsics, MonoTime, PointCloud, Pose};
use maploc_register::*;
use std::path::PathBuf;

fn fixture(rel: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures")
        .join(rel)
}

/// A 4x4 (or 3x4) row-major matrix file as a pose.
fn read_matrix(rel: &str) -> Pose {
    let text = std::fs::read_to_string(fixture(rel)).unwrap();
    let v: Vec<f64> = text
        .split_whitespace()
        .map(|x| x.parse().unwrap())
        .collect();
    assert!(v.len() == 16 || v.len() == 12, "{rel}: {} numbers", v.len());
    from_rows_3x4(&v[..12].try_into().unwrap())
}

#[test]
fn bunny_point_to_point_matches_pcl_1_13() {
    let source = read_pcd(fixture("pcl_bunny/bun0.pcd")).unwrap();
    let target = read_pcd(fixture("pcl_bunny/bun4.pcd")).unwrap();
    let map = MapIndex::build(&target, &MapIndexParams::default()).unwrap();
    for iterations in [1u32, 5, 50] {
        let pcl = read_matrix(&format!(
            "pcl_icp_bunny/pcl_icp_bun0_to_bun4_iter{iterations}.txt"
        ));
        let mut params = IcpParams::pcl_point_to_point();
        params.max_iterations = iterations;
        params.max_correspondence_distance = Some(0.05);
        let r = Icp::new(params)
            .unwrap()
            .align(&map, &source, &Pose::identity())
            .unwrap();
        let (dt, dr) = err(&r.transform, &pcl);
        eprintln!(
            "{iterations} iterations: {:?} after {}, {:.3} mm / {dr:.4} deg from PCL",
            r.stop,
            r.iterations,
            dt * 1e3
        );
        assert!(
            dt < 0.001 && dr < 0.5,
            "{iterations} iterations: {:.3} mm {dr:.3} deg from PCL",
            dt * 1e3
        );
        if iterations < 10 {
            assert_eq!(
                (r.iterations, r.stop),
                (iterations, StopReason::MaxIterations)
            );
        } else {
            // The pairs stop changing: PCL's absolute MSE criterion (1e-12) ends it early.
            assert_eq!(r.stop, StopReason::FitnessEpsilon);
            assert!(r.iterations < iterations);
        }
        // PCL's getFitnessScore over the 5 cm range agrees with the result's fitness.
        let f = fitness_score(&map, &source, &r.transform, 0.05 * 0.05);
        assert!(
            (f - r.fitness).abs() < 1e-12 && f < 1e-3,
            "{f} vs {}",
            r.fitness
        );
    }
}

#[test]
fn lidar_pair_reaches_the_reference_pose() {
    // relative.txt maps the source (...071) into the target (...668) frame.
    let source = read_pcd(fixture("lidar_pair/251371071.pcd")).unwrap();
    let target = read_pcd(fixture("lidar_pair/251370668.pcd")).unwrap();
    let reference = read_matrix("lidar_pair/relative.txt");
    // Sparse rings up to 15 m: a wider normal neighbourhood (20 neighbours within 1 m, so
    // the fit spans more than one ring) and a coarser grid.
    let map_params = MapIndexParams {
        normal_neighbours: 20,
        normal_radius_m: 1.0,
        grid: Some(GridParams {
            cell_m: 0.1,
            padding_m: 1.0,
            max_cells: 16_000_000,
        }),
        ..MapIndexParams::default()
    };
    let map = MapIndex::build(&target, &map_params).unwrap();
    let params = IcpParams {
        max_correspondence_distance: Some(0.5),
        schedule: Some(Schedule {
            start_m: 2.0,
            shrink: 0.7,
            ..Schedule::default()
        }),
        range_weight_m: None,
        kernel_min_scale_m: 0.05,
        max_source_points: 4000,
        max_iterations: 50,
        // Two scans of a drive overlap only partly: no frame-against-prior-map verdict.
        min_inlier_ratio: 0.0,
        ..IcpParams::default()
    };
    let r = Icp::new(params)
        .unwrap()
        .align(&map, &source, &Pose::identity())
        .unwrap();
    let (dt, dr) = err(&r.transform, &reference);
    eprintln!(
        "lidar: {:?} after {}, {:.1} mm / {dr:.3} deg from the reference, inliers {:.3}",
        r.stop,
        r.iterations,
        dt * 1e3,
        r.inlier_ratio
    );
    assert!(r.stop.is_converged(), "{:?}", r.stop);
    assert!(dt < 0.02 && dr < 0.5, "{:.1} mm {dr:.3} deg", dt * 1e3);
}

/// thesis-digest section 5's T, whose printed rotation is not orthonormal; `from_rows_3x4`
/// takes the nearest rotation.
fn thesis_t() -> Pose {
    from_rows_3x4(&[
        0.975, -0.198, 0.099, 0.1, 0.198, 0.980, 0.099, 0.1, -0.099, 0.010, 0.995, 0.1,
    ])
}

fn tum_frame() -> PointCloud {
    let file = std::fs::File::open(fixture("tum_frame/TUM_depth.png")).unwrap();
    let mut reader = png::Decoder::new(std::io::BufReader::new(file))
        .read_info()
        .unwrap();
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).unwrap();
    assert_eq!(
        (info.width, info.height, info.bit_depth),
        (640, 480, png::BitDepth::Sixteen)
    );
    let data = buf[..info.buffer_size()]
        .chunks_exact(2)
        .map(|b| u16::from_be_bytes([b[0], b[1]]))
        .collect();
    let frame = DepthFrame {
        t: MonoTime::ZERO,
        width: 640,
        height: 480,
        data,
        scale_m: 1.0 / 5000.0,
        intrinsics: Intrinsics {
            fx: 525.0,
            fy: 525.0,
            cx: 319.5,
            cy: 239.5,
        },
    };
    let mut organized = PointCloud::new();
    project_depth(&frame, &DepthRange::default(), &mut organized);
    let mut finite = PointCloud::new();
    maploc_cloud::filters::remove_nan(&organized, &mut finite);
    let mut out = PointCloud::new();
    VoxelGrid::new(0.025).apply(&finite, &mut out);
    out
}

#[test]
fn thesis_self_registration_of_a_real_tum_frame() {
    let t = thesis_t();
    let angle = t.rotation.angle().to_degrees();
    assert!((12.0..14.0).contains(&angle), "{angle}");
    let frame = tum_frame();
    assert!(frame.len() > 5000, "{} points", frame.len());
    // The target is the frame moved by T: registering the frame onto it must recover T.
    let moved = PointCloud::from_points(frame.points.iter().map(|p| t.cast::<f32>() * p).collect());
    let map = MapIndex::build(&moved, &MapIndexParams::default()).unwrap();
    // A 13 deg / 17 cm motion moves points at 2.4 m by ~0.7 m, beyond the default's tuning
    // (10 deg / 20 cm around the prediction): shrink the gate more slowly, allow more iterations.
    let p = IcpParams {
        schedule: Some(Schedule {
            start_m: 1.0,
            shrink: 0.8,
            ..Schedule::default()
        }),
        max_iterations: 50,
        ..IcpParams::default()
    };
    let r = Icp::new(p)
        .unwrap()
        .align(&map, &frame, &Pose::identity())
        .unwrap();
    let (dt, dr) = err(&r.transform, &t);
    eprintln!(
        "TUM self-registration, {} points: {:?} after {}, {:.3} mm / {dr:.4} deg",
        frame.len(),
        r.stop,
        r.iterations,
        dt * 1e3
    );
    assert!(r.stop.is_converged(), "{:?}", r.stop);
    assert!(dt < 0.005 && dr < 0.1, "{:.2} mm {dr:.3} deg", dt * 1e3);
}
