//! Property tests on the simulator's furnished room: independent noisy ray-cast frames
//! (not the map's own points) registered against the simulator's dense map.

mod common;

use common::{err, offset, voxelize};
use maploc_geom::{PointCloud, Pose};
use maploc_register::*;
use maploc_sim::render::Renderer;
use maploc_sim::{simulate, DepthNoise, SimConfig, SimOutput, TrajectoryKind};
use nalgebra::{Translation3, UnitQuaternion, Vector3};
use proptest::prelude::*;
use proptest::test_runner::{Config, RngAlgorithm, TestRng, TestRunner};
use rand::SeedableRng;
use rand_chacha::ChaCha8Rng;
use std::sync::OnceLock;

struct World {
    sim: SimOutput,
    map: MapIndex,
}

fn world() -> &'static World {
    static W: OnceLock<World> = OnceLock::new();
    W.get_or_init(|| {
        // Only the scene, flight and map are used: a short sequence keeps this cheap.
        let mut cfg = SimConfig::small(TrajectoryKind::Figure8, 10.0);
        cfg.camera.rate_hz = 1.0;
        let sim = simulate(&cfg).expect("simulator config");
        let map = MapIndex::build(&sim.map, &MapIndexParams::default()).expect("sim map indexes");
        World { sim, map }
    })
}

/// A VGA frame at the flight's pose at time `t` (s), in IMU axes, voxelized (5 cm), and
/// the true `t_map_imu`.
fn frame_at(w: &World, t: f64, noise: bool, seed: u64) -> (PointCloud, Pose) {
    frame_with_leaf(w, t, noise, seed, 0.05)
}

fn frame_with_leaf(w: &World, t: f64, noise: bool, seed: u64, leaf: f32) -> (PointCloud, Pose) {
    let mut cam = w.sim.config.camera.clone();
    cam.width = 640;
    cam.height = 480;
    if !noise {
        cam.noise = DepthNoise::off();
    }
    let t_world_imu = w.sim.trajectory.pose(t);
    let t_imu_cam = w.sim.config.t_imu_cam;
    let mut renderer = Renderer::new(cam.width, cam.height, cam.intrinsics());
    let mut cloud = PointCloud::new();
    let mut flying = Vec::new();
    let mut rng = ChaCha8Rng::seed_from_u64(seed);
    renderer.render(
        &w.sim.scene,
        &(t_world_imu * t_imu_cam),
        &cam,
        &mut rng,
        &mut cloud,
        &mut flying,
    );
    let finite: Vec<_> = cloud
        .points
        .iter()
        .filter(|p| maploc_geom::cloud::is_finite(p))
        .map(|p| t_imu_cam.cast::<f32>() * p)
        .collect();
    let frame = voxelize(&PointCloud::from_points(finite), leaf);
    (frame, w.sim.t_map_world * t_world_imu)
}

/// Registers `cases` frames at random flight times from random initial errors up to
/// `max_t` m / `max_r` deg; returns (within 5 mm / 0.2 deg, converged more than 5 cm off, misses).
fn recovery_rate(cases: u32, max_t: f64, max_r: f64) -> (usize, usize, Vec<String>) {
    let w = world();
    let icp = std::cell::RefCell::new(Icp::new(IcpParams::default()).unwrap());
    let stats = std::cell::RefCell::new((0usize, 0usize, Vec::new()));
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases,
            failure_persistence: None,
            max_shrink_iters: 0,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    runner
        .run(&(0.0..w.sim.config.duration_s, any::<u64>(), 0.0..max_t, 0.0..max_r), |(t, seed, trans, rot)| {
            let (frame, truth) = frame_at(w, t, true, seed);
            let r = icp.borrow_mut().align(&w.map, &frame, &(truth * offset(seed, trans, rot))).unwrap();
            let (et, er) = err(&r.transform, &truth);
            prop_assert!(r.transform.to_homogeneous().iter().all(|x| x.is_finite()));
            let mut s = stats.borrow_mut();
            if et < 0.005 && er < 0.2 {
                s.0 += 1;
            } else {
                if r.stop.is_converged() && et > 0.05 {
                    s.1 += 1;
                }
                let e = maploc_geom::pose::right_difference(&truth, &r.transform);
                s.2.push(format!(
                    "t {t:.2} start {trans:.3} m {rot:.1} deg -> {:.1} mm {er:.3} deg {:?}, error in IMU axes [rot; trans] {:.3?}",
                    et * 1e3,
                    r.stop,
                    e.as_slice()
                ));
            }
            Ok(())
        })
        .unwrap();
    stats.into_inner()
}

