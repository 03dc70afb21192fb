//! The imperfections of real data, one switch at a time: each does what it says, in figures
//! that can be checked by hand.

mod common;
use common::Grid;

use maploc_geom::pose::pose_distance;
use maploc_geom::{cloud::is_finite, Pose};
use maploc_sim::{
    simulate, Clutter, DepthNoise, ExtrinsicError, ImuAxisErrors, ImuNoise, MapTilt,
    Misregistration, SimConfig, SimOutput, TimeOffsetError, TrajectoryKind,
};
use nalgebra::{Point3, Vector3};

/// A cheap sequence: 80x60 depth at 5 Hz, a 5 cm noise-free map.
fn quick(trajectory: TrajectoryKind, secs: f64) -> SimConfig {
    let mut c = SimConfig::small(trajectory, secs);
    c.camera.width = 80;
    c.camera.height = 60;
    c.camera.rate_hz = 5.0;
    c.map.spacing_m = 0.05;
    c.map.noise_m = 0.0;
    c
}

fn v3(p: &maploc_geom::Point) -> Vector3<f64> {
    Vector3::new(p.x as f64, p.y as f64, p.z as f64)
}

/// True `T_world_cam` of frame `j` (the extrinsic the frames were rendered with).
fn t_world_cam(out: &SimOutput, j: usize) -> Pose {
    let tau = (out.frame_render_times[j].nanos() - out.clock_shift) as f64 * 1e-9;
    out.trajectory.pose(tau) * out.true_t_imu_cam
}

#[test]
fn misregistration_moves_every_map_point_by_the_field_within_its_range() {
    let mut cfg = quick(TrajectoryKind::Hover, 0.4);
    let plain = simulate(&cfg).unwrap();
    cfg.map.misregistration = Some(Misregistration::default());
    let moved = simulate(&cfg).unwrap();
    let field = moved.misregistration.as_ref().unwrap();
    assert_eq!(plain.map.len(), moved.map.len());
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for (a, b) in plain.map.points.iter().zip(&moved.map.points) {
        let d = v3(b) - v3(a);
        // The map moved by the field at the true point (f32 storage: ~1e-6 m).
        assert!((d - field.displacement(&v3(a))).norm() < 1e-5);
        lo = lo.min(d.norm());
        hi = hi.max(d.norm());
    }
    println!("map points moved {:.2}..{:.2} cm", lo * 100.0, hi * 100.0);
    assert!(lo >= 0.01 - 1e-5 && hi <= 0.04 + 1e-5, "{lo} {hi}");
    // Varying over the room: at least a third of the configured spread shows on the map.
    assert!(hi - lo > 0.01, "{lo} {hi}");
    // Everywhere in the room, not only on the surfaces.
    let s = &moved.scene.shell;
    for i in 0..=10 {
        for j in 0..=10 {
            for k in 0..=10 {
                let q = Vector3::new(i as f64, j as f64, k as f64) / 5.0 - Vector3::repeat(1.0);
                let p = s.center + s.rotation() * s.half.component_mul(&q);
                let d = field.displacement(&p).norm();
                assert!((0.01 - 1e-12..=0.04 + 1e-12).contains(&d), "{d} at {p}");
            }
        }
    }
}

#[test]
fn map_consistent_truth_is_the_truth_without_misregistration() {
    let mut cfg = quick(TrajectoryKind::Figure8, 0.6);
    cfg.map_tilt = Some(MapTilt::default());
    let out = simulate(&cfg).unwrap();
    assert_eq!(out.map_consistent_truth, out.sequence.ground_truth);
    assert_eq!(out.sequence.origin, out.true_origin);
}

