//! Loading and indexing a 1M-point map: normals (k-NN PCA), k-d tree, nearest-point grid.

#[path = "../tests/common/mod.rs"]
mod common;

use common::*;
use criterion::{criterion_group, criterion_main, Criterion};
use maploc_register::*;

fn bench(c: &mut Criterion) {
    // A 12 x 10 x 3 m hall sampled at ~2.2 cm: about a million points.
    let mut scene = furnished_room();
    scene.room.hi = nalgebra::Vector3::new(12.0, 10.0, 3.0);
    let cloud = surface_map(&scene, 0.022, None);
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

criterion_group! {
    name = benches;
    config = Criterion::default().sample_size(10);
    targets = bench
}
criterion_main!(benches);
