//! The localizer's two halves on two threads, as the live daemon will run them: the IMU side
//! on one (samples in, estimates out), the cloud side on another (a frame and the prediction
//! at its capture time in, a correction out), crossbeam channels between. With the same order
//! of events as `replay`'s single-threaded driver, the estimates are the driver's exactly:
//! the halves share nothing but what the channels carry.

mod simrun;

use std::collections::VecDeque;

use crossbeam_channel::bounded;
use maploc_fusion::driver::{next_event, DriverParams, Next};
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
    let params = DriverParams {
        latency_s: 0.1,
        single_worker: false,
    };
    let want = run(&sim, &p, params.latency_s, "replay's driver");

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

    let (estimates, stats) = std::thread::scope(|s| {
        s.spawn(move || {
            for (i, predicted) in jobs {
                let c = cloud.on_frame(&frames[i], &predicted);
                if to_imu.send(c).is_err() {
                    break;
                }
            }
        });
        // The IMU thread, in the driver's order of events (driver::next_event).
        let mut estimates = Vec::with_capacity(sim.sequence.imu.len());
        let mut in_flight: VecDeque<MonoTime> = VecDeque::new();
        let mut next = 0;
        for (k, rec) in sim.sequence.imu.iter().enumerate() {
            let t = rec.sample.t;
            loop {
                let due = in_flight.front().copied();
                match next_event(due, capture.get(next).copied(), t, k == 0) {
                    Next::Apply => {
                        in_flight.pop_front();
                        let c = corrections.recv().expect("cloud thread alive");
                        imu.apply_correction(&c);
                    }
                    Next::Start => {
                        let predicted = imu.estimate_at(capture[next]);
                        to_cloud
                            .send((next, predicted))
                            .expect("cloud thread alive");
                        in_flight.push_back(capture[next] + params.latency_nanos());
                        next += 1;
                    }
                    Next::Sample => break,
                }
            }
            estimates.push(imu.on_imu(rec));
        }
        drop(to_cloud);
        (estimates, imu.stats().clone())
    });

    assert_eq!(estimates.len(), want.estimates.len());
    assert_eq!(stats, want.stats);
    assert!(stats.accepted > 50, "accepted {}", stats.accepted);
    for (a, b) in estimates.iter().zip(&want.estimates) {
        assert_eq!(a, b, "estimate at {} s", a.t.as_secs_f64());
    }
}