#[test]
fn a_pure_rigid_offset_moves_the_map_consistent_truth_by_it() {
    // min = max: the field is the translation t0 alone, |t0| = 2 cm.
    let mut cfg = quick(TrajectoryKind::Figure8, 0.6);
    cfg.map_tilt = Some(MapTilt::default());
    cfg.map.misregistration = Some(Misregistration {
        min_m: 0.02,
        max_m: 0.02,
        ..Misregistration::default()
    });
    let out = simulate(&cfg).unwrap();
    let t0 = out.misregistration.as_ref().unwrap().rigid();
    assert!(t0.rotation.angle() < 1e-15);
    let shift_map = out.t_map_world.rotation * t0.translation.vector;
    assert!((shift_map.norm() - 0.02).abs() < 1e-12);
    for (m, g) in out
        .map_consistent_truth
        .iter()
        .zip(&out.sequence.ground_truth)
    {
        assert_eq!(m.t, g.t);
        let d = m.pose.translation.vector - g.pose.translation.vector;
        assert!((d - shift_map).norm() < 1e-6, "{d} vs {shift_map}");
        assert!(m.pose.rotation.angle_to(&g.pose.rotation) < 1e-7);
    }
    // origin.txt is the start in the map's terms.
    assert_eq!(out.sequence.origin, out.map_consistent_truth[0].pose);

    // rigid_share = 1: a rotation about the room's centre too; still one rigid motion M.
    cfg.map.misregistration = Some(Misregistration {
        rigid_share: 1.0,
        ..Misregistration::default()
    });
    let out = simulate(&cfg).unwrap();
    let m = out.misregistration.as_ref().unwrap().rigid();
    assert!(m.rotation.angle() > 1e-4, "{}", m.rotation.angle());
    let m_map = out.t_map_world * m * out.t_map_world.inverse();
    for (mc, g) in out
        .map_consistent_truth
        .iter()
        .zip(&out.sequence.ground_truth)
    {
        let (dt, dr) = pose_distance(&mc.pose, &(m_map * g.pose));
        assert!(dt < 1e-6 && dr < 1e-7, "{dt} {dr}");
    }
}

#[test]
fn the_map_consistent_pose_fits_the_misregistered_map_better_than_the_true_one() {
    let mut cfg = quick(TrajectoryKind::Figure8, 1.0);
    cfg.camera.noise = DepthNoise::off();
    cfg.map.misregistration = Some(Misregistration::default());
    let out = simulate(&cfg).unwrap();
    let field = out.misregistration.as_ref().unwrap();
    for j in [0, 2, 4] {
        let truth = t_world_cam(&out, j);
        let t = out.frame_render_times[j];
        let i = out.sequence.ground_truth.partition_point(|g| g.t < t);
        let g = &out.sequence.ground_truth[i];
        assert_eq!(g.t, t, "frames at IMU stamps");
        // MAP = WORLD (no tilt): the map-consistent camera pose.
        let mc = out.map_consistent_truth[i].pose * g.pose.inverse() * truth;
        let rms = |t_cam: &Pose| {
            let (mut s, mut n) = (0.0, 0usize);
            for p in out.sequence.frames[j]
                .cloud
                .points
                .iter()
                .filter(|p| is_finite(p))
            {
                let w = (truth * Point3::from(v3(p))).coords;
                let in_map = field.apply(&w);
                s += ((t_cam * Point3::from(v3(p))).coords - in_map).norm_squared();
                n += 1;
            }
            (s / n as f64).sqrt()
        };
        let (r_true, r_mc) = (rms(&truth), rms(&mc));
        println!(
            "frame {j}: residual {:.2} cm at the true pose, {:.2} cm at the map-consistent one",
            r_true * 100.0,
            r_mc * 100.0
        );
        assert!(r_true > 0.01 && r_mc < 0.3 * r_true, "{r_true} {r_mc}");
    }
}

#[test]
fn clutter_covers_its_share_of_the_frames_and_is_not_in_the_map() {
    for seed in [1, 2, 3] {
        let mut cfg = quick(TrajectoryKind::Figure8, 4.0);
        cfg.seed = seed;
        cfg.camera.noise = DepthNoise::off();
        cfg.map.spacing_m = 0.02;
        cfg.clutter = Some(Clutter::default());
        let out = simulate(&cfg).unwrap();
        assert!(!out.scene.clutter.is_empty());
        let grid = Grid::new(&out.map, 0.1);
        let mut shares = Vec::new();
        let (mut on, mut on_far, mut off, mut off_near) = (0usize, 0usize, 0usize, 0usize);
        for (j, f) in out.sequence.frames.iter().enumerate() {
            let labels = &out.clutter_pixels[j];
            let valid = f.cloud.count_finite();
            shares.push(labels.len() as f64 / valid as f64);
            let t = t_world_cam(&out, j);
            let mut is_clutter = vec![false; f.cloud.len()];
            for &i in labels {
                assert!(is_finite(&f.cloud.points[i as usize]));
                is_clutter[i as usize] = true;
            }
            for (i, p) in f
                .cloud
                .points
                .iter()
                .enumerate()
                .filter(|(_, p)| is_finite(p))
            {
                let near = grid.nearest(&(t * Point3::from(v3(p))).coords) < 0.02;
                if is_clutter[i] {
                    on += 1;
                    on_far += !near as usize;
                } else {
                    off += 1;
                    off_near += near as usize;
                }
            }
        }
        let mean = shares.iter().sum::<f64>() / shares.len() as f64;
        println!(
            "seed {seed}: {} objects, clutter share mean {:.1} % (frames {:.1}..{:.1} %), \
             {:.1} % of clutter points off the map, {:.1} % of the rest on it",
            out.scene.clutter.len(),
            mean * 100.0,
            shares.iter().cloned().fold(f64::INFINITY, f64::min) * 100.0,
            shares.iter().cloned().fold(0.0, f64::max) * 100.0,
            100.0 * on_far as f64 / on as f64,
            100.0 * off_near as f64 / off as f64
        );
        assert!((0.10..=0.25).contains(&mean), "seed {seed}: {mean}");
        // Clutter is absent from the map (but for where it stands on the floor or touches
        // a wall); everything else is on it.
        assert!(on_far as f64 > 0.9 * on as f64, "{on_far} of {on}");
        assert!(off_near as f64 > 0.99 * off as f64, "{off_near} of {off}");
        // And it keeps clear of the flight.
        for k in 0..400 {
            let p = out.trajectory.pose(k as f64 * 0.01).translation.vector;
            for b in &out.scene.clutter {
                assert!(b.distance_outside(&p) >= maploc_sim::clutter::PATH_CLEARANCE_M - 1e-9);
            }
        }
    }
}

