//! The localizer's two halves on two threads, as the live daemon will run them: the IMU side
//! on one (samples in, estimates out), the cloud side on another (a frame and the prediction
//! at its capture time in, a correction out), crossbeam channels between. With the same order
//! of events as `replay`'s single-threaded driver, the estimates are the driver's exactly:
//! the halves share nothing but what the channels carry.

mod simrun;

use std::collections::VecDeque;

use crossbeam_channel::bounded;
use maploc_fusion::engine::{build_localizer, EngineParams};
use maploc_fusion::{Correction, PoseEstimate};
use maploc_geom::MonoTime;
use maploc_sim::{simulate, TrajectoryKind};
use simrun::{config, eskf, run};

#[test]
fn the_halves_on_two_threads_give_the_replay_estimates() {
    let cfg = config(TrajectoryKind::Figure8, 2.0, 31);
    let sim = simulate(&cfg).unwrap();
    let p = eskf(&cfg);
    let latency_s: f64 = 0.1;
    let latency_ns = (latency_s * 1e9).round() as i64;

    let want = run(&sim, &p, latency_s, "replay's driver");

    let loc =
        build_localizer(&p, &EngineParams::default(), &sim.map, &sim.sequence).expect("localizer");
    let (mut imu, mut cloud) = loc.into_halves();
    let frames = &sim.sequence.frames;
    let (to_cloud, jobs) = bounded::<(usize, PoseEstimate)>(frames.len());
    let (to_imu, corrections) = bounded::<Correction>(frames.len());
    let capture: Vec<MonoTime> = frames.iter().map(|f| cloud.capture_time(f)).collect();
    assert!(
        capture.windows(2).all(|w| w[0] < w[1]),
        "frames in capture order"
    );

    let got = std::thread::scope(|s| {
        s.spawn(move || {
            for (i, predicted) in jobs {
                let c = cloud.on_frame(&frames[i], &predicted);
                if to_imu.send(c).is_err() {
                    break;
                }
            }
        });
        // The IMU thread: the driver's order of events. A frame is handed over once the IMU
        // stream reaches its capture time; its correction is applied before the first sample
        // after capture + latency (and before a later frame is handed over).
        let mut estimates = Vec::with_capacity(sim.sequence.imu.len());
        let mut in_flight: VecDeque<MonoTime> = VecDeque::new();
        let mut next = 0;
        for (k, rec) in sim.sequence.imu.iter().enumerate() {
            let t = rec.sample.t;
            loop {
                let ready = in_flight.front().copied();
                let next_cap = capture.get(next).copied();
                let complete_first = ready.is_some_and(|r| next_cap.is_none_or(|c| r <= c));
                if complete_first && ready.is_some_and(|r| r < t || (r == t && k > 0)) {
                    in_flight.pop_front();
                    let c = corrections.recv().expect("cloud thread alive");
                    imu.apply_correction(&c);
                } else if next_cap.is_some_and(|c| c <= t) {
                    let predicted = imu.estimate_at(capture[next]);
                    to_cloud
                        .send((next, predicted))
                        .expect("cloud thread alive");
                    in_flight.push_back(capture[next] + latency_ns);
                    next += 1;
                } else {
                    break;
                }
            }
            estimates.push(imu.on_imu(rec));
        }
        drop(to_cloud);
        (estimates, imu.stats().clone())
    });

    let (estimates, stats) = got;
    assert_eq!(estimates.len(), want.estimates.len());
    assert_eq!(stats, want.stats);
    assert!(stats.accepted > 50, "accepted {}", stats.accepted);
    for (a, b) in estimates.iter().zip(&want.estimates) {
        assert_eq!(a, b, "estimate at {} s", a.t.as_secs_f64());
    }
}
