//! Steady state allocates nothing: per IMU sample (propagation, history) and per frame
//! (prepare, registration, gates, delayed correction with re-propagation). A counting global
//! allocator, so this is its own test binary.

mod common;

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

use common::*;
use maploc_fusion::{Init, Localizer, LocalizerParams};

struct Counting;

thread_local! {
    // Per thread: the tests of this binary run in parallel.
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
}

fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

fn count() {
    // try_with: no panic if a thread allocates while its TLS is being torn down.
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(l) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.dealloc(p, l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count();
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.realloc(p, l, n) }
    }
}

#[global_allocator]
static A: Counting = Counting;

#[test]
fn steady_state_imu_and_frame_steps_do_not_allocate() {
    let f = Flight::figure_eight();
    let seq = sequence(&f, 3.0, 250.0, 30.0, &Noise::default(), 31);
    let init = Init {
        origin: seq.origin,
        rest: &seq.calibration,
        fallback_rest: &[],
    };
    let mut loc = Localizer::new(
        &LocalizerParams::default(),
        &init,
        PassThrough,
        FakeIcp::new(f, 32),
    )
    .unwrap();
    // 100 ms latency: every correction lands in the past and re-propagates ~25 samples.
    let lag = 25;
    let mut frames = seq.frames.iter().peekable();
    let mut pending = std::collections::VecDeque::with_capacity(16);
    let mut counted = (0usize, 0usize); // (allocations in steady state, steps counted)
    for (k, r) in seq.imu.iter().enumerate() {
        let steady = k > seq.imu.len() / 2;
        let before = allocs();
        while frames.peek().is_some_and(|fr| fr.t <= r.sample.t) {
            let c = loc.on_frame(frames.next().unwrap());
            pending.push_back((k + lag, c));
        }
        while pending.front().is_some_and(|(due, _)| *due <= k) {
            let (_, c) = pending.pop_front().unwrap();
            assert!(loc.apply_correction(&c).verdict.is_accepted());
        }
        loc.on_imu(r);
        if steady {
            counted.0 += allocs() - before;
            counted.1 += 1;
        }
    }
    assert!(counted.1 > 300);
    assert_eq!(
        counted.0, 0,
        "allocations in {} steady-state steps",
        counted.1
    );
}

#[test]
fn real_filter_chain_and_icp_do_not_allocate_per_frame() {
    use maploc_fusion::real_engines::{build_localizer, EngineParams};
    let sim = maploc_sim::simulate(&maploc_sim::SimConfig::small(
        maploc_sim::TrajectoryKind::Figure8,
        1.5,
    ))
    .unwrap();
    let seq = &sim.sequence;
    // The counter sees this thread's allocations.
    let b = allocs();
    let v = std::hint::black_box(vec![1u8; 10]);
    assert!(allocs() > b);
    drop(v);
    let mut loc = build_localizer(
        &LocalizerParams::default(),
        &EngineParams::default(),
        &sim.map,
        seq,
    )
    .unwrap();
    let mut frames = seq.frames.iter().peekable();
    let (mut steady_allocs, mut steady_frames) = (0usize, 0usize);
    for r in &seq.imu {
        while frames.peek().is_some_and(|f| f.t <= r.sample.t) {
            let f = frames.next().unwrap();
            let warm = f.t.as_secs_f64() > 0.5;
            let before = allocs();
            let c = loc.on_frame(f);
            loc.apply_correction(&c);
            if warm {
                steady_allocs += allocs() - before;
                steady_frames += 1;
            }
        }
        loc.on_imu(r);
    }
    assert!(steady_frames > 20);
    assert_eq!(
        steady_allocs, 0,
        "allocations over {steady_frames} steady-state frames"
    );
}
