//! End-to-end properties of `simulate`: frames agree with the map through the true poses and
//! the extrinsic, the IMU integrates to the truth, runs are reproducible, faults are injected
//! as specified.

use maploc_geom::pose::pose_distance;
use maploc_geom::{cloud::is_finite, PointCloud, Pose};
use maploc_sim::{
    simulate, DepthNoise, ImuNoise, Kidnap, MapTilt, OriginError, SceneKind, SimConfig, SimError,
    SimOutput, TrajectoryKind,
};
use nalgebra::{Point3, Translation3, UnitQuaternion, Vector3};

mod common;
use common::Grid;

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

/// `T_map_cam` at a frame's render time, from the true flight and a given extrinsic.
fn t_map_cam(out: &SimOutput, frame: usize, t_imu_cam: &Pose) -> Pose {
    let tau = (out.frame_render_times[frame].nanos() - out.clock_shift) as f64 * 1e-9;
    out.t_map_world * out.trajectory.pose(tau) * t_imu_cam
}

/// Point-to-map distances of one frame's valid points (optionally only some pixels).
fn frame_distances(
    out: &SimOutput,
    grid: &Grid,
    frame: usize,
    t_imu_cam: &Pose,
    keep: impl Fn(usize) -> bool,
) -> Vec<f64> {
    let t = t_map_cam(out, frame, t_imu_cam);
    out.sequence.frames[frame]
        .cloud
        .points
        .iter()
        .enumerate()
        .filter(|(i, p)| is_finite(p) && keep(*i))
        .map(|(_, p)| grid.nearest(&(t * Point3::new(p.x as f64, p.y as f64, p.z as f64)).coords))
        .collect()
}

fn base(trajectory: TrajectoryKind, duration: f64) -> SimConfig {
    let mut c = SimConfig::small(trajectory, duration);
    c.map.spacing_m = 0.01;
    c.map.noise_m = 0.0;
    c.camera.rate_hz = 5.0;
    c
}

#[test]
fn exact_frames_lie_on_the_map_through_true_pose_and_extrinsic() {
    let mut cfg = base(TrajectoryKind::Figure8, 3.0);
    cfg.camera.noise = DepthNoise::off();
    cfg.map_tilt = Some(MapTilt::default());
    let out = simulate(&cfg).unwrap();
    let grid = Grid::new(&out.map, 0.05);
    for f in 0..out.sequence.frames.len() {
        let d = frame_distances(&out, &grid, f, &cfg.t_imu_cam, |_| true);
        assert!(d.len() > 5000, "frame {f}: only {} valid points", d.len());
        // A 1 cm grid is never more than 0.71 cm from a point inside its face; near the
        // edge of a hidden part of a face (the floor by a box) it can be a little more.
        let mut d = d;
        d.sort_by(|a, b| a.total_cmp(b));
        let (p99, worst) = (d[d.len() * 99 / 100], d[d.len() - 1]);
        assert!(
            p99 < 0.0072 && worst < 0.012,
            "frame {f}: p99 {p99}, worst {worst}"
        );
        let m = median(d);
        eprintln!("frame {f}: exact median point-to-map {:.2} mm", m * 1e3);
        assert!(m < 0.005);
    }
}

#[test]
fn noisy_frames_lie_on_the_map_within_the_noise_model() {
    let cfg = base(TrajectoryKind::Thesis, 3.0);
    let out = simulate(&cfg).unwrap();
    let grid = Grid::new(&out.map, 0.1);
    for f in 0..out.sequence.frames.len() {
        let fly = &out.flying_pixels[f];
        let d = frame_distances(&out, &grid, f, &cfg.t_imu_cam, |i| {
            fly.binary_search(&(i as u32)).is_err()
        });
        let zs: Vec<f64> = out.sequence.frames[f]
            .cloud
            .points
            .iter()
            .filter(|p| is_finite(p))
            .map(|p| p.z as f64)
            .collect();
        let z = median(zs);
        // Disparity noise (sigma = c z^2) and quantization (step z^2 / fb / sqrt(12)) along the
        // ray, plus the 1 cm grid's own spacing.
        let n = &cfg.camera.noise;
        let sigma = n.sigma_coeff * z * z;
        let quant = n.disparity_step_px * z * z / n.focal_baseline_px_m / 12f64.sqrt();
        // Median |N(0, s)| is 0.674 s; the distance to the surface is at most the error along
        // the ray.
        let bound = 0.005 + 0.8 * (sigma * sigma + quant * quant).sqrt();
        let m = median(d);
        eprintln!(
            "frame {f}: median point-to-map {:.2} mm at median z {z:.2} m (bound {:.2} mm)",
            m * 1e3,
            bound * 1e3
        );
        assert!(m < bound, "frame {f}: median {m} at z {z} above {bound}");
        assert!(
            m > 0.0015,
            "frame {f}: median {m} is too small for noisy depth"
        );
    }
}

