//! The daemon's loops allocate nothing in steady state: every thread (IMU, depth, cloud,
//! link) runs for seconds on paced simulated sources while a counting global allocator
//! watches; after the start-up (buffers reach the frame's size, histories fill) the count
//! must stand still. A global allocator, so this is its own test binary.

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};
use std::time::Duration;

use maploc_devices::reconnect::{Backoff, Reconnecting, ThreadSleeper};
use maploc_fusion::real_engines::{build_localizer, EngineParams};
use maploc_fusion::LocalizerParams;
use maploc_link::{Address, LinkParams, OutputFrames, UdpLink};
use maploc_rt::{
    depth_frames_of, Counters, DaemonParams, FaultDevice, Faulty, PacedDepth, PacedImu, Pacer,
    Parts,
};
use maploc_sim::{simulate, SimConfig, TrajectoryKind};

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn the_daemon_loops_allocate_nothing_per_sample_or_frame() {
    let mut cfg = SimConfig::small(TrajectoryKind::Figure8, 6.0);
    cfg.camera.width = 160;
    cfg.camera.height = 120;
    let sim = simulate(&cfg).unwrap();
    let params = LocalizerParams {
        rig: cfg.rig(),
        ..Default::default()
    };
    let loc = build_localizer(&params, &EngineParams::default(), &sim.map, &sim.sequence).unwrap();
    let (imu_side, cloud_side) = loc.into_halves();
    let frames = OutputFrames::new(
        &imu_side.gravity_map(),
        None,
        &maploc_geom::Pose::identity(),
    )
    .unwrap();
    let seq = &sim.sequence;
    let depth = depth_frames_of(seq).unwrap();
    let pacer = Pacer::starting_in(Duration::from_millis(100), seq.imu[0].sample.t, 1.0);
    // Nobody listens: sends fail with ICMP errors, counted, as in flight with no router.
    let sink = std::net::UdpSocket::bind("127.0.0.1:0").unwrap();
    let link = UdpLink::open(
        "127.0.0.1:0".parse().unwrap(),
        sink.local_addr().unwrap(),
        Address {
            system_id: 1,
            component_id: 197,
        },
        false,
    )
    .unwrap();
    let (persist_tx, _persist_rx) = crossbeam_channel::bounded(1);
    let parts = Parts {
        // Wrapped as `maploc run` wraps them (scripted faults, re-opening), none of them due.
        imu_source: Reconnecting::new(
            Faulty::new(
                PacedImu::new("sim", seq.imu.iter().map(|r| r.sample).collect(), pacer),
                &[],
                FaultDevice::Imu,
            ),
            Backoff::default(),
            ThreadSleeper,
            25,
        ),
        depth_source: Reconnecting::new(
            Faulty::new(
                PacedDepth::new("sim", depth, pacer),
                &[],
                FaultDevice::Camera,
            ),
            Backoff::default(),
            ThreadSleeper,
            10,
        ),
        imu_side,
        cloud_side,
        madgwick: maploc_imu::Madgwick::new(Default::default()),
        link,
        frames,
        // Kept full (never drained): the IMU thread's try_send must not allocate either way.
        persist: Some(persist_tx),
        record: None,
    };
    let daemon = DaemonParams {
        run: maploc_rt::RunParams {
            imu_fifo_priority: 0,
            ..Default::default()
        },
        link: LinkParams::default(),
        depth_range: Default::default(),
        imu_rate_hz: cfg.imu.rate_hz,
        gyro_variance: 1e-6,
        frame_size: (cfg.camera.width, cfg.camera.height),
    };
    let stop = AtomicBool::new(false);
    let counters = Counters::default();
    let (window, samples, processed, sent) = std::thread::scope(|s| {
        let h = s.spawn(|| maploc_rt::run(parts, &daemon, &stop, &counters));
        // Start-up: buffers grow to the frame's size, histories and channels fill.
        std::thread::sleep(Duration::from_millis(2500));
        let a0 = ALLOCATIONS.load(Ordering::SeqCst);
        let n0 = counters.imu_samples.load(Ordering::SeqCst);
        let f0 = counters.frames_processed.load(Ordering::SeqCst);
        let o0 = counters.odometry_sent.load(Ordering::SeqCst);
        std::thread::sleep(Duration::from_millis(2500));
        let a1 = ALLOCATIONS.load(Ordering::SeqCst);
        let n1 = counters.imu_samples.load(Ordering::SeqCst);
        let f1 = counters.frames_processed.load(Ordering::SeqCst);
        let o1 = counters.odometry_sent.load(Ordering::SeqCst);
        stop.store(true, Ordering::SeqCst);
        h.join().unwrap();
        eprintln!(
            "imu timeouts {}, frames dropped {}, rejected {}, estimates not handed {}",
            counters.imu_timeouts.load(Ordering::SeqCst),
            counters.frames_dropped.load(Ordering::SeqCst),
            counters.fixes_rejected.load(Ordering::SeqCst),
            counters.estimates_to_link_dropped.load(Ordering::SeqCst)
        );
        (a1 - a0, n1 - n0, f1 - f0, o1 - o0)
    });
    eprintln!(
        "steady state: {window} allocations over {samples} IMU samples, {processed} frames, {sent} ODOMETRY"
    );
    assert!(
        samples > 400 && processed > 40 && sent > 80,
        "the loops ran"
    );
    assert_eq!(window, 0, "allocations in steady state");
}