#[test]
fn scale_factors_show_in_the_rest_and_rotating_traces() {
    let mut cfg = quick(TrajectoryKind::Figure8, 3.0);
    cfg.imu.noise = ImuNoise::off();
    cfg.imu.axis_errors = Some(ImuAxisErrors {
        misalignment_deg: 0.0,
        ..ImuAxisErrors::default()
    });
    let out = simulate(&cfg).unwrap();
    let g = cfg.imu.gravity_mps2;
    // At rest, level: the up axis reads g (1 + s_z).
    let rest = out.sequence.calibration[0].sample.accel;
    let s_z = rest.z / g - 1.0;
    println!("accelerometer z scale error {:.3} %", s_z * 100.0);
    assert!((0.005 - 1e-9..=0.02 + 1e-9).contains(&s_z.abs()), "{s_z}");
    assert!(rest.x.abs() < 1e-9 && rest.y.abs() < 1e-9);
    assert!((s_z - (out.imu_axes.accel[(2, 2)] - 1.0)).abs() < 1e-12);
    // Turning: the yaw-rate axis reads (1 + s) times the true rate, whatever the rate.
    let shift = out.clock_shift;
    let mut ratios = Vec::new();
    for r in &out.sequence.imu {
        let tau = (r.sample.t.nanos() - shift) as f64 * 1e-9;
        let w = out.trajectory.flight(tau).omega_body;
        if w.z.abs() > 0.2 {
            ratios.push(r.sample.gyro.z / w.z - 1.0);
        }
    }
    assert!(ratios.len() > 100);
    let s_g = ratios[0];
    println!(
        "gyro z scale error {:.3} % over {} turning samples",
        s_g * 100.0,
        ratios.len()
    );
    assert!((0.005 - 1e-9..=0.02 + 1e-9).contains(&s_g.abs()), "{s_g}");
    assert!(ratios.iter().all(|r| (r - s_g).abs() < 1e-9));
}

#[test]
fn misaligned_axes_are_tilted_by_the_configured_angle() {
    let mut cfg = quick(TrajectoryKind::Hover, 0.4);
    cfg.imu.noise = ImuNoise::off();
    cfg.imu.axis_errors = Some(ImuAxisErrors {
        scale_min: 0.0,
        scale_max: 0.0,
        misalignment_deg: 0.5,
    });
    let out = simulate(&cfg).unwrap();
    for k in [&out.imu_axes.accel, &out.imu_axes.gyro] {
        for i in 0..3 {
            let row = k.row(i).transpose();
            assert!((row.norm() - 1.0).abs() < 1e-12);
            let tilt = row.angle(&Vector3::ith(i, 1.0)).to_degrees();
            assert!((tilt - 0.5).abs() < 1e-9, "{tilt}");
        }
    }
    // At rest, level: gravity leaks into the horizontal axes by at most sqrt(2) g sin(0.5 deg).
    let rest = out.sequence.calibration[0].sample.accel;
    let g = cfg.imu.gravity_mps2;
    let horizontal = rest.xy().norm();
    let bound = 2f64.sqrt() * g * 0.5f64.to_radians().sin();
    println!("rest horizontal reading {horizontal:.4} m/s^2 (bound {bound:.4})");
    assert!(
        horizontal > 1e-4 && horizontal <= bound + 1e-12,
        "{horizontal}"
    );
}

