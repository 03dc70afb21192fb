//! Budget benchmark: one voxelized VGA frame (leaf 0.05 m) against a ~100k-point map,
//! starting 10 cm / 5 deg off, point-to-plane with the default parameters (ICP step only);
//! for comparison the same with k-d tree correspondences, and PCL point-to-point with the
//! thesis' working settings. Times are the thread's CPU time (see cpu_time.rs).

#[path = "../tests/common/mod.rs"]
mod common;
mod cpu_time;

use common::*;
use criterion::measurement::Measurement;
use criterion::{criterion_main, Criterion};
use maploc_register::*;

fn bench<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let scene = furnished_room();
    let map_cloud = surface_map(&scene, 0.037, None);
    let map = MapIndex::build(&map_cloud, &MapIndexParams::default()).unwrap();
    let truth = look_at([3.0, 2.5, 1.4], [0.5, 0.3, 0.6]);
    let frame = voxelize(&raycast_frame(&scene, &truth, 640, 480, true, 1), 0.05);
    let init = truth * offset(7, 0.10, 5.0);
    eprintln!("map {} points, frame {} points", map.len(), frame.len());
    for (name, params) in [
        ("point_to_plane_default", IcpParams::default()),
        (
            "point_to_plane_kdtree",
            IcpParams {
                search: Search::KdTree,
                ..IcpParams::default()
            },
        ),
    ] {
        let mut icp = Icp::new(params).unwrap();
        let r = icp.align(&map, &frame, &init).unwrap();
        let (et, er) = err(&r.transform, &truth);
        eprintln!(
            "{name}: {:.2} mm {:.3} deg, {} iterations, {:?}",
            et * 1e3,
            er,
            r.iterations,
            r.stop
        );
        assert!(et < 0.007 && er < 0.2, "{name} misses the accuracy budget");
        c.bench_function(name, |b| b.iter(|| icp.align(&map, &frame, &init).unwrap()));
    }
    let mut pcl = IcpParams::pcl_point_to_point();
    pcl.max_iterations = 50;
    pcl.max_correspondence_distance = Some(1.0);
    pcl.euclidean_fitness_epsilon = 1e-6;
    let mut icp = Icp::new(pcl).unwrap();
    let r = icp.align(&map, &frame, &init).unwrap();
    let (et, er) = err(&r.transform, &truth);
    eprintln!(
        "pcl_point_to_point thesis settings: {:.2} mm {:.3} deg, {} iterations, {:?}",
        et * 1e3,
        er,
        r.iterations,
        r.stop
    );
    c.bench_function("pcl_point_to_point_thesis_settings", |b| {
        b.iter(|| icp.align(&map, &frame, &init).unwrap())
    });
}

fn benches() {
    let base = Criterion::default().sample_size(20).configure_from_args();
    if cpu_time::use_wall_clock() {
        bench(&mut base.with_measurement(criterion::measurement::WallTime));
    } else {
        bench(&mut base.with_measurement(cpu_time::ThreadCpuTime));
    }
}

criterion_main!(benches);