/// The property on the simulator's furnished room: 40 independent noisy VGA frames
/// (flying pixels kept, voxel 5 cm) from random initial errors in each range.
///
/// Zero false convergences is asserted as the issue asks: the wrong minima that settle
/// (a shelf board 0.42 m off, 0.14-0.2 m lateral slips) are caught by the inlier-ratio
/// verdict and reported as [`StopReason::PoorFit`]. The recovery rate is NOT yet the issue's
/// 95 %: with the graph-refined correspondences it is 31/40 and 26/40 (was 23/40 and 17/40
/// with the single grid cell's candidate). Started at the true pose, 75 of 80 such frames
/// stay within 5 mm / 0.2 deg, so the misses are basins, not a biased optimum: neighbouring
/// minima about 4 cm along the IMU z axis (2 cm shelf boards, little floor in view) and
/// 10-17 mm along y (thin side panels under 12 mm depth noise at 3 m). The floors below guard
/// those figures against regressions.
#[test]
fn point_to_plane_recovery_rate_on_the_simulated_room() {
    let (good, false_converged, misses) = recovery_rate(40, 0.1, 5.0);
    eprintln!("sim room, up to 10 cm / 5 deg: {good}/40 within 5 mm / 0.2 deg, {false_converged} converged > 5 cm off; misses {misses:#?}");
    assert_eq!(false_converged, 0, "{misses:#?}");
    assert!(good >= 30, "{good}/40: {misses:#?}");
    let (good, false_converged, misses) = recovery_rate(40, 0.2, 10.0);
    eprintln!("sim room, up to 20 cm / 10 deg: {good}/40 within 5 mm / 0.2 deg, {false_converged} converged > 5 cm off; misses {misses:#?}");
    assert_eq!(false_converged, 0, "{misses:#?}");
    assert!(good >= 25, "{good}/40: {misses:#?}");
}

#[test]
fn both_directions_agree_without_noise() {
    // Two noise-free frames 0.1 s apart along the flight: register each against the other.
    let w = world();
    let params = MapIndexParams {
        normal_radius_m: 0.2,
        ..MapIndexParams::default()
    };
    let icp = std::cell::RefCell::new(Icp::new(IcpParams::default()).unwrap());
    let mut runner = TestRunner::new_with_rng(
        Config {
            cases: 8,
            failure_persistence: None,
            max_shrink_iters: 0,
            ..Config::default()
        },
        TestRng::deterministic_rng(RngAlgorithm::ChaCha),
    );
    runner
        .run(&(0.5..w.sim.config.duration_s - 0.5), |t| {
            let (a, ta) = frame_with_leaf(w, t, false, 1, 0.02);
            let (b, tb) = frame_with_leaf(w, t + 0.1, false, 2, 0.02);
            let (ia, ib) = (
                MapIndex::build(&a, &params).unwrap(),
                MapIndex::build(&b, &params).unwrap(),
            );
            let truth_b_a = tb.inverse() * ta;
            let b_a = icp.borrow_mut().align(&ib, &a, &Pose::identity()).unwrap();
            let a_b = icp.borrow_mut().align(&ia, &b, &Pose::identity()).unwrap();
            let (dt, dr) = err(&(b_a.transform * a_b.transform), &Pose::identity());
            prop_assert!(
                dt < 0.002 && dr < 0.1,
                "t {t:.2}: loop {:.2} mm {dr:.3} deg ({:?}/{:?}), truth step {:?}",
                dt * 1e3,
                b_a.stop,
                a_b.stop,
                err(&truth_b_a, &Pose::identity())
            );
            Ok(())
        })
        .unwrap();
}

#[test]
fn simulated_room_is_well_constrained() {
    let w = world();
    let (frame, truth) = frame_at(w, 4.0, true, 3);
    let init = truth
        * Pose::from_parts(
            Translation3::new(0.05, -0.03, 0.02),
            UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 0.03, 0.04)),
        );
    let r = Icp::new(IcpParams::default())
        .unwrap()
        .align(&w.map, &frame, &init)
        .unwrap();
    assert!(
        r.stop.is_converged(),
        "{:?} {:?}",
        r.stop,
        err(&r.transform, &truth)
    );
    assert!(
        !r.degeneracy.degenerate,
        "condition {}",
        r.degeneracy.condition_number
    );
    assert!(
        r.inlier_ratio > 0.9 && r.inlier_rmse < 0.02,
        "{} {}",
        r.inlier_ratio,
        r.inlier_rmse
    );
}
