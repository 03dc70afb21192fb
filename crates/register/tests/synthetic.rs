//! Registration of independent noisy ray-cast frames against surface-sampled maps of box
//! rooms (own scenes: a furnished room, an endless corridor) and degeneracy reporting; the
//! error paths are in error_paths.rs.

mod common;

use common::*;
use maploc_geom::Pose;
use maploc_register::*;
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use std::cell::RefCell;

/// A noisy 320x240 frame of the furnished room seen from `truth`, voxelized at 5 cm.
fn room_frame(truth: &Pose, seed: u64) -> maploc_geom::PointCloud {
    voxelize(
        &raycast_frame(&furnished_room(), truth, 320, 240, true, seed),
        0.05,
    )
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
    let frame = room_frame(&truth, 2);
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
    let frame = room_frame(&truth, 4);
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

/// `align_near`: from a guess good to a centimetre, with a fifth of the frame on clutter the
/// map lacks (a cloud of points hanging in the room), the fit starting at a 10 cm gate stays
/// at the truth; an infinite start gate is `align` exactly; the configured schedule is back
/// afterwards.
#[test]
fn align_near_starts_the_schedule_at_the_given_gate_and_restores_it() {
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let mut frame = room_frame(&truth, 4);
    let clutter = frame.len() / 4;
    for k in 0..clutter {
        // A slab 0.6 x 0.6 x 0.3 m about 1.2 m in front of the camera, in its own frame.
        let (a, b, c) = ((k % 12) as f32, ((k / 12) % 12) as f32, (k / 144) as f32);
        let p_cam = nalgebra::Point3::new(0.05 * a - 0.3, 0.05 * b - 0.3, 1.2 + 0.05 * c);
        frame.points.push(truth.cast::<f32>() * p_cam);
    }
    frame.set_unorganized();
    let guess = truth * offset(5, 0.01, 0.5);
    let mut icp = Icp::new(IcpParams::default()).unwrap();
    let before = *icp.params();
    let near = icp.align_near(room_index(), &frame, &guess, 0.1).unwrap();
    assert_eq!(*icp.params(), before, "the configured schedule is restored");
    let (dt, dr) = err(&near.transform, &truth);
    assert!(dt < 0.015 && dr < 0.5, "{dt} m {dr} deg");
    let wide = icp.align(room_index(), &frame, &guess).unwrap();
    let unbounded = icp
        .align_near(room_index(), &frame, &guess, f64::INFINITY)
        .unwrap();
    assert_eq!(unbounded.transform, wide.transform);
    assert_eq!(unbounded.iterations, wide.iterations);
}

/// A fused map's ghosting: the wall the camera faces doubled 3 cm into the room, a layer
/// as dense as the wall itself. From the map alone the pair looks like a thin board whose
/// hidden face is the true wall. Culling that "back face" at the final gate pins the frame
/// onto the ghost (3.4 cm off here); matching the nearest surface there keeps the fit
/// within millimetres of the truth.
#[test]
fn a_ghosted_wall_does_not_pull_the_fit_onto_its_ghost() {
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let frame = room_frame(&truth, 7);
    let mut map = surface_map(&furnished_room(), 0.02, None);
    let ghost: Vec<_> = map
        .points
        .iter()
        .filter(|p| p.x == 0.0)
        .map(|p| maploc_geom::Point::new(0.03, p.y, p.z))
        .collect();
    assert!(ghost.len() > 10_000, "the wall has {} points", ghost.len());
    map.points.extend(ghost);
    map.set_unorganized();
    let index = MapIndex::build(&map, &MapIndexParams::default()).unwrap();
    let run = |cull: bool| {
        let mut icp = Icp::new(IcpParams {
            cull_back_faces_at_final_gate: cull,
            ..IcpParams::default()
        })
        .unwrap();
        let r = icp.align_near(&index, &frame, &truth, 0.1).unwrap();
        err(&r.transform, &truth)
    };
    let (dt, dr) = run(false);
    // Depth noise puts some of the wall's points nearer the ghost: a few mm remain.
    assert!(dt < 0.01 && dr < 0.2, "{dt} m {dr} deg");
    // The mechanism this guards against, so the test cannot pass for another reason.
    let (dt_culled, _) = run(true);
    assert!(dt_culled > 0.02, "culled at the final gate: {dt_culled} m");
}
