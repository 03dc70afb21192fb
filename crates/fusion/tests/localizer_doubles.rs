//! The localizer against test doubles: exact IMU synthesis of an analytic flight over a tilted
//! MAP and a registrar that returns the true pose with noise inside its basin. These check the
//! estimator logic (delays, gates, LOST, re-acquisition, degeneracy) independently of ICP.

mod common;

use common::*;
use maploc_fusion::driver::{self, DriverParams, RunResult};
use maploc_fusion::{Init, Localizer, LocalizerParams, Mode, TrackingState, Verdict};
use maploc_geom::pose::{exp, right_difference};
use maploc_geom::{Pose, Sequence, Vector6};
use nalgebra::Vector3;

fn params(mode: Mode) -> LocalizerParams {
    // Noise densities 2x off the simulated ones (Noise::default).
    let mut p = LocalizerParams {
        mode,
        ..Default::default()
    };
    p.eskf.accel_noise_density = 4.0e-3;
    p.eskf.gyro_noise_density = 1.0e-4;
    p
}

fn run(p: &LocalizerParams, seq: &Sequence, icp: FakeIcp, latency_s: f64) -> RunResult {
    let init = Init {
        origin: seq.origin,
        rest: &seq.calibration,
        fallback_rest: &[],
    };
    let mut loc = Localizer::new(p, &init, PassThrough, icp).expect("valid setup");
    driver::run(
        &mut loc,
        seq,
        &DriverParams {
            latency_s,
            single_worker: false,
        },
        &mut || 0,
        &mut |_| {},
    )
}

/// Position RMSE (m) and rotation RMSE (rad) of estimates with t >= from_s.
fn errors(r: &RunResult, f: &Flight, from_s: f64) -> (f64, f64) {
    let (mut se, mut sr, mut n) = (0.0, 0.0, 0);
    for e in r.estimates.iter().filter(|e| e.t.as_secs_f64() >= from_s) {
        let truth = f.truth(e.t.as_secs_f64());
        se += (e.t_map_imu.translation.vector - truth.translation.vector).norm_squared();
        sr += e.t_map_imu.rotation.angle_to(&truth.rotation).powi(2);
        n += 1;
    }
    ((se / n as f64).sqrt(), (sr / n as f64).sqrt())
}

fn perturbed_origin(seq: &mut Sequence, d: Vector6) {
    seq.origin *= exp(&d);
}

fn small_perturbation() -> Vector6 {
    // 5 cm / 3 deg.
    let r = 3f64.to_radians() / 3f64.sqrt();
    let t = 0.05 / 3f64.sqrt();
    Vector6::new(r, -r, r, t, t, -t)
}

#[test]
fn eskf_tracks_figure_eight_on_tilted_map_with_honest_covariance() {
    let f = Flight::figure_eight();
    let mut seq = sequence(&f, 8.0, 250.0, 30.0, &Noise::default(), 1);
    perturbed_origin(&mut seq, small_perturbation());
    let r = run(&params(Mode::Eskf), &seq, FakeIcp::new(f, 2), 0.0);
    let (ate, rot) = errors(&r, &f, 0.0);
    assert!(ate < 0.02, "ATE {ate}");
    assert!(rot < 1f64.to_radians(), "rotation RMSE {rot}");
    assert_eq!(r.lost_samples(), 0);
    assert!(
        r.frames_rejected() <= 2,
        "rejected {} {:?}",
        r.frames_rejected(),
        r.frames
            .iter()
            .filter(|f| !f.verdict.is_accepted())
            .map(|f| (f.t_capture_s, f.verdict, f.nis))
            .collect::<Vec<_>>()
    );
    assert_eq!(r.frames_dropped, 0);
    // Position NEES after convergence: mean of chi2(3) should be ~3; accept the 95 % band of
    // the mean over effectively independent samples (one per frame interval).
    let mut nees = Vec::new();
    for e in r
        .estimates
        .iter()
        .filter(|e| e.t.as_secs_f64() > 1.0)
        .step_by(8)
    {
        let truth = f.truth(e.t.as_secs_f64());
        let err = e.t_map_imu.translation.vector - truth.translation.vector;
        let c = e.position_covariance_map();
        nees.push((err.transpose() * c.try_inverse().unwrap() * err)[(0, 0)]);
    }
    let mean = nees.iter().sum::<f64>() / nees.len() as f64;
    // chi2(3 N)/N band for N ~ 200 independent-ish draws: [2.5, 3.5]; correlated samples widen
    // it, so the band is kept at [1, 6]: an over-confident filter lands far above.
    assert!((1.0..6.0).contains(&mean), "mean position NEES {mean}");
}