#[test]
fn a_rig_with_other_extrinsics_only_fits_with_its_own() {
    let mut cfg = base(TrajectoryKind::Hover, 1.0);
    cfg.camera.noise = DepthNoise::off();
    let other = Pose::from_parts(
        Translation3::new(0.08, 0.03, -0.05),
        UnitQuaternion::from_euler_angles(0.05, -0.08, 0.03),
    ) * cfg.t_imu_cam;
    let default = cfg.t_imu_cam;
    cfg.t_imu_cam = other;
    let out = simulate(&cfg).unwrap();
    let grid = Grid::new(&out.map, 0.1);
    let right = median(frame_distances(&out, &grid, 0, &other, |_| true));
    let wrong = median(frame_distances(&out, &grid, 0, &default, |_| true));
    assert!(right < 0.005, "{right}");
    assert!(wrong > 0.03, "{wrong}");
}

#[test]
fn flying_pixels_are_labelled_exactly_where_depth_is_mixed() {
    // Only the mixed pixels as artefact: every other pixel must equal the exact render.
    let mut cfg = base(TrajectoryKind::Figure8, 2.0);
    let n = &mut cfg.camera.noise;
    n.flying_probability = 0.8;
    (
        n.sigma_coeff,
        n.disparity_step_px,
        n.depth_resolution_m,
        n.random_dropout,
    ) = (0.0, 0.0, 0.0, 0.0);
    (n.grazing_start_deg, n.grazing_full_deg) = (89.9, 90.0);
    let out = simulate(&cfg).unwrap();
    cfg.camera.noise.enabled = false;
    let exact = simulate(&cfg).unwrap();
    let grid = Grid::new(&out.map, 0.1);
    let mut n = 0;
    let mut all = Vec::new();
    for (f, (a, b)) in out
        .sequence
        .frames
        .iter()
        .zip(&exact.sequence.frames)
        .enumerate()
    {
        let fly = &out.flying_pixels[f];
        n += fly.len();
        for (i, (p, q)) in a.cloud.points.iter().zip(&b.cloud.points).enumerate() {
            if !is_finite(q) {
                continue;
            }
            let labelled = fly.binary_search(&(i as u32)).is_ok();
            // Mixed: 20-80 % of a step of more than edge_jump_m (0.1 m) behind the surface.
            let dz = p.z - q.z;
            if labelled {
                assert!(
                    dz > 0.02 - 1e-4,
                    "frame {f} pixel {i}: labelled but dz {dz}"
                );
            } else {
                assert_eq!(p, q, "frame {f} pixel {i}: unlabelled but moved");
            }
        }
        // Off the surfaces: most mixed points are far from any map point (those at a thin
        // board's edge fall just behind its faces).
        all.extend(frame_distances(&out, &grid, f, &cfg.t_imu_cam, |i| {
            fly.binary_search(&(i as u32)).is_ok()
        }));
    }
    assert!(n > 50, "only {n} flying pixels");
    let m = median(all);
    eprintln!("median distance of mixed pixels to the map: {m} m");
    assert!(m > 0.01, "mixed pixels are only {m} m from the map");
}

