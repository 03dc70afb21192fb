//! Registration of independent noisy ray-cast frames against surface-sampled maps of box
//! rooms (own scenes: a furnished room, an endless corridor), degeneracy reporting, and every
//! error path.

mod common;

use common::*;
use maploc_geom::{Point, PointCloud, Pose};
use maploc_register::*;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::cell::RefCell;
use std::sync::OnceLock;

fn room_index() -> &'static MapIndex {
    static MAP: OnceLock<MapIndex> = OnceLock::new();
    MAP.get_or_init(|| {
        MapIndex::build(
            &surface_map(&furnished_room(), 0.03, None),
            &MapIndexParams::default(),
        )
        .unwrap()
    })
}

fn runner(cases: u32) -> TestRunner {
    TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            max_shrink_iters: 0,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    )
}

/// A camera in the free middle of the room looking towards one of its corners (two walls,
/// floor and furniture in view: a well-posed view; weak views are covered by the degeneracy
/// tests).
fn view() -> impl Strategy<Value = Pose> {
    (
        (2.0..4.0f64, 1.8..3.2f64, 1.0..1.6f64),
        0..4usize,
        (-0.4..0.4f64, -0.4..0.4f64, 0.3..1.0f64),
    )
        .prop_map(|(e, corner, d)| {
            let c = [(0.0, 0.0), (6.0, 0.0), (6.0, 5.0), (0.0, 5.0)][corner];
            look_at([e.0, e.1, e.2], [c.0 + d.0, c.1 + d.1, d.2])
        })
}

#[test]
fn point_to_plane_recovers_room_poses_from_up_to_10_deg_and_20_cm() {
    let map = room_index();
    let icp = RefCell::new(Icp::new(IcpParams::default()).unwrap());
    let stats = RefCell::new((0usize, 0usize, Vec::new()));
    let false_converged = RefCell::new(Vec::new());
    runner(40)
        .run(&(view(), any::<u64>(), 0.0..0.2f64, 0.0..10.0f64), |(truth, seed, trans, rot)| {
            let frame = voxelize(&raycast_frame(&furnished_room(), &truth, 640, 480, true, seed), 0.05);
            let init = truth * offset(seed, trans, rot);
            let r = icp.borrow_mut().align(map, &frame, &init).unwrap();
            let (et, er) = err(&r.transform, &truth);
            let mut s = stats.borrow_mut();
            s.0 += 1;
            if et < 0.005 && er < 0.2 {
                s.1 += 1;
            } else {
                s.2.push(format!(
                    "{} pts, start {trans:.3} m {rot:.1} deg -> {:.1} mm {er:.3} deg {:?} inl {:.3} cond {:.0} eye {:.2?}",
                    frame.len(),
                    et * 1e3,
                    r.stop,
                    r.inlier_ratio,
                    r.degeneracy.condition_number,
                    truth.translation.vector.as_slice()
                ));
            }
            if r.stop.is_converged() && et > 0.05 {
                false_converged.borrow_mut().push(s.2.last().cloned());
            }
            Ok(())
        })
        .unwrap();
    let (total, good, misses) = stats.into_inner();
    eprintln!("room: {good}/{total} within 5 mm / 0.2 deg; misses {misses:#?}");
    let false_converged = false_converged.into_inner();
    assert!(
        false_converged.is_empty(),
        "reported convergence more than 5 cm off: {false_converged:#?}"
    );
    assert!(
        good as f64 >= 0.95 * total as f64,
        "{good}/{total}: {misses:#?}"
    );
}