#[test]
fn bias_walk_steps_have_the_configured_density() {
    let mut cfg = quick(TrajectoryKind::Hover, 8.0);
    cfg.camera.rate_hz = 1.0;
    cfg.imu.noise.accel_bias_walk = 1e-3;
    cfg.imu.noise.gyro_bias_walk = 1e-4;
    let out = simulate(&cfg).unwrap();
    let dt = 1.0 / cfg.imu.rate_hz;
    let (mut sa, mut sg, mut n) = (0.0, 0.0, 0.0);
    for w in out.true_biases.windows(2) {
        sa += (w[1].accel - w[0].accel).norm_squared();
        sg += (w[1].gyro - w[0].gyro).norm_squared();
        n += 3.0;
    }
    let (da, dg) = ((sa / n / dt).sqrt(), (sg / n / dt).sqrt());
    assert!((da / 1e-3 - 1.0).abs() < 0.03, "{da}");
    assert!((dg / 1e-4 - 1.0).abs() < 0.03, "{dg}");
}

#[test]
fn an_extrinsic_error_renders_with_the_true_extrinsic_and_configures_the_stated_one() {
    let mut cfg = quick(TrajectoryKind::Hover, 0.4);
    cfg.camera.noise = DepthNoise::off();
    cfg.map.spacing_m = 0.01;
    cfg.extrinsic_error = Some(ExtrinsicError::default());
    let out = simulate(&cfg).unwrap();
    let (dt, dr) = pose_distance(&cfg.t_imu_cam, &out.true_t_imu_cam);
    // The perturbation's translation is in CAM axes on the right: its length is kept.
    assert!(
        (dt - 0.015).abs() < 1e-12 && (dr.to_degrees() - 1.0).abs() < 1e-9,
        "{dt} {dr}"
    );
    assert_eq!(
        cfg.rig().t_imu_cam,
        maploc_geom::Extrinsic::from_pose(&cfg.t_imu_cam)
    );
    let grid = Grid::new(&out.map, 0.1);
    let dist = |t_imu_cam: &Pose| {
        let t = out.t_map_world * out.trajectory.pose(0.0) * t_imu_cam;
        let mut d: Vec<f64> = out.sequence.frames[0]
            .cloud
            .points
            .iter()
            .filter(|p| is_finite(p))
            .map(|p| grid.nearest(&(t * Point3::from(v3(p))).coords))
            .collect();
        d.sort_by(f64::total_cmp);
        d[d.len() / 2]
    };
    let (right, stated) = (dist(&out.true_t_imu_cam), dist(&cfg.t_imu_cam));
    assert!(right < 0.005 && stated > right + 0.005, "{right} {stated}");
}

#[test]
fn a_time_offset_error_stamps_frames_later_than_configured() {
    let mut cfg = quick(TrajectoryKind::Hover, 0.4);
    cfg.camera.time_offset_s = 0.005;
    cfg.time_offset_error = Some(TimeOffsetError { seconds: 0.012 });
    let out = simulate(&cfg).unwrap();
    for (f, r) in out.sequence.frames.iter().zip(&out.frame_render_times) {
        assert_eq!(f.t.nanos() - r.nanos(), 17_000_000);
    }
    assert!((cfg.rig().time_offset + 0.005).abs() < 1e-15);
}

#[test]
fn every_imperfection_on_at_once_simulates_and_round_trips_through_toml() {
    let text = r#"
        seed = 3
        trajectory = "figure8"
        duration_s = 1.0
        [camera]
        width = 40
        height = 30
        rate_hz = 5.0
        [map]
        spacing_m = 0.1
        [map.ghosting]
        [map.misregistration]
        min_m = 0.01
        max_m = 0.03
        [imu.axis_errors]
        scale_max = 0.01
        [clutter]
        fraction = 0.12
        [extrinsic_error]
        [time_offset_error]
        seconds = -0.004
    "#;
    let cfg: SimConfig = toml::from_str(text).unwrap();
    assert_eq!(cfg.map.misregistration.as_ref().unwrap().max_m, 0.03);
    assert_eq!(cfg.imu.axis_errors.as_ref().unwrap().scale_min, 0.005);
    assert_eq!(cfg.time_offset_error.as_ref().unwrap().seconds, -0.004);
    let back: SimConfig = toml::from_str(&toml::to_string(&cfg).unwrap()).unwrap();
    assert_eq!(back, cfg);
    let e = toml::from_str::<SimConfig>("[clutter]\nfractoin = 0.1\n").unwrap_err();
    assert!(e.to_string().contains("fractoin"), "{e}");
    let out = simulate(&cfg).unwrap();
    assert!(!out.scene.clutter.is_empty() && out.misregistration.is_some());
    assert_ne!(out.map_consistent_truth, out.sequence.ground_truth);
}
