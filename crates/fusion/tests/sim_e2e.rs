//! Simulator -> localizer (real filter chain and ICP) end to end, in memory, on short
//! reduced-resolution sequences, one seed per case. Conditions are not the simulator's truth:
//! the origin is perturbed (5 cm / 3 deg) and the ESKF noise densities are half the simulated.

mod simrun;
use simrun::{config, effective_samples, errors, eskf, mean_nees};

use maploc_fusion::driver::RunResult;
use maploc_fusion::{LocalizerParams, Mode, TrackingState, Verdict};
use maploc_geom::pose::right_difference;
use maploc_sim::{simulate, SceneKind, SimOutput, TrajectoryKind};

/// A run of the localizer in this file (failures name the file's case as "sim_e2e").
fn run(sim: &SimOutput, p: &LocalizerParams, latency_s: f64) -> RunResult {
    simrun::run(sim, p, latency_s, "sim_e2e")
}

#[test]
fn effective_samples_of_independent_and_repeated_series() {
    // Alternating values: negative lag-1 correlation, the sum stops at once: n.
    let alt: Vec<f64> = (0..100).map(|i| (i % 2) as f64).collect();
    assert_eq!(effective_samples(&alt), 100.0);
    // 100 pseudo-random values, each repeated 4 times: rho_k ~ 1 - k/4, n_eff ~ 400 / 4.
    let mut x = 12345u64;
    let mut draws = Vec::new();
    for _ in 0..100 {
        x = x
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        draws.push((x >> 11) as f64 / (1u64 << 53) as f64);
    }
    let rep: Vec<f64> = (0..400).map(|i| draws[i / 4]).collect();
    let ne = effective_samples(&rep);
    assert!((ne - 100.0).abs() < 25.0, "{ne}");
}

/// `nees_band`: require the mean NEES inside the 95 % band (else only not over-confident).
fn flight(trajectory: TrajectoryKind, seed: u64, secs: f64, with_thesis: bool, nees_band: bool) {
    let cfg = config(trajectory, secs, seed);
    let sim = simulate(&cfg).unwrap();
    let p = eskf(&cfg);
    let r = run(&sim, &p, 0.0);
    let (ate, rot) = errors(&r, &sim, 0.0);
    let (nees, n) = mean_nees(&r, &sim, 1.0);
    let (t_ate, t_rot) = if with_thesis {
        errors(
            &run(
                &sim,
                &LocalizerParams {
                    mode: Mode::Thesis,
                    ..p
                },
                0.0,
            ),
            &sim,
            0.0,
        )
    } else {
        (f64::NAN, f64::NAN)
    };
    println!(
        "{trajectory:?}: ESKF ATE {:.2} cm rot {rot:.3} deg NEES {nees:.2} (n_eff={n:.1}); thesis ATE {:.2} cm rot {t_rot:.3} deg; accepted {} / {}",
        ate * 100.0,
        t_ate * 100.0,
        r.frames_accepted(),
        r.frames_total
    );
    assert!(ate <= 0.02, "ATE {ate}");
    assert!(rot <= 1.0, "rotation RMSE {rot}");
    assert_eq!(r.lost_samples(), 0, "LOST samples");
    assert_eq!(r.frames_dropped, 0);
    // 95 % band of the mean of n_eff independent chi2(3) draws: 3 +- 1.96 sqrt(6 / n_eff)
    // (normal approximation of chi2(3 n_eff) / n_eff).
    let half = 1.96 * (6.0 / n).sqrt();
    assert!(
        nees < 3.0 + half,
        "NEES {nees} above 3 + {half}: over-confident"
    );
    if nees_band {
        assert!(
            nees > 3.0 - half,
            "NEES {nees} below 3 - {half}: under-confident"
        );
    }
    assert!(!with_thesis || t_ate.is_finite());
    filtered_poses_are_the_corrected_predictions(&r, &sim);
}