#[test]
fn corridor_reports_its_axis_as_unconstrained() {
    let scene = corridor();
    let map = MapIndex::build(
        &surface_map(&scene, 0.04, Some((-6.0, 6.0))),
        &MapIndexParams::default(),
    )
    .unwrap();
    // Looking along the corridor (map +x) and a little down: walls, floor and ceiling only.
    let truth = look_at([0.0, 1.0, 1.3], [4.0, 1.0, 1.0]);
    let frame = voxelize(&raycast_frame(&scene, &truth, 320, 240, true, 5), 0.05);
    let init = truth
        * Pose::from_parts(
            Translation3::new(0.02, -0.03, 0.01),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.01, 0.02, -0.01)),
        );
    let r = Icp::new(IcpParams::default())
        .unwrap()
        .align(&map, &frame, &init)
        .unwrap();
    let d = r.degeneracy;
    assert!(d.degenerate, "condition {}", d.condition_number);
    // The corridor axis in the source (camera) axes.
    let axis = truth.rotation.inverse() * Vector3::x();
    let weak_t = Vector3::new(
        d.weakest_direction[3],
        d.weakest_direction[4],
        d.weakest_direction[5],
    );
    assert!(
        weak_t.dot(&axis).abs() > 0.95,
        "weakest {:?}, axis {axis:?}",
        d.weakest_direction
    );
    // The covariance says so too: the variance along the axis dwarfs the others.
    let var_axis = (axis.transpose() * r.covariance.fixed_view::<3, 3>(3, 3) * axis)[0];
    let across = truth.rotation.inverse() * Vector3::y();
    let var_across = (across.transpose() * r.covariance.fixed_view::<3, 3>(3, 3) * across)[0];
    assert!(var_axis > 20.0 * var_across, "{var_axis} vs {var_across}");
    // Constrained directions are still recovered (the cross-corridor position and height).
    let e = maploc_geom::pose::right_difference(&truth, &r.transform);
    let world_err = truth.rotation * Vector3::new(e[3], e[4], e[5]);
    assert!(
        world_err.y.abs() < 0.01 && world_err.z.abs() < 0.01,
        "{world_err:?} {:?} after {}",
        r.stop,
        r.iterations
    );
}

#[test]
fn furnished_room_is_well_constrained() {
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let frame = voxelize(
        &raycast_frame(&furnished_room(), &truth, 320, 240, true, 2),
        0.05,
    );
    let r = Icp::new(IcpParams::default())
        .unwrap()
        .align(room_index(), &frame, &(truth * offset(3, 0.05, 2.0)))
        .unwrap();
    assert!(r.stop.is_converged());
    assert!(
        !r.degeneracy.degenerate,
        "condition {}",
        r.degeneracy.condition_number
    );
    assert!(r.degeneracy.condition_number < 1e3);
    assert!(
        r.inlier_ratio > 0.95 && r.fitness < 1e-3,
        "{} {}",
        r.inlier_ratio,
        r.fitness
    );
    assert!(r.covariance.iter().all(|x| x.is_finite()));
    // The floor bounds every variance from below; inflation keeps it well above J^T J alone.
    let floor_t = CovarianceParams::default().floor_translation_m.powi(2);
    assert!((3..6).all(|i| r.covariance[(i, i)] > floor_t && r.covariance[(i, i)] < 1e-3));
}

#[test]
fn coarse_point_to_point_option_and_other_kernels_also_converge() {
    let truth = look_at([2.0, 2.0, 1.2], [6.0, 5.0, 1.0]);
    let frame = voxelize(
        &raycast_frame(&furnished_room(), &truth, 320, 240, true, 4),
        0.05,
    );
    let init = truth * offset(9, 0.1, 5.0);
    for params in [
        IcpParams {
            point_to_point_above_m: Some(0.3),
            ..IcpParams::default()
        },
        IcpParams {
            kernel: RobustKernel::Tukey,
            kernel_scale_ratio: 0.5,
            ..IcpParams::default()
        },
        IcpParams {
            kernel: RobustKernel::Huber,
            ..IcpParams::default()
        },
        IcpParams {
            search: Search::KdTree,
            ..IcpParams::default()
        },
    ] {
        let r = Icp::new(params)
            .unwrap()
            .align(room_index(), &frame, &init)
            .unwrap();
        let (et, er) = err(&r.transform, &truth);
        assert!(et < 0.01 && er < 0.3, "{params:?}: {et} {er}");
    }
}

// ---- error paths --------------------------------------------------------------------------

