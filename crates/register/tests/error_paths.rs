//! Every error path, the stop reasons other than convergence (too few correspondences, poor
//! fit, divergence), and the parameters by name (defaults, validation).

mod common;

use common::*;
use maploc_geom::{Point, PointCloud, Pose};
use maploc_register::*;
use nalgebra::{Translation3, UnitQuaternion};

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