/// RK4 over sample triplets (step 2h, the middle sample as the half step) of
/// `R' = R [w]x, v' = R f + g, p' = v`, from the true initial state.
fn integrate(out: &SimOutput, g: f64) -> Vec<(f64, Vector3<f64>)> {
    let imu = &out.sequence.imu;
    let s0 = out.trajectory.flight(0.0);
    let gv = Vector3::new(0.0, 0.0, -g);
    let (mut q, mut v, mut p) = (s0.rotation, s0.velocity, s0.position);
    let mut res = vec![(0.0, p)];
    let deriv = |q: &UnitQuaternion<f64>, v: &Vector3<f64>, w: &Vector3<f64>, f: &Vector3<f64>| {
        // dq/dt = q * (0, w/2) as a 4-vector.
        let dq = q.quaternion() * nalgebra::Quaternion::from_parts(0.0, w * 0.5);
        (dq, q * f + gv, *v)
    };
    let mut k = 0;
    while k + 2 < imu.len() {
        let h = (imu[k + 2].sample.t - imu[k].sample.t) as f64 * 1e-9;
        let (a, m, b) = (&imu[k].sample, &imu[k + 1].sample, &imu[k + 2].sample);
        let step = |q0: &UnitQuaternion<f64>, dq: nalgebra::Quaternion<f64>, s: f64| {
            UnitQuaternion::from_quaternion(q0.quaternion() + dq * s)
        };
        let (dq1, dv1, dp1) = deriv(&q, &v, &a.gyro, &a.accel);
        let q2 = step(&q, dq1, h / 2.0);
        let (dq2, dv2, dp2) = deriv(&q2, &(v + dv1 * h / 2.0), &m.gyro, &m.accel);
        let q3 = step(&q, dq2, h / 2.0);
        let (dq3, dv3, dp3) = deriv(&q3, &(v + dv2 * h / 2.0), &m.gyro, &m.accel);
        let q4 = step(&q, dq3, h);
        let (dq4, dv4, dp4) = deriv(&q4, &(v + dv3 * h), &b.gyro, &b.accel);
        q = step(&q, dq1 + dq2 * 2.0 + dq3 * 2.0 + dq4, h / 6.0);
        p += (dp1 + dp2 * 2.0 + dp3 * 2.0 + dp4) * (h / 6.0);
        v += (dv1 + dv2 * 2.0 + dv3 * 2.0 + dv4) * (h / 6.0);
        k += 2;
        res.push((b.t.as_secs_f64(), p));
    }
    res
}

#[test]
fn noise_free_imu_integrates_to_the_true_trajectory() {
    for kind in [
        TrajectoryKind::Figure8,
        TrajectoryKind::Aggressive,
        TrajectoryKind::Thesis,
    ] {
        let mut cfg = SimConfig::small(kind, 10.0);
        cfg.imu.noise = ImuNoise::off();
        cfg.camera.width = 8;
        cfg.camera.height = 6;
        cfg.camera.rate_hz = 1.0;
        cfg.map.spacing_m = 0.2;
        let out = simulate(&cfg).unwrap();
        let mut worst: f64 = 0.0;
        for (t, p) in integrate(&out, cfg.imu.gravity_mps2) {
            worst = worst.max((out.trajectory.flight(t).position - p).norm());
        }
        assert!(worst < 1e-3, "{kind:?}: {worst} m");
        let last = out.sequence.ground_truth.last().unwrap().t.as_secs_f64();
        assert!((last - 10.0).abs() < 1e-9);
    }
}

fn fingerprint(out: &SimOutput) -> Vec<u64> {
    let s = &out.sequence;
    let mut v = Vec::new();
    for f in &s.frames {
        v.push(f.t.nanos() as u64);
        v.extend(f.cloud.points.iter().flat_map(|p| {
            [
                p.x.to_bits() as u64,
                p.y.to_bits() as u64,
                p.z.to_bits() as u64,
            ]
        }));
    }
    for r in s.imu.iter().chain(&s.calibration) {
        let m = r.sample.mag.unwrap_or_default();
        let q = r.orientation.quaternion().coords;
        v.extend(
            [r.sample.accel, r.sample.gyro, m]
                .iter()
                .flat_map(|x| x.iter().map(|c| c.to_bits())),
        );
        v.extend(q.iter().map(|c| c.to_bits()));
    }
    v.extend(out.map.points.iter().flat_map(|p| {
        [
            p.x.to_bits() as u64,
            p.y.to_bits() as u64,
            p.z.to_bits() as u64,
        ]
    }));
    v.extend(out.flying_pixels.iter().flatten().map(|&i| i as u64));
    v.extend(s.origin.to_homogeneous().iter().map(|c| c.to_bits()));
    v
}