#[test]
fn thesis_mode_runs_beside_it_and_is_worse() {
    let f = Flight::figure_eight();
    let mut seq = sequence(&f, 8.0, 250.0, 30.0, &Noise::default(), 3);
    perturbed_origin(&mut seq, small_perturbation());
    let eskf = run(&params(Mode::Eskf), &seq, FakeIcp::new(f, 4), 0.0);
    let thesis = run(&params(Mode::Thesis), &seq, FakeIcp::new(f, 4), 0.0);
    let (a_e, _) = errors(&eskf, &f, 0.0);
    let (a_t, _) = errors(&thesis, &f, 0.0);
    assert!(a_t.is_finite() && a_t > a_e, "thesis {a_t} vs eskf {a_e}");
    // Thesis mode accepts every converged fix.
    assert_eq!(thesis.frames_rejected(), 0);
}

#[test]
fn delayed_fixes_are_compensated_and_applying_them_as_current_is_worse() {
    let f = Flight::figure_eight();
    let seq = sequence(&f, 6.0, 250.0, 30.0, &Noise::default(), 5);
    let p = params(Mode::Eskf);
    let (a0, _) = errors(&run(&p, &seq, FakeIcp::new(f, 6), 0.0), &f, 0.5);
    // 300 ms of open-loop prediction costs accuracy that no compensation can recover (the
    // velocity error integrates): see latency_costs_what_the_optimal_filter_predicts_....
    // These bounds catch a broken delay path.
    for (lat, bound) in [(0.1, a0 * 1.5), (0.3, 0.02)] {
        let r = run(&p, &seq, FakeIcp::new(f, 6), lat);
        let (a, _) = errors(&r, &f, 0.5);
        assert!(a <= bound, "latency {lat}: {a} vs {a0}");
        assert_eq!(r.lost_samples(), 0);
    }
    let mut naive = p;
    naive.eskf.delay_compensation = false;
    let r = run(&naive, &seq, FakeIcp::new(f, 6), 0.1);
    let (a, _) = errors(&r, &f, 0.5);
    assert!(a > 1.5 * a0, "as-if-current {a} vs compensated {a0}");
}

/// The latency cost no causal estimator avoids, per axis: the steady-state Kalman filter of a
/// double integrator driven by accelerometer noise of density `sqrt(q)`, with position fixes
/// of variance `sigma2` every `period` seconds. A prediction `tau` past a fix has variance
/// `[1 tau] P [1 tau]^T + q tau^3 / 3` (`P` the position-velocity covariance after the fix);
/// the written estimate is `latency` to `latency + period` past its last fix. Returns the
/// ratio of its RMS error to that at zero latency. (Continuous-time, the ratio is
/// `sqrt(1 + sqrt(2) w L + (w L)^2)` with the bandwidth `w = (q / (sigma2 period))^(1/4)`.)
fn optimal_latency_ratio(q: f64, sigma2: f64, period: f64, latency: f64) -> f64 {
    use nalgebra::{Matrix2, RowVector2, Vector2};
    let t = period;
    let f = Matrix2::new(1.0, t, 0.0, 1.0);
    let qd = Matrix2::new(t.powi(3) / 3.0, t * t / 2.0, t * t / 2.0, t) * q;
    let mut p = Matrix2::identity();
    for _ in 0..10_000 {
        let prior = f * p * f.transpose() + qd;
        let gain = prior.column(0) / (prior[(0, 0)] + sigma2);
        p = (Matrix2::identity() - gain * RowVector2::new(1.0, 0.0)) * prior;
    }
    let var = |tau: f64| {
        let h = Vector2::new(1.0, tau);
        (h.transpose() * p * h)[(0, 0)] + q * tau.powi(3) / 3.0
    };
    let mean_over_period = |from: f64| {
        let n = 64;
        (0..n)
            .map(|i| var(from + period * (i as f64 + 0.5) / n as f64))
            .sum::<f64>()
            / n as f64
    };
    (mean_over_period(latency) / mean_over_period(0.0)).sqrt()
}

