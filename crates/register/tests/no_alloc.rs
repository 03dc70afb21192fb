//! Steady-state ICP allocates nothing: a counting global allocator around repeated `align`
//! calls after a warm-up call (own binary, so no other test's allocations interfere).

mod common;

use common::*;
use maploc_register::*;
use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicBool, AtomicUsize, Ordering};

struct Counting;

static COUNTING: AtomicBool = AtomicBool::new(false);
static ALLOCATIONS: AtomicUsize = AtomicUsize::new(0);

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: forwarded unchanged to the system allocator.
        unsafe { System.alloc(layout) }
    }

    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }

    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        if COUNTING.load(Ordering::Relaxed) {
            ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
        }
        // SAFETY: as `alloc` / `dealloc`.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;

fn count<R>(f: impl FnOnce() -> R) -> (R, usize) {
    ALLOCATIONS.store(0, Ordering::Relaxed);
    COUNTING.store(true, Ordering::Relaxed);
    let r = f();
    COUNTING.store(false, Ordering::Relaxed);
    (r, ALLOCATIONS.load(Ordering::Relaxed))
}

#[test]
fn align_does_not_allocate_after_the_first_call() {
    let scene = furnished_room();
    let map =
        MapIndex::build(&surface_map(&scene, 0.04, None), &MapIndexParams::default()).unwrap();
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let frames: Vec<_> = (0..3)
        .map(|s| voxelize(&raycast_frame(&scene, &truth, 320, 240, true, s), 0.05))
        .collect();
    for (name, params) in [
        ("point-to-plane", IcpParams::default()),
        ("pcl point-to-point", {
            let mut p = IcpParams::pcl_point_to_point();
            p.max_correspondence_distance = Some(0.5);
            p
        }),
    ] {
        let mut icp = Icp::new(params).unwrap();
        let init = truth * offset(1, 0.1, 5.0);
        // Warm-up: the sample buffer reaches its size here.
        icp.align(&map, &frames[0], &init).unwrap();
        for (k, frame) in frames.iter().enumerate() {
            let (r, n) =
                count(|| icp.align(&map, frame, &(truth * offset(k as u64 + 2, 0.1, 5.0))));
            let r = r.unwrap();
            assert!(r.iterations > 1, "{name}: the run must do real work");
            assert_eq!(n, 0, "{name}: {n} heap allocations in align (frame {k})");
        }
        // Error paths allocate nothing either (their messages are built only when displayed).
        let empty = maploc_geom::PointCloud::new();
        let (r, n) = count(|| icp.align(&map, &empty, &init));
        assert!(r.is_err());
        assert_eq!(n, 0, "{name}: error path allocated");
    }
}