#[test]
fn seeded_runs_are_identical_and_seeds_differ() {
    let mut cfg = SimConfig::small(TrajectoryKind::Figure8, 1.0);
    cfg.camera.width = 80;
    cfg.camera.height = 60;
    cfg.map.spacing_m = 0.05;
    cfg.origin_error = Some(OriginError::default());
    let a = fingerprint(&simulate(&cfg).unwrap());
    let b = fingerprint(&simulate(&cfg).unwrap());
    assert_eq!(a, b);
    cfg.seed = 2;
    let c = fingerprint(&simulate(&cfg).unwrap());
    assert_ne!(a, c);
}

#[test]
fn aggressive_flight_meets_its_stated_minimums() {
    for seed in 0..3 {
        let cfg = SimConfig {
            seed,
            ..SimConfig::small(TrajectoryKind::Aggressive, 10.0)
        };
        let out_tr = maploc_sim::Trajectory::new(
            cfg.trajectory,
            maploc_sim::Scene::build(SceneKind::Room, true, &mut rand_seed(seed)).area,
        );
        let (mut v, mut a, mut yaw_rate) = (0.0f64, 0.0f64, 0.0f64);
        for k in 0..2500 {
            let s = out_tr.flight(k as f64 * 0.004);
            v = v.max(s.velocity.norm());
            a = a.max(s.acceleration.norm());
            yaw_rate = yaw_rate.max(s.omega_world().z.abs());
        }
        assert!(
            v >= 1.5 && a >= 5.0 && yaw_rate >= 120f64.to_radians(),
            "{v} m/s {a} m/s2 {} deg/s",
            yaw_rate.to_degrees()
        );
    }
}

fn rand_seed(seed: u64) -> rand_chacha::ChaCha8Rng {
    let mut r = <rand_chacha::ChaCha8Rng as rand::SeedableRng>::seed_from_u64(seed);
    r.set_stream(1);
    r
}

#[test]
fn every_flight_stays_clear_of_the_scene_and_sees_structure() {
    for scene in [SceneKind::Room, SceneKind::Corridor] {
        for kind in [
            TrajectoryKind::Thesis,
            TrajectoryKind::Hover,
            TrajectoryKind::Figure8,
            TrajectoryKind::Aggressive,
        ] {
            for seed in 0..3 {
                let mut cfg = SimConfig {
                    seed,
                    scene,
                    ..SimConfig::small(kind, 10.0)
                };
                cfg.camera.width = 40;
                cfg.camera.height = 30;
                cfg.camera.rate_hz = 2.0;
                cfg.map.spacing_m = 0.2;
                let out = simulate(&cfg).unwrap();
                for k in 0..1000 {
                    let p = out.trajectory.pose(k as f64 * 0.01).translation.vector;
                    let c = out.scene.clearance(&p);
                    assert!(c > 0.3, "{scene:?} {kind:?} seed {seed}: {c} m at {p:?}");
                }
                // The corridor's walls come within the minimum range when the yaw swings.
                let need = if scene == SceneKind::Room { 0.4 } else { 0.3 };
                for f in &out.sequence.frames {
                    let valid = f.cloud.count_finite() as f64 / f.cloud.len() as f64;
                    assert!(
                        valid > need,
                        "{scene:?} {kind:?} seed {seed}: {valid} valid at {:?}",
                        f.t
                    );
                }
            }
        }
    }
}

#[test]
fn tilted_map_is_tilted_and_the_origin_sees_gravity_in_it() {
    let mut cfg = SimConfig::small(TrajectoryKind::Hover, 0.5);
    cfg.map_tilt = Some(MapTilt::default());
    cfg.imu.noise = ImuNoise::off();
    cfg.map.spacing_m = 0.1;
    let out = simulate(&cfg).unwrap();
    let g = out.gravity_map.normalize();
    let angle = g.dot(&-Vector3::z()).acos().to_degrees();
    assert!(angle > 10.0, "gravity is only {angle} deg off MAP -z");
    // At rest the accelerometer reads "up": the origin rotates it onto -gravity in MAP.
    let up = out.sequence.origin.rotation * out.sequence.calibration[0].sample.accel;
    assert!((up.normalize() + g).norm() < 1e-9);
}