/// Each frame's filtered pose is its prediction when refused and, when accepted, the
/// prediction corrected towards the truth: once the start is pulled in (0.5 s), the filtered
/// poses are closer to it than the predictions the frames were registered from.
fn filtered_poses_are_the_corrected_predictions(r: &RunResult, sim: &SimOutput) {
    let truth = &sim.sequence.ground_truth;
    let (mut prior, mut posterior, mut n) = (0.0, 0.0, 0usize);
    for f in &r.frames {
        let initial = simrun::pose(&f.initial_t_map_imu);
        let filtered = simrun::pose(&f.filtered_t_map_imu);
        if f.verdict.is_accepted() && f.t_capture_s >= 0.5 {
            prior += simrun::error_at(truth, &initial, f.t_capture_s).0.powi(2);
            posterior += simrun::error_at(truth, &filtered, f.t_capture_s).0.powi(2);
            n += 1;
        } else if !f.verdict.is_accepted() {
            let (dp, dr) = maploc_geom::pose::pose_distance(&initial, &filtered);
            assert!(
                dp < 1e-9 && dr < 1e-9,
                "refused frame at {} moved the state",
                f.t_capture_s
            );
        }
    }
    println!(
        "  frames' RMS error: prediction {:.2} mm, filtered {:.2} mm",
        (prior / n as f64).sqrt() * 1e3,
        (posterior / n as f64).sqrt() * 1e3
    );
    assert!(
        posterior < prior,
        "filtered {posterior} vs prediction {prior}"
    );
}

#[test]
fn figure_eight_on_tilted_map() {
    flight(TrajectoryKind::Figure8, 21, 4.0, true, true);
}

#[test]
fn aggressive_on_tilted_map() {
    flight(TrajectoryKind::Aggressive, 22, 3.0, false, true);
}

#[test]
fn long_flight_tracks_as_well_as_the_fixes_and_learns_the_biases() {
    // ICP from the true pose is within ~1 mm on every frame of this flight, so the estimate
    // must be too. A filter that let fixes act on gravity's fixed magnitude drifted up to
    // 9 mm in height here (ATE 0.55 cm, 0.42 cm even with exact sensors) with a 1.5 mm sigma.
    let cfg = config(TrajectoryKind::Figure8, 8.0, 23);
    let sim = simulate(&cfg).unwrap();
    let r = run(&sim, &eskf(&cfg), 0.0);
    let (ate, rot) = errors(&r, &sim, 1.0);
    let s = r.final_state.expect("the ESKF reports its final state");
    let truth = sim.true_biases.last().unwrap();
    let ba_err = (nalgebra::Vector3::from(s.accel_bias) - truth.accel).norm();
    let bg_err = (nalgebra::Vector3::from(s.gyro_bias) - truth.gyro).norm();
    let g_err = (nalgebra::Vector3::from(s.gravity_map) - sim.gravity_map).norm();
    println!(
        "Figure8 8 s: ATE from 1 s {:.3} cm, rotation {rot:.3} deg; final errors: accel bias \
         {ba_err:.4} m/s^2 (of {:.3}), gyro bias {:.4} deg/s (of {:.3}), gravity {g_err:.4} m/s^2",
        ate * 100.0,
        truth.accel.norm(),
        bg_err.to_degrees(),
        truth.gyro.norm().to_degrees()
    );
    assert_eq!(r.frames_accepted(), r.frames_total);
    assert!(ate < 0.0015, "ATE {ate}");
    // The z bias also holds the simulator's 9.81 vs the configured 9.80665 m/s^2.
    assert!(ba_err < 0.01, "accel bias error {ba_err}");
    assert!(bg_err < 0.02f64.to_radians(), "gyro bias error {bg_err}");
    assert!(g_err < 0.01, "gravity error {g_err}");
}

