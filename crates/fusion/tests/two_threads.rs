//! The localizer's two halves on two threads, as the live daemon will run them: the IMU side
//! on one (samples in, estimates out), the cloud side on another (a frame and the prediction
//! at its capture time in, a correction out), crossbeam channels between. Driven by the same
//! event loop as `replay`'s single-threaded driver (`driver::run_events` over a `Schedule`),
//! the estimates are the driver's exactly: the halves share nothing but what the channels
//! carry.

mod simrun;

use crossbeam_channel::{bounded, Receiver, Sender};
use maploc_fusion::driver::{run_events, DriverParams, Halves, Job, Schedule};
use maploc_fusion::real_engines::{build_localizer, EngineParams};
use maploc_fusion::{Correction, ImuSide, PoseEstimate};
use maploc_geom::{ImuRecord, MonoTime};
use maploc_sim::{simulate, TrajectoryKind};
use simrun::{config, eskf, run};

/// The IMU thread's side of the event loop: frames go out with their prediction,
/// corrections come back in the order the frames went out.
struct ImuThread {
    imu: ImuSide,
    to_cloud: Sender<(usize, PoseEstimate)>,
    corrections: Receiver<Correction>,
    estimates: Vec<PoseEstimate>,
}

impl Halves for ImuThread {
    type Error = String;

    fn start(&mut self, job: &Job) -> Result<(), String> {
        let predicted = self.imu.estimate_at(job.capture);
        self.to_cloud
            .send((job.index, predicted))
            .map_err(|_| "cloud thread gone".to_string())
    }

    fn apply(&mut self, _: &Job) -> Result<(), String> {
        let c = self.corrections.recv().map_err(|e| e.to_string())?;
        self.imu.apply_correction(&c);
        Ok(())
    }

    fn sample(&mut self, _: usize, rec: &ImuRecord) -> Result<(), String> {
        self.estimates.push(self.imu.on_imu(rec));
        Ok(())
    }
}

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
    let (imu, mut cloud) = loc.into_halves();
    let frames = &sim.sequence.frames;
    let (to_cloud, jobs) = bounded::<(usize, PoseEstimate)>(frames.len());
    let (to_imu, corrections) = bounded::<Correction>(frames.len());
    let capture: Vec<MonoTime> = frames.iter().map(|f| cloud.capture_time(f)).collect();

    let (estimates, stats) = std::thread::scope(|s| {
        s.spawn(move || {
            for (i, predicted) in jobs {
                let c = cloud.on_frame(&frames[i], &predicted);
                if to_imu.send(c).is_err() {
                    break;
                }
            }
        });
        let mut schedule = Schedule::new(capture, &params);
        let mut thread = ImuThread {
            imu,
            to_cloud,
            corrections,
            estimates: Vec::with_capacity(sim.sequence.imu.len()),
        };
        run_events(&sim.sequence.imu, &mut schedule, &mut thread).expect("cloud thread alive");
        let ImuThread { imu, estimates, .. } = thread;
        (estimates, imu.stats().clone())
    });

    assert_eq!(estimates.len(), want.estimates.len());
    assert_eq!(stats, want.stats);
    assert!(stats.accepted > 50, "accepted {}", stats.accepted);
    for (a, b) in estimates.iter().zip(&want.estimates) {
        assert_eq!(a, b, "estimate at {} s", a.t.as_secs_f64());
    }
}