#[test]
fn kidnap_jumps_the_truth_but_not_the_imu() {
    let mut cfg = SimConfig::small(TrajectoryKind::Figure8, 8.0);
    cfg.kidnap = Some(Kidnap {
        t_s: 4.0,
        ..Kidnap::default()
    });
    cfg.imu.noise = ImuNoise::off();
    cfg.camera.width = 40;
    cfg.camera.height = 30;
    cfg.map.spacing_m = 0.2;
    let out = simulate(&cfg).unwrap();
    let j = out.kidnap.expect("a jump");
    assert!(j.translation_m >= 0.5 && j.rotation_rad >= 30f64.to_radians());
    let gt = &out.sequence.ground_truth;
    let k = gt.iter().position(|s| s.t == j.t).unwrap();
    let (dt, dr) = pose_distance(&gt[k - 1].pose, &gt[k].pose);
    assert!(dt >= 0.5 && dr >= 30f64.to_radians(), "{dt} m {dr} rad");
    // The accelerometer and gyro change no more across the jump than between any other
    // neighbouring samples.
    let imu = &out.sequence.imu;
    let step = |i: usize| {
        (imu[i].sample.accel - imu[i - 1].sample.accel).norm()
            + (imu[i].sample.gyro - imu[i - 1].sample.gyro).norm()
    };
    assert!(step(k) < 0.05, "{}", step(k));
}

#[test]
fn wrong_origin_has_the_requested_error_and_the_true_one_is_kept() {
    let mut cfg = SimConfig::small(TrajectoryKind::Hover, 0.5);
    cfg.origin_error = Some(OriginError {
        translation_m: 0.05,
        rotation_deg: 3.0,
    });
    cfg.map.spacing_m = 0.1;
    let out = simulate(&cfg).unwrap();
    let (dt, dr) = pose_distance(&out.true_origin, &out.sequence.origin);
    assert!(
        (dt - 0.05).abs() < 1e-12 && (dr.to_degrees() - 3.0).abs() < 1e-9,
        "{dt} {dr}"
    );
    let (dt, dr) = pose_distance(&out.true_origin, &out.sequence.ground_truth[0].pose);
    assert!(dt < 1e-12 && dr < 1e-12);
}

#[test]
fn late_camera_stamps_are_offset_from_render_times() {
    for offset in [0.012, -0.02] {
        let mut cfg = SimConfig::small(TrajectoryKind::Hover, 0.5);
        cfg.camera.time_offset_s = offset;
        cfg.camera.width = 16;
        cfg.camera.height = 12;
        cfg.map.spacing_m = 0.2;
        let out = simulate(&cfg).unwrap();
        for (f, r) in out.sequence.frames.iter().zip(&out.frame_render_times) {
            assert_eq!(f.t.nanos() - r.nanos(), (offset * 1e9).round() as i64);
        }
        let first_imu = out.sequence.imu[0].sample.t.nanos();
        let first_frame = out.sequence.frames[0].t.nanos();
        assert_eq!(
            first_imu.min(first_frame),
            0,
            "sequence zero is the first sample"
        );
    }
}

#[test]
fn bad_configs_name_the_field() {
    let mut cfg = SimConfig::small(TrajectoryKind::Hover, 1.0);
    cfg.camera.width = 0;
    let e = simulate(&cfg).unwrap_err().to_string();
    assert!(e.contains("camera.width"), "{e}");
    let mut cfg = SimConfig::small(TrajectoryKind::Hover, -1.0);
    assert!(simulate(&cfg)
        .unwrap_err()
        .to_string()
        .contains("duration_s"));
    cfg.duration_s = 1.0;
    cfg.kidnap = Some(Kidnap {
        t_s: 3.0,
        ..Kidnap::default()
    });
    assert!(simulate(&cfg)
        .unwrap_err()
        .to_string()
        .contains("kidnap.t_s"));
    cfg.kidnap = Some(Kidnap {
        t_s: 0.5,
        min_translation_m: 50.0,
        ..Kidnap::default()
    });
    cfg.map.spacing_m = 0.2;
    let e = simulate(&cfg).unwrap_err();
    assert!(
        matches!(e, SimError::Kidnap { .. }) && e.to_string().contains("0.5 s"),
        "{e}"
    );
}

/// Worst angle between the recorded orientation and the true attitude, and that at the end
/// of the rest recording, degrees.
fn madgwick_errors(cfg: &SimConfig) -> (f64, f64) {
    let out = simulate(cfg).unwrap();
    let cal = out.sequence.calibration.last().unwrap();
    let at_rest = cal
        .orientation
        .angle_to(&out.trajectory.flight(0.0).rotation)
        .to_degrees();
    let mut worst: f64 = 0.0;
    for r in &out.sequence.imu {
        let tau = (r.sample.t.nanos() - out.clock_shift) as f64 * 1e-9;
        worst = worst.max(
            r.orientation
                .angle_to(&out.trajectory.rotation(tau))
                .to_degrees(),
        );
    }
    (at_rest, worst)
}

