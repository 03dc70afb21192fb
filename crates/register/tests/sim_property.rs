//! Property tests on the simulator's furnished room: independent noisy ray-cast frames
//! (not the map's own points) registered against the simulator's dense map.

mod common;

use common::{err, offset, voxelize};
use maploc_cloud::filters::{EdgeFilter, EdgeFilterParams};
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

/// Which of the camera's artefacts reach registration.
#[derive(Copy, Clone, PartialEq)]
enum Frame {
    /// Exact depth.
    NoiseOff,
    /// The simulated Xtion (noise, quantization, dropouts, flying pixels), through the
    /// localizer's default `[frame]` edge filter, as the localizer registers it.
    Filtered,
    /// The simulated Xtion, flying pixels kept.
    Raw,
}

/// A VGA frame at the flight's pose at time `t` (s), in IMU axes, voxelized (5 cm), with the
/// camera as its viewpoint, and the true `t_map_imu`.
fn frame_at(w: &World, t: f64, kind: Frame, seed: u64) -> (PointCloud, Pose) {
    frame_with_leaf(w, t, kind, seed, 0.05)
}

fn frame_with_leaf(w: &World, t: f64, kind: Frame, seed: u64, leaf: f32) -> (PointCloud, Pose) {
    let mut cam = w.sim.config.camera.clone();
    cam.width = 640;
    cam.height = 480;
    if kind == Frame::NoiseOff {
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
    if kind == Frame::Filtered {
        let mut filtered = PointCloud::new();
        EdgeFilter::new(EdgeFilterParams::default()).apply(&cloud, &mut filtered);
        cloud = filtered;
    }
    let finite: Vec<_> = cloud
        .points
        .iter()
        .filter(|p| maploc_geom::cloud::is_finite(p))
        .map(|p| t_imu_cam.cast::<f32>() * p)
        .collect();
    let mut frame = voxelize(&PointCloud::from_points(finite), leaf);
    frame.viewpoint = t_imu_cam.cast::<f32>();
    (frame, w.sim.t_map_world * t_world_imu)
}

/// The same `cases` draws on every run (no persistence, no shrinking): the figures below are
/// rates over a fixed sample, not searches for a counterexample.
fn fixed_runner(cases: u32) -> TestRunner {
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

/// Registers `cases` frames at random flight times from random initial errors up to
/// `max_t` m / `max_r` deg; returns (within 5 mm / 0.2 deg, converged more than 5 cm off, misses).
fn recovery_rate(kind: Frame, cases: u32, max_t: f64, max_r: f64) -> (usize, usize, Vec<String>) {
    let w = world();
    let icp = std::cell::RefCell::new(Icp::new(IcpParams::default()).unwrap());
    let stats = std::cell::RefCell::new((0usize, 0usize, Vec::new()));
    let mut runner = fixed_runner(cases);
    runner
        .run(&(0.0..w.sim.config.duration_s, any::<u64>(), 0.0..max_t, 0.0..max_r), |(t, seed, trans, rot)| {
            let (frame, truth) = frame_at(w, t, kind, seed);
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
                    "t {t:.2} start {trans:.3} m {rot:.1} deg -> {:.1} mm {er:.3} deg {:?}, inl {:.3} rmse {:.4} fit {:.5} error in IMU axes [rot; trans] {:.3?}",
                    et * 1e3,
                    r.stop,
                    r.inlier_ratio, r.inlier_rmse, r.fitness,
                    e.as_slice()
                ));
            }
            Ok(())
        })
        .unwrap();
    stats.into_inner()
}

/// The property on the simulator's furnished room: independent noisy VGA frames
/// (voxel 5 cm) from random initial errors in each range, as the localizer registers them
/// (through the default `[frame]` edge filter, 100 cases per range) and with the flying pixels
/// kept (40 per range).
///
/// Zero false convergences in every case here: the wrong minima that settle (shelf boards
/// aliased a board spacing off, slips of a cm or two) keep too little of the frame within the
/// final gate and are reported as [`StopReason::PoorFit`], by the inlier-ratio verdict or,
/// after sliding away from their start, by the rescue ([`Rescue`]) that restarts them.
///
/// Edge-filtered frames: 98/100 from up to 10 cm / 5 deg and 97/100 from up to 20 cm / 10 deg,
/// the full range. Flying pixels kept: 37/40 and 34/40 (38 and 36 while back faces
/// were culled at the final gate too: a mixed pixel between a board and the wall behind it
/// then paired with the board's visible face; that culling pinned frames onto a ghosted
/// map's second layer, see `IcpParams::cull_back_faces_at_final_gate`). The misses
/// (printed): frames whose noisy optimum is ~9 mm / 0.25 deg from the truth, PoorFits no
/// restart mends, and a raw frame that runs out of iterations 14 deg off. The floors below
/// (one case of slack) guard these figures against regressions.
#[test]
fn point_to_plane_recovery_rate_on_the_simulated_room() {
    for (kind, name, cases, floors) in [
        (Frame::Filtered, "edge-filtered", 100, [97, 96]),
        (Frame::Raw, "flying pixels kept", 40, [36, 33]),
    ] {
        for ((max_t, max_r), floor) in [(0.1, 5.0), (0.2, 10.0)].into_iter().zip(floors) {
            let (good, false_converged, misses) = recovery_rate(kind, cases, max_t, max_r);
            eprintln!(
                "sim room, {name}, up to {:.0} cm / {max_r} deg: {good}/{cases} within 5 mm / \
                 0.2 deg, {false_converged} converged > 5 cm off; misses {misses:#?}",
                max_t * 100.0
            );
            assert_eq!(false_converged, 0, "{name}: {misses:#?}");
            assert!(
                good >= floor,
                "{name}: {good}/{cases} < {floor}: {misses:#?}"
            );
        }
    }
}