#[test]
fn latency_costs_what_the_optimal_filter_predicts_and_more_than_ten_percent_at_300_ms() {
    // Calibration known (no biases, exact origin, the filter told so), noise densities exact,
    // fixes white with their true covariance and an attitude the fixes pin: the translation
    // axes are the filter above. Measured from 5 s (steady state) of a 30 s figure-eight.
    let f = Flight::figure_eight();
    let noise = Noise {
        accel: 2.0e-3,
        gyro: 2.0e-5,
        accel_bias: Vector3::zeros(),
        gyro_bias: Vector3::zeros(),
    };
    let seq = sequence(&f, 30.0, 250.0, 30.0, &noise, 21);
    let mut p = params(Mode::Eskf);
    let e = &mut p.eskf;
    e.accel_noise_density = noise.accel;
    e.gyro_noise_density = noise.gyro;
    e.initial_sigma_rotation = 1e-4;
    e.initial_sigma_accel_bias = 1e-6;
    e.initial_sigma_gyro_bias = 1e-8;
    e.accel_bias_random_walk = 1e-9;
    e.gyro_bias_random_walk = 1e-11;
    p.measurement.floor_sigma_translation = 1e-6;
    p.measurement.floor_sigma_rotation = 1e-7;
    p.measurement.floor_sigma_tilt = 1e-7;
    // The optimal filter for this double: it has no map or IMU model error.
    e.model_error_position = 0.0;
    e.model_error_rotation = 0.0;
    let sigma = 0.004;
    let icp = || {
        let mut icp = FakeIcp::new(f, 22);
        icp.sigma_trans = sigma;
        icp.sigma_rot = 1e-4;
        icp
    };
    let ate = |latency: f64| {
        let r = run(&p, &seq, icp(), latency);
        assert_eq!(r.lost_samples(), 0, "latency {latency}");
        errors(&r, &f, 5.0).0
    };
    let a0 = ate(0.0);
    let (q, period) = (noise.accel.powi(2), 1.0 / 30.0);
    for latency in [0.1, 0.3] {
        let measured = ate(latency) / a0;
        let bound = optimal_latency_ratio(q, sigma * sigma, period, latency);
        // The discrete filter agrees with the continuous-time closed form.
        let wl = (q / (sigma * sigma * period)).powf(0.25) * latency;
        let closed_form = (1.0 + 2f64.sqrt() * wl + wl * wl).sqrt();
        assert!(
            (bound / closed_form - 1.0).abs() < 0.02,
            "{bound} vs {closed_form}"
        );
        println!("latency {latency} s: ATE ratio {measured:.3}, optimal filter {bound:.3}");
        // No filter beats the bound; the ESKF (3D, attitude and all) stays within 12 % of it
        // (seeds 1-13: 0-3 % at 100 ms, 2-9 % at 300 ms).
        assert!(
            (0.97..1.12).contains(&(measured / bound)),
            "latency {latency}: {measured} vs {bound}"
        );
    }
    // The localizer's requirement (within 10 % at 300 ms) asks for less than this bound.
    assert!(optimal_latency_ratio(q, sigma * sigma, period, 0.3) > 1.1);
}

