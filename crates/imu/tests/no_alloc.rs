//! The filter and the moving average allocate nothing per sample (counting global allocator).

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicUsize, Ordering};

use maploc_geom::{ImuSample, MonoTime};
use maploc_imu::{Madgwick, MadgwickParams, MovingAverage};
use nalgebra::Vector3;

struct Counting;

static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `alloc` above with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

#[test]
fn madgwick_and_moving_average_do_not_allocate_per_sample() {
    let mut f = Madgwick::new(MadgwickParams {
        zeta: 0.01,
        ..Default::default()
    });
    let mut avg = MovingAverage::new(20).unwrap();
    let samples: Vec<ImuSample> = (0..1000)
        .map(|k| ImuSample {
            t: MonoTime::from_micros(4_000 * k),
            accel: Vector3::new(0.1, -0.2 + 1e-4 * k as f64, 9.8),
            gyro: Vector3::new(0.01, 0.02, -0.3),
            mag: (k % 5 != 0).then(|| Vector3::new(0.2, 0.1, -0.4)),
        })
        .collect();
    let before = ALLOCATIONS.load(Ordering::Relaxed);
    let mut acc = 0.0;
    for s in &samples {
        acc += f.update(s).w;
        acc += avg.push(s.accel).z;
    }
    let after = ALLOCATIONS.load(Ordering::Relaxed);
    assert!(acc.is_finite());
    assert_eq!(after - before, 0, "allocations in 1000 samples");
}
