//! The same registration cases through every factor x correspondence search combination:
//! each must converge to the known pose (within 3 mm / 0.1 deg) of independent noisy ray-cast
//! frames of the furnished room from the same initial errors.

mod common;

use common::*;
use maploc_geom::{PointCloud, Pose};
use maploc_register::*;

/// The factors: PCL's point-to-point (SVD update; it crawls, so more iterations and tighter
/// thresholds than PCL's defaults), point-to-plane, and point-to-plane with point-to-point
/// residuals while the gate is coarse.
fn factors() -> [(&'static str, IcpParams); 3] {
    [
        (
            "pcl point-to-point",
            IcpParams {
                max_iterations: 100,
                max_correspondence_distance: Some(0.2),
                euclidean_fitness_epsilon: 1e-7,
                transformation_epsilon: 1e-10,
                ..IcpParams::pcl_point_to_point()
            },
        ),
        ("point-to-plane", IcpParams::default()),
        (
            "point-to-plane, coarse point-to-point",
            IcpParams {
                point_to_point_above_m: Some(0.3),
                ..IcpParams::default()
            },
        ),
    ]
}

/// A camera pose and an initial error of `trans_m` m and `rot_deg` deg (drawn from `seed`, which
/// also draws the depth noise).
struct Case {
    eye: [f64; 3],
    target: [f64; 3],
    seed: u64,
    trans_m: f64,
    rot_deg: f64,
}

/// Views into corners with furniture (point-to-point crawls along a view filled by one face,
/// such as the shelf's, and stops short of the pose).
const CASES: [Case; 4] = [
    Case {
        eye: [3.0, 2.5, 1.4],
        target: [0.5, 0.3, 0.6],
        seed: 1,
        trans_m: 0.05,
        rot_deg: 3.0,
    },
    Case {
        eye: [2.5, 2.0, 1.2],
        target: [6.0, 0.2, 0.4],
        seed: 2,
        trans_m: 0.08,
        rot_deg: 4.0,
    },
    Case {
        eye: [3.0, 2.0, 1.3],
        target: [6.0, 5.0, 0.5],
        seed: 3,
        trans_m: 0.04,
        rot_deg: 3.0,
    },
    Case {
        eye: [2.0, 3.0, 1.3],
        target: [0.2, 4.8, 0.5],
        seed: 4,
        trans_m: 0.10,
        rot_deg: 2.0,
    },
];

#[test]
fn every_factor_and_search_recovers_the_known_poses() {
    let map = room_index();
    let cases: Vec<(PointCloud, Pose, Pose)> = CASES
        .iter()
        .map(|c| {
            let truth = look_at(c.eye, c.target);
            let frame = voxelize(
                &raycast_frame(&furnished_room(), &truth, 320, 240, true, c.seed),
                0.05,
            );
            (frame, truth, truth * offset(c.seed, c.trans_m, c.rot_deg))
        })
        .collect();
    let (mut report, mut misses) = (Vec::new(), Vec::new());
    for (factor, params) in factors() {
        for search in [Search::KdTree, Search::VoxelLookup] {
            let mut icp = Icp::new(IcpParams { search, ..params }).unwrap();
            for (k, (frame, truth, init)) in cases.iter().enumerate() {
                let r = icp.align(map, frame, init).unwrap();
                let (et, er) = err(&r.transform, truth);
                let line = format!(
                    "{factor}, {search:?}, case {k}: {:.2} mm {er:.3} deg {:?} after {}",
                    et * 1e3,
                    r.stop,
                    r.iterations
                );
                if !(r.stop.is_converged() && et < 0.003 && er < 0.1) {
                    misses.push(line.clone());
                }
                report.push(line);
            }
        }
    }
    eprintln!("{report:#?}");
    assert!(misses.is_empty(), "missed: {misses:#?}");
}