fn small_map() -> MapIndex {
    MapIndex::build(
        &surface_map(&furnished_room(), 0.1, None),
        &MapIndexParams::default(),
    )
    .unwrap()
}

#[test]
fn empty_or_all_nan_source_is_an_error_naming_the_source() {
    let map = small_map();
    let mut icp = Icp::new(IcpParams::default()).unwrap();
    for cloud in [
        PointCloud::new(),
        PointCloud::from_points(vec![maploc_geom::cloud::NAN_POINT; 10]),
    ] {
        let e = icp.align(&map, &cloud, &Pose::identity()).unwrap_err();
        assert!(matches!(e, RegisterError::EmptySource { .. }));
        assert!(
            e.to_string().contains("source cloud has no finite points"),
            "{e}"
        );
    }
}

#[test]
fn nan_points_are_skipped_and_a_nan_guess_is_an_error() {
    let map = small_map();
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let mut frame = voxelize(
        &raycast_frame(&furnished_room(), &truth, 160, 120, false, 0),
        0.05,
    );
    frame.points.push(Point::new(f32::NAN, 0.0, 1.0));
    frame.points.push(Point::new(f32::INFINITY, 0.0, 1.0));
    let mut icp = Icp::new(IcpParams::default()).unwrap();
    let r = icp.align(&map, &frame, &truth).unwrap();
    assert!(r.transform.to_homogeneous().iter().all(|x| x.is_finite()));
    assert!(err(&r.transform, &truth).0 < 0.02);
    let mut bad = truth;
    bad.translation.vector.x = f64::NAN;
    let e = icp.align(&map, &frame, &bad).unwrap_err();
    assert!(
        e.to_string().contains("initial guess is not finite")
            && e.to_string().contains("translation"),
        "{e}"
    );
    let mut bad = truth;
    bad.rotation =
        UnitQuaternion::new_unchecked(nalgebra::Quaternion::new(f64::NAN, 0.0, 0.0, 0.0));
    let e = icp.align(&map, &frame, &bad).unwrap_err();
    assert!(e.to_string().contains("rotation"), "{e}");
}

#[test]
fn bad_maps_are_errors_naming_the_map() {
    let e = MapIndex::build(&PointCloud::new(), &MapIndexParams::default())
        .err()
        .unwrap();
    assert!(
        e.to_string().contains("map cloud has no finite points"),
        "{e}"
    );
    let nan = PointCloud::from_points(vec![maploc_geom::cloud::NAN_POINT; 5]);
    assert!(matches!(
        MapIndex::build(&nan, &MapIndexParams::default()),
        Err(RegisterError::EmptyMap { total: 5 })
    ));
    let two = PointCloud::from_points(vec![Point::new(0.0, 0.0, 0.0), Point::new(1.0, 0.0, 0.0)]);
    let e = MapIndex::build(&two, &MapIndexParams::default())
        .err()
        .unwrap();
    assert!(e.to_string().contains("2 finite points"), "{e}");
    // NaN map points are dropped and counted, not indexed.
    let mut cloud = surface_map(&furnished_room(), 0.2, None);
    cloud.points.push(maploc_geom::cloud::NAN_POINT);
    let idx = MapIndex::build(&cloud, &MapIndexParams::default()).unwrap();
    assert_eq!(idx.dropped_non_finite(), 1);
    assert_eq!(idx.len(), cloud.len() - 1);
}

#[test]
fn a_frame_far_from_the_map_stops_with_too_few_correspondences() {
    let map = small_map();
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let frame = voxelize(
        &raycast_frame(&furnished_room(), &truth, 160, 120, false, 0),
        0.05,
    );
    let far = Pose::from_parts(Translation3::new(100.0, 0.0, 0.0), truth.rotation);
    for params in [
        IcpParams::default(),
        IcpParams {
            max_correspondence_distance: Some(1.0),
            ..IcpParams::pcl_point_to_point()
        },
    ] {
        let r = Icp::new(params).unwrap().align(&map, &frame, &far).unwrap();
        assert_eq!(r.stop, StopReason::TooFewCorrespondences);
        assert_eq!(r.transform, far, "the guess is returned unchanged");
        assert_eq!(r.correspondences, 0);
        assert_eq!(r.fitness, f64::MAX);
        assert!(r.covariance.iter().all(|x| x.is_finite()));
        assert!(r.degeneracy.degenerate);
    }
}