#[test]
fn kidnap_goes_lost_then_reacquires_within_a_second() {
    let jump = Pose::from_parts(
        nalgebra::Translation3::new(0.4, -0.35, 0.0),
        nalgebra::UnitQuaternion::from_axis_angle(
            &nalgebra::Unit::new_normalize(-common::gravity_map()),
            0.55,
        ),
    );
    let jump_at = 3.0;
    let f = Flight {
        jump: Some((jump_at, {
            // Teleport about the rig's position at jump time: world-frame offset.
            let p = Flight::figure_eight().smooth(jump_at).translation.vector;
            nalgebra::Translation3::from(p) * jump * nalgebra::Translation3::from(-p)
        })),
        ..Flight::figure_eight()
    };
    let seq = sequence(&f, 6.0, 250.0, 30.0, &Noise::default(), 7);
    let r = run(&params(Mode::Eskf), &seq, FakeIcp::new(f, 8), 0.0);
    let (lost, back) = r.lost_then_tracking(maploc_geom::MonoTime::from_secs_f64(jump_at));
    lost.expect("goes LOST");
    let back = back.expect("TRACKING again");
    assert!(
        back.as_secs_f64() - jump_at < 1.0,
        "back at {}",
        back.as_secs_f64()
    );
    assert!(r.stats.reacquired >= 1);
    let (ate, _) = errors(&r, &f, back.as_secs_f64() + 1.0);
    assert!(ate < 0.02, "after re-acquisition {ate}");
}

#[test]
fn wrong_origin_of_30_cm_20_deg_converges_within_a_second() {
    let f = Flight::figure_eight();
    let mut seq = sequence(&f, 4.0, 250.0, 30.0, &Noise::default(), 9);
    let r = 20f64.to_radians() / 3f64.sqrt();
    let t = 0.3 / 3f64.sqrt();
    perturbed_origin(&mut seq, Vector6::new(r, r, -r, t, -t, t));
    // Start under a large initial covariance: acquisition (multi-start) from the first frame.
    let mut p = params(Mode::Eskf);
    p.eskf.initial_sigma_position = 0.3;
    p.eskf.initial_sigma_rotation = 20f64.to_radians();
    let res = run(&p, &seq, FakeIcp::new(f, 10), 0.0);
    let (ate, rot) = errors(&res, &f, 1.0);
    assert!(ate < 0.02 && rot < 1f64.to_radians(), "{ate} {rot}");
}

#[test]
fn corridor_reports_the_weak_direction_and_stays_within_three_sigma() {
    let f = Flight::figure_eight();
    let seq = sequence(&f, 4.0, 250.0, 30.0, &Noise::default(), 11);
    let mut icp = FakeIcp::new(f, 12);
    icp.x_information_scale = 1e-9;
    let r = run(&params(Mode::Eskf), &seq, icp, 0.0);
    let partial = r
        .frames
        .iter()
        .filter(|l| matches!(l.verdict, Verdict::AcceptedPartial { .. }))
        .count();
    assert!(
        partial > r.frames.len() / 2,
        "{partial} of {}",
        r.frames.len()
    );
    for l in r
        .frames
        .iter()
        .filter(|l| matches!(l.verdict, Verdict::AcceptedPartial { .. }))
    {
        let w = l.weakest_direction.unwrap();
        assert!(w[3].abs() > 0.99, "weakest {w:?}");
    }
    let tail: Vec<_> = r
        .estimates
        .iter()
        .filter(|e| e.t.as_secs_f64() > 0.5)
        .collect();
    assert!(tail.iter().all(|e| e.state != TrackingState::Tracking));
    let mut outside = 0;
    for e in &tail {
        let truth = f.truth(e.t.as_secs_f64());
        let d = right_difference(&e.t_map_imu, &truth);
        if d[3].abs() > 3.0 * e.covariance[(3, 3)].sqrt() {
            outside += 1;
        }
    }
    assert!(
        outside * 100 <= tail.len(),
        "{outside} of {} outside 3 sigma",
        tail.len()
    );
}