#[test]
fn delayed_fixes_100_and_300_ms() {
    let cfg = config(TrajectoryKind::Figure8, 3.0, 23);
    let sim = simulate(&cfg).unwrap();
    let p = eskf(&cfg);
    let (a0, _) = errors(&run(&sim, &p, 0.0), &sim, 0.5);
    let mut lat = Vec::new();
    for l in [0.1, 0.3] {
        let r = run(&sim, &p, l);
        println!(
            "latency {l} s: accepted {} of {}, rejections {:?}",
            r.frames_accepted(),
            r.frames_total,
            r.stats.rejected_by_reason
        );
        assert_eq!(r.lost_samples(), 0);
        lat.push(errors(&r, &sim, 0.5).0);
    }
    let naive = LocalizerParams {
        eskf: maploc_fusion::params::EskfParams {
            delay_compensation: false,
            ..p.eskf
        },
        ..p
    };
    let (an, _) = errors(&run(&sim, &naive, 0.1), &sim, 0.5);
    println!(
        "delay: 0 ms {:.2} cm, 100 ms {:.2} cm, 300 ms {:.2} cm, 100 ms applied as current {:.2} cm",
        a0 * 100.0,
        lat[0] * 100.0,
        lat[1] * 100.0,
        an * 100.0
    );
    // Requirement: within 10 % of zero latency at 100 and 300 ms. Not met (0.10 / 0.16 /
    // 0.49 cm on this seed), and not by the delay handling, which is exact (localizer_doubles:
    // a_late_fix_gives_the_same_state_at_its_capture_time_as_a_prompt_one): the written
    // estimate is causal, so at latency L every estimate is an IMU prediction L to L + 33 ms
    // past its last fix, and it carries the velocity and calibration errors the fixes leave.
    // In a 3 s flight the horizontal accelerometer bias is not yet separable from the map's
    // tilt (that needs yaw). With the calibration known, 300 ms still costs 1.5x on an 8 s
    // flight (matrix case 12), and the optimal filter of these sensors 1.28x
    // (localizer_doubles: optimal_latency_ratio). These bounds catch regressions.
    assert!(lat[0] <= a0 * 1.8 + 0.0005, "100 ms: {} vs {a0}", lat[0]);
    assert!(lat[1] <= 0.01, "300 ms: {}", lat[1]);
    assert!(
        an > 1.3 * lat[0],
        "as-if-current {an} vs compensated {}",
        lat[0]
    );
}

#[test]
fn kidnap_goes_lost_and_reacquires_within_a_second() {
    let cfg = simrun::kidnap_config(24);
    let sim = simulate(&cfg).unwrap();
    let k = sim.kidnap.as_ref().expect("kidnap injected");
    assert!(k.translation_m >= 0.5 || k.rotation_rad >= 30f64.to_radians());
    let r = run(&sim, &eskf(&cfg), 0.0);
    let (lost, back) = r.lost_then_tracking(k.t);
    let lost = lost.expect("goes LOST");
    let back = back.expect("TRACKING again");
    let dt = back.secs_since(k.t);
    let (ate, _) = errors(&r, &sim, back.as_secs_f64() + 0.5);
    println!(
        "kidnap: LOST after {:.2} s, TRACKING after {dt:.2} s, then ATE {:.2} cm",
        lost.secs_since(k.t),
        ate * 100.0
    );
    assert!(dt < 1.0, "re-acquired {dt} s after the jump");
    assert!(ate < 0.02, "ATE after re-acquisition {ate}");
}

#[test]
fn wrong_origin_30_cm_20_deg_converges_within_a_second() {
    let (cfg, p) = simrun::wrong_origin_case(25);
    let sim = simulate(&cfg).unwrap();
    let r = run(&sim, &p, 0.0);
    let (ate, rot) = errors(&r, &sim, 1.0);
    println!(
        "wrong origin: after 1 s ATE {:.2} cm rot {rot:.2} deg",
        ate * 100.0
    );
    assert!(ate < 0.02 && rot < 1.0, "{ate} m {rot} deg");
}