#[test]
fn a_settled_pose_explaining_too_little_of_the_frame_is_a_poor_fit() {
    let map = small_map();
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let mut frame = voxelize(
        &raycast_frame(&furnished_room(), &truth, 160, 120, false, 0),
        0.05,
    );
    // A tenth of the frame (every 10th point) moved 0.5 m along its ray: no map point
    // within the 0.1 m gate, as with a surface the map does not have.
    let n = frame.points.len();
    for p in frame.points.iter_mut().step_by(10) {
        let v = p.coords * (1.0 + 0.5 / p.coords.norm());
        p.coords = v;
    }
    let outside = n.div_ceil(10);
    let strict = Icp::new(IcpParams::default())
        .unwrap()
        .align(&map, &frame, &truth)
        .unwrap();
    assert_eq!(strict.stop, StopReason::PoorFit);
    // (A few moved points land near another surface: not exactly 1 - outside / n.)
    let expected = 1.0 - outside as f64 / n as f64;
    assert!(
        strict.inlier_ratio < 0.95 && (strict.inlier_ratio - expected).abs() < 0.02,
        "{} vs {expected}",
        strict.inlier_ratio
    );
    let (dt, dr) = err(&strict.transform, &truth);
    assert!(dt < 0.005 && dr < 0.2, "the pose itself is kept: {dt} {dr}");
    let lenient = Icp::new(IcpParams {
        min_inlier_ratio: 0.8,
        ..IcpParams::default()
    })
    .unwrap()
    .align(&map, &frame, &truth)
    .unwrap();
    assert!(lenient.stop.is_converged(), "{:?}", lenient.stop);
    assert_eq!(lenient.transform, strict.transform);
}

#[test]
fn leaving_the_correction_bounds_is_divergence() {
    let map = small_map();
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let frame = voxelize(
        &raycast_frame(&furnished_room(), &truth, 160, 120, false, 0),
        0.05,
    );
    let init = truth * offset(1, 0.15, 3.0);
    let params = IcpParams {
        max_correction: Some(MaxCorrection {
            translation_m: 0.01,
            rotation_rad: 0.01,
        }),
        ..IcpParams::default()
    };
    let r = Icp::new(params)
        .unwrap()
        .align(&map, &frame, &init)
        .unwrap();
    assert_eq!(r.stop, StopReason::Diverged);
    let (dt, dr) = maploc_geom::pose::pose_distance(&init, &r.transform);
    assert!(
        dt <= 0.01 && dr <= 0.01,
        "the last estimate inside the bounds is returned"
    );
}

#[test]
fn collinear_correspondences_are_a_degenerate_svd_error() {
    // Map and source on one line: no rotation about it is determined.
    let line: Vec<Point> = (0..50)
        .map(|i| Point::new(i as f32 * 0.02, 0.0, 0.0))
        .collect();
    let map = MapIndex::build(
        &PointCloud::from_points(line.clone()),
        &MapIndexParams::default(),
    )
    .unwrap();
    assert_eq!(map.normal_stats().collinear, 50);
    let src = PointCloud::from_points(
        line.iter()
            .map(|p| Point::new(p.x, p.y + 0.01, p.z))
            .collect(),
    );
    let e = Icp::new(IcpParams::pcl_point_to_point())
        .unwrap()
        .align(&map, &src, &Pose::identity())
        .unwrap_err();
    assert!(
        matches!(
            e,
            RegisterError::DegenerateSvd {
                iteration: 1,
                count: 50,
                ..
            }
        ),
        "{e:?}"
    );
    assert!(
        e.to_string().contains("degenerate SVD at iteration 1")
            && e.to_string().contains("collinear"),
        "{e}"
    );
    // Point-to-plane on the same data finds no usable normal: too few correspondences.
    let r = Icp::new(IcpParams::default())
        .unwrap()
        .align(&map, &src, &Pose::identity())
        .unwrap();
    assert_eq!(r.stop, StopReason::TooFewCorrespondences);
}