/// The rescue ([`Rescue`]), case by case over the full range: a run that settled well, or
/// stayed near its start, comes back untouched (one start, the same pose); a doubtful one
/// (poor fit, or converged with less than `confirm_below` of the frame) that slid away from
/// its start is restarted, never ends explaining less, and the restarts recover some.
#[test]
fn rescue_restarts_only_poor_fits_that_slid_away() {
    let w = world();
    let plain = std::cell::RefCell::new(
        Icp::new(IcpParams {
            rescue: None,
            ..IcpParams::default()
        })
        .unwrap(),
    );
    let rescued = std::cell::RefCell::new(Icp::new(IcpParams::default()).unwrap());
    let counts = std::cell::Cell::new((0usize, 0usize));
    let mut runner = fixed_runner(40);
    runner
        .run(
            &(
                0.0..w.sim.config.duration_s,
                any::<u64>(),
                0.0..0.2,
                0.0..10.0,
            ),
            |(t, seed, trans, rot)| {
                let (frame, truth) = frame_at(w, t, Frame::Filtered, seed);
                let start = truth * offset(seed, trans, rot);
                let a = plain.borrow_mut().align(&w.map, &frame, &start).unwrap();
                let b = rescued.borrow_mut().align(&w.map, &frame, &start).unwrap();
                let r = Rescue::default();
                let (mt, mr) = maploc_geom::pose::pose_distance(&start, &a.transform);
                let slid = mt >= 0.5 * r.translation_m || mr >= 0.5 * r.rotation_deg.to_radians();
                let doubtful = a.stop == StopReason::PoorFit
                    || (a.stop.is_converged() && a.inlier_ratio < r.confirm_below);
                if !(slid && doubtful) {
                    prop_assert_eq!(b.starts, 1);
                    prop_assert_eq!(b.transform, a.transform);
                    prop_assert_eq!(b.stop, a.stop);
                } else {
                    prop_assert!(b.starts > 1);
                    prop_assert!(b.inlier_ratio >= a.inlier_ratio);
                    let (et, er) = err(&b.transform, &truth);
                    let (n, ok) = counts.get();
                    counts.set((n + 1, ok + (et < 0.005 && er < 0.2) as usize));
                }
                Ok(())
            },
        )
        .unwrap();
    let (restarted, recovered) = counts.get();
    eprintln!("rescue: {restarted} of 40 restarted, {recovered} recovered to 5 mm / 0.2 deg");
    assert!(
        restarted > 0 && recovered * 2 >= restarted,
        "{restarted} restarted, {recovered} recovered"
    );
}

/// A poor fit from the true pose, because part of what the frame sees is missing from the
/// map: it stays where it started, so it is not restarted (moved furniture costs no time).
#[test]
fn a_map_missing_part_of_the_view_is_not_restarted() {
    let w = world();
    let (frame, truth) = frame_at(w, 4.0, Frame::Filtered, 3);
    let seen: Vec<Vector3<f32>> = frame
        .points
        .iter()
        .map(|p| (truth.cast::<f32>() * p).coords)
        .collect();
    let centroid = seen.iter().sum::<Vector3<f32>>() / seen.len() as f32;
    let far = *seen
        .iter()
        .max_by(|a, b| (*a - centroid).norm().total_cmp(&(*b - centroid).norm()))
        .unwrap();
    let kept: Vec<_> = w
        .sim
        .map
        .points
        .iter()
        .filter(|p| (p.coords - far).norm() > 0.6)
        .copied()
        .collect();
    let map = MapIndex::build(&PointCloud::from_points(kept), &MapIndexParams::default()).unwrap();
    let r = Icp::new(IcpParams::default())
        .unwrap()
        .align(&map, &frame, &truth)
        .unwrap();
    let (et, _) = err(&r.transform, &truth);
    eprintln!(
        "map with a hole: {:?}, inlier ratio {:.3}, {} start(s), {:.1} mm",
        r.stop,
        r.inlier_ratio,
        r.starts,
        et * 1e3
    );
    assert_eq!(r.stop, StopReason::PoorFit);
    assert_eq!(r.starts, 1);
    assert!(et < 0.01, "{et}");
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
    let mut runner = fixed_runner(8);
    runner
        .run(&(0.5..w.sim.config.duration_s - 0.5), |t| {
            let (a, ta) = frame_with_leaf(w, t, Frame::NoiseOff, 1, 0.02);
            let (b, tb) = frame_with_leaf(w, t + 0.1, Frame::NoiseOff, 2, 0.02);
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
    let (frame, truth) = frame_at(w, 4.0, Frame::Filtered, 3);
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