#[test]
fn camera_time_offset_configured_matches_and_wrong_is_worse() {
    let f = Flight::figure_eight();
    let late = 0.02;
    let seq = sequence_with_offset(&f, 5.0, 250.0, 30.0, &Noise::default(), 13, late);
    let mut right = params(Mode::Eskf);
    right.rig.time_offset = late;
    let (a_right, _) = errors(&run(&right, &seq, FakeIcp::new(f, 14), 0.0), &f, 0.5);
    let (a_wrong, _) = errors(
        &run(&params(Mode::Eskf), &seq, FakeIcp::new(f, 14), 0.0),
        &f,
        0.5,
    );
    let base = sequence(&f, 5.0, 250.0, 30.0, &Noise::default(), 13);
    let (a_base, _) = errors(
        &run(&params(Mode::Eskf), &base, FakeIcp::new(f, 14), 0.0),
        &f,
        0.5,
    );
    assert!(a_right <= a_base * 1.1 + 1e-3, "{a_right} vs {a_base}");
    assert!(a_wrong > 1.5 * a_right, "{a_wrong} vs {a_right}");
}

/// Runs frames by hand: each fix registers from the estimate at its capture time and is
/// applied `latency_s` later; returns the corrected state at every capture time, read back
/// from the history right after that fix was applied.
fn corrected_at_capture(
    p: &LocalizerParams,
    seq: &Sequence,
    f: Flight,
    latency_s: f64,
) -> Vec<Pose> {
    let init = Init {
        origin: seq.origin,
        rest: &seq.calibration,
        fallback_rest: &[],
    };
    let mut loc = Localizer::new(p, &init, PassThrough, FakeIcp::new(f, 9)).expect("valid setup");
    let lat = (latency_s * 1e9).round() as i64;
    let (mut next, mut pending, mut out) = (0usize, std::collections::VecDeque::new(), Vec::new());
    for rec in &seq.imu {
        loc.on_imu(rec);
        while next < seq.frames.len() && loc.cloud.capture_time(&seq.frames[next]) <= rec.sample.t {
            let t_cap = loc.cloud.capture_time(&seq.frames[next]);
            let predicted = loc.imu.estimate_at(t_cap);
            pending.push_back(loc.cloud.on_frame(&seq.frames[next], &predicted));
            next += 1;
        }
        while pending
            .front()
            .is_some_and(|c: &maploc_fusion::Correction| c.t_capture + lat <= rec.sample.t)
        {
            let c = pending.pop_front().expect("checked");
            loc.apply_correction(&c);
            out.push(loc.imu.estimate_at(c.t_capture).t_map_imu);
        }
    }
    out
}

#[test]
fn a_late_fix_gives_the_same_state_at_its_capture_time_as_a_prompt_one() {
    // Noise-free IMU (constant biases) and fixes independent of their start: the delayed
    // correction, the gate and the re-propagation must reproduce the zero-latency filter at
    // every capture time, so the only cost of latency is the open-loop prediction from the
    // capture time to now.
    let f = Flight::figure_eight();
    let noise = Noise {
        accel: 0.0,
        gyro: 0.0,
        accel_bias: nalgebra::Vector3::zeros(),
        ..Noise::default()
    };
    let seq = sequence(&f, 3.0, 250.0, 30.0, &noise, 3);
    let p = params(Mode::Eskf);
    let prompt = corrected_at_capture(&p, &seq, f, 0.0);
    assert!(prompt.len() >= 85, "{} fixes", prompt.len());
    for lat in [0.1, 0.3] {
        let late = corrected_at_capture(&p, &seq, f, lat);
        assert!(late.len() + (lat * 30.0).ceil() as usize + 1 >= prompt.len());
        for (k, (a, b)) in prompt.iter().zip(&late).enumerate() {
            let d = right_difference(a, b).norm();
            assert!(d < 1e-9, "latency {lat}, fix {k}: states differ by {d}");
        }
    }
}