#[test]
fn a_missing_parameter_takes_its_default() {
    // A config section that leaves keys out gets IcpParams::default() for them, the rescue
    // included (a field-level `default` would have made it None, i.e. off).
    let p: IcpParams = serde_json::from_str("{}").unwrap();
    assert_eq!(p, IcpParams::default());
    assert!(p.rescue.is_some());
}

#[test]
fn invalid_parameters_are_rejected_by_name() {
    let cases: [(IcpParams, &str); 13] = [
        (
            IcpParams {
                rescue: Some(Rescue {
                    confirm_below: 1.5,
                    ..Rescue::default()
                }),
                ..IcpParams::default()
            },
            "rescue.confirm_below",
        ),
        (
            IcpParams {
                rescue: Some(Rescue {
                    translation_m: 0.0,
                    ..Rescue::default()
                }),
                ..IcpParams::default()
            },
            "rescue.translation_m",
        ),
        (
            IcpParams {
                rescue: Some(Rescue {
                    rotation_deg: f64::NAN,
                    ..Rescue::default()
                }),
                ..IcpParams::default()
            },
            "rescue.rotation_deg",
        ),
        (
            IcpParams {
                max_normal_angle_deg: Some(120.0),
                ..IcpParams::default()
            },
            "max_normal_angle_deg",
        ),
        (
            IcpParams {
                source_normal_radius_m: 0.0,
                ..IcpParams::default()
            },
            "source_normal_radius_m",
        ),
        (
            IcpParams {
                schedule: Some(Schedule {
                    settle_ratio: f64::NAN,
                    ..Schedule::default()
                }),
                ..IcpParams::default()
            },
            "schedule.settle_ratio",
        ),
        (
            IcpParams {
                min_inlier_ratio: 1.5,
                ..IcpParams::default()
            },
            "min_inlier_ratio",
        ),
        (
            IcpParams {
                max_iterations: 0,
                ..IcpParams::default()
            },
            "max_iterations",
        ),
        (
            IcpParams {
                max_correspondence_distance: Some(-1.0),
                ..IcpParams::default()
            },
            "max_correspondence_distance",
        ),
        (
            IcpParams {
                schedule: Some(Schedule {
                    start_m: 1.0,
                    shrink: 1.5,
                    ..Schedule::default()
                }),
                ..IcpParams::default()
            },
            "schedule.shrink",
        ),
        (
            IcpParams {
                min_correspondences: 4,
                ..IcpParams::default()
            },
            "min_correspondences",
        ),
        (
            IcpParams {
                covariance: CovarianceParams {
                    inflation: 0.0,
                    ..CovarianceParams::default()
                },
                ..IcpParams::default()
            },
            "covariance.inflation",
        ),
        (
            IcpParams {
                transformation_epsilon: f64::NAN,
                ..IcpParams::default()
            },
            "transformation_epsilon",
        ),
    ];
    for (p, name) in cases {
        let e = Icp::new(p).err().unwrap();
        assert!(e.to_string().contains(&format!("`{name}`")), "{e}");
    }
    let no_grid = MapIndex::build(
        &surface_map(&furnished_room(), 0.2, None),
        &MapIndexParams {
            grid: None,
            ..MapIndexParams::default()
        },
    )
    .unwrap();
    let frame = PointCloud::from_points(vec![Point::new(1.0, 1.0, 1.0)]);
    let e = Icp::new(IcpParams::default())
        .unwrap()
        .align(&no_grid, &frame, &Pose::identity())
        .unwrap_err();
    assert!(
        e.to_string()
            .contains("voxel_lookup needs a MapIndex built with a grid"),
        "{e}"
    );
}
