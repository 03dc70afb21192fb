//! Indexing a 1M-point map: normals (exact k-NN by a cell list, PCA), k-d tree, nearest-point
//! grid, neighbour graph (thread CPU time, see cpu_time.rs). Loading a binary PCD of that size
//! is the PCD reader's benchmark; this is the part done once at startup after it.

#[path = "../tests/common/mod.rs"]
mod common;
mod cpu_time;

use common::*;
use criterion::measurement::Measurement;
use criterion::{criterion_main, Criterion};
use maploc_register::*;

fn bench<M: Measurement + 'static>(c: &mut Criterion<M>) {
    // A 12 x 10 x 3 m hall with furniture sampled at 2 cm: about a million points.
    let mut scene = furnished_room();
    scene.room.hi = nalgebra::Vector3::new(12.0, 10.0, 3.0);
    let cloud = surface_map(&scene, 0.02, None);
    eprintln!("map {} points", cloud.len());
    let idx = MapIndex::build(&cloud, &MapIndexParams::default()).unwrap();
    let g = idx.grid().unwrap();
    eprintln!(
        "grid {:?} cell {} m, {} MB; normals {:?}",
        g.dims(),
        g.cell(),
        g.memory_bytes() >> 20,
        idx.normal_stats()
    );
    drop(idx);
    c.bench_function("map_index_build_1m", |b| {
        b.iter(|| MapIndex::build(&cloud, &MapIndexParams::default()).unwrap())
    });
}

fn benches() {
    let base = Criterion::default().sample_size(10).configure_from_args();
    if cpu_time::use_wall_clock() {
        bench(&mut base.with_measurement(criterion::measurement::WallTime));
    } else {
        bench(&mut base.with_measurement(cpu_time::ThreadCpuTime));
    }
}

criterion_main!(benches);