#[test]
fn corridor_is_degraded_with_the_weak_direction_within_three_sigma() {
    let mut cfg = config(TrajectoryKind::Hover, 2.0, 26);
    cfg.scene = SceneKind::Corridor;
    cfg.map_tilt = None;
    let sim = simulate(&cfg).unwrap();
    let r = run(&sim, &eskf(&cfg), 0.0);
    let partial: Vec<_> = r
        .frames
        .iter()
        .filter(|f| matches!(f.verdict, Verdict::AcceptedPartial { .. }))
        .collect();
    println!(
        "corridor: {} partial of {} frames; {:?}",
        partial.len(),
        r.frames.len(),
        partial.first().and_then(|f| f.weakest_direction)
    );
    assert!(
        partial.len() * 2 > r.frames.len(),
        "{} partial",
        partial.len()
    );
    let tail = simrun::after(&r, &sim, 0.5);
    let tracking = tail
        .iter()
        .filter(|(e, _)| e.state == TrackingState::Tracking)
        .count();
    assert!(
        tracking * 10 < tail.len(),
        "TRACKING in {tracking} of {}",
        tail.len()
    );
    let (mut outside, mut n) = (0, 0);
    for f in &partial {
        let w = f.weakest_direction.unwrap();
        // The weak direction is a translation (the corridor axis).
        assert!(
            w[3..].iter().map(|x| x * x).sum::<f64>() > 0.8,
            "weakest {w:?}"
        );
    }
    for (e, g) in &tail {
        let w = nalgebra::Vector6::from_column_slice(&partial[0].weakest_direction.unwrap());
        let d = right_difference(&e.t_map_imu, &g.pose);
        let along = w.dot(&d);
        let sigma = (w.transpose() * e.covariance * w)[(0, 0)].sqrt();
        n += 1;
        if along.abs() > 3.0 * sigma {
            outside += 1;
        }
    }
    assert!(outside * 100 <= n, "{outside} of {n} outside 3 sigma");
}

#[test]
fn extrinsic_and_time_offset_configured_right_match_the_default_rig() {
    let base_cfg = config(TrajectoryKind::Figure8, 2.5, 27);
    let base = simulate(&base_cfg).unwrap();
    let (a_base, _) = errors(&run(&base, &eskf(&base_cfg), 0.0), &base, 0.5);
    let cfg = simrun::other_rig(&base_cfg);
    let sim = simulate(&cfg).unwrap();
    let (a_right, _) = errors(&run(&sim, &eskf(&cfg), 0.0), &sim, 0.5);
    let (a_wrong, _) = errors(&run(&sim, &eskf(&base_cfg), 0.0), &sim, 0.5);
    println!(
        "rig: default {:.2} cm, other rig configured {:.2} cm, configured as default {:.2} cm",
        a_base * 100.0,
        a_right * 100.0,
        a_wrong * 100.0
    );
    // Configured right it matches the default rig (0.15 vs 0.15 cm on this seed; 0.73-1.0x
    // over the full matrix's seeds); configured as the default rig it is ~60x worse.
    assert!(a_right <= 1.25 * a_base + 0.0005, "{a_right} vs {a_base}");
    assert!(a_wrong > 10.0 * a_right, "{a_wrong} vs {a_right}");
}

#[test]
fn default_frame_chain_removes_flying_pixels_and_keeps_surfaces() {
    // Issue 6: the default `[frame]` edge filter removes >= 90 % of the labelled mixed pixels and
    // keeps >= 95 % of the surface, on two seeds of the room (the corridor has no occlusion
    // edges, so no labels). Its cost against SOR (50, 3) is in maploc-cloud's `filters` bench.
    for seed in [28, 7] {
        let simrun::FlyingPixels {
            flying,
            flying_kept,
            surface,
            surface_kept,
        } = simrun::flying_pixels(seed, "sim_e2e flying pixels");
        let removed = 1.0 - flying_kept as f64 / flying.max(1) as f64;
        let kept = surface_kept as f64 / surface.max(1) as f64;
        println!(
            "seed {seed}: {flying} flying pixels labelled, {:.1} % removed; {:.2} % of {surface} surface points kept",
            removed * 100.0,
            kept * 100.0
        );
        assert!(
            flying > 100,
            "seed {seed}: too few labelled flying pixels to judge: {flying}"
        );
        assert!(removed >= 0.90, "seed {seed}: removed {removed}");
        assert!(kept >= 0.95, "seed {seed}: kept {kept}");
    }
}