#[test]
fn madgwick_orientation_tracks_the_true_attitude_in_enu() {
    // WORLD is ENU with no declination, so the filter's FIX_R_IMU should be R_world_imu.
    let mut cfg = SimConfig::small(TrajectoryKind::Figure8, 10.0);
    cfg.camera.width = 8;
    cfg.camera.height = 6;
    cfg.camera.rate_hz = 1.0;
    cfg.map.spacing_m = 0.2;
    // Gyro only (beta = 0) on exact data: the stamps, rates and initial attitude agree.
    cfg.imu.noise = ImuNoise::off();
    cfg.imu.madgwick.beta = 0.0;
    let (at_rest, worst) = madgwick_errors(&cfg);
    assert!(
        at_rest < 0.01 && worst < 0.2,
        "gyro only: {at_rest} {worst}"
    );
    // The default filter on noisy data while hovering: the accelerometer bias tilts it a
    // little. (In the figure-eight, beta = 0.1 pulls it up to ~6 deg towards the
    // acceleration-disturbed "gravity": that is Madgwick, not the data.)
    cfg.trajectory = TrajectoryKind::Hover;
    cfg.imu.noise = ImuNoise::default();
    cfg.imu.madgwick.beta = 0.1;
    let (at_rest, worst) = madgwick_errors(&cfg);
    assert!(at_rest < 1.0 && worst < 1.5, "hover: {at_rest} {worst}");
}

#[test]
fn frames_use_the_configured_intrinsics() {
    let mut cfg = SimConfig::small(TrajectoryKind::Hover, 0.2);
    cfg.camera.noise = DepthNoise::off();
    cfg.map.spacing_m = 0.2;
    let k = maploc_geom::Intrinsics {
        fx: 150.0,
        fy: 140.0,
        cx: 83.0,
        cy: 57.5,
    };
    cfg.camera.intrinsics = Some(k);
    let out = simulate(&cfg).unwrap();
    let c = &out.sequence.frames[0].cloud;
    let mut n = 0;
    for v in 0..c.height {
        for u in 0..c.width {
            let p = c.at(u, v);
            if is_finite(p) {
                let (pu, pv) = (
                    k.fx * p.x as f64 / p.z as f64 + k.cx,
                    k.fy * p.y as f64 / p.z as f64 + k.cy,
                );
                assert!(
                    (pu - u as f64).abs() < 1e-3 && (pv - v as f64).abs() < 1e-3,
                    "({u}, {v}) -> ({pu}, {pv})"
                );
                n += 1;
            }
        }
    }
    assert!(n > 1000);
    // Without an override the Xtion's VGA intrinsics are scaled to the resolution.
    let d = SimConfig::small(TrajectoryKind::Hover, 0.2)
        .camera
        .intrinsics();
    let vga = maploc_geom::Intrinsics::xtion_vga();
    assert!(
        (d.fx - vga.fx / 4.0).abs() < 1e-12
            && (d.cx - 80.0).abs() < 1e-12
            && (d.cy - 60.0).abs() < 1e-12
    );
}

#[test]
fn depth_frames_project_back_to_the_clouds() {
    let mut cfg = SimConfig::small(TrajectoryKind::Figure8, 0.5);
    cfg.map.spacing_m = 0.2;
    let out = simulate(&cfg).unwrap();
    let mut cloud = PointCloud::new();
    for i in 0..out.sequence.frames.len() {
        let d = out.depth_frame(i).unwrap();
        maploc_cloud::projection::project_depth(&d, &Default::default(), &mut cloud);
        let orig = &out.sequence.frames[i].cloud;
        assert_eq!((cloud.width, cloud.height), (orig.width, orig.height));
        for (a, b) in cloud.points.iter().zip(&orig.points) {
            assert_eq!(is_finite(a), is_finite(b));
            if is_finite(a) {
                assert!((a - b).norm() < 1e-4, "{a:?} vs {b:?}");
            }
        }
    }
    assert!(out.depth_frame(out.sequence.frames.len()).is_none());
}
