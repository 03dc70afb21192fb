//! Criterion benchmarks of the per-frame path (projection, NaN removal, voxel grid, edge filter)
//! and of the outlier filters on a voxelized frame and on a 100k-point map.
//!
//! Budget (issue 2): projection + NaN + voxel of one 640x480 frame <= 3 ms median on one core.
//! Run: `cargo bench -p maploc-cloud --bench filters -- --warm-up-time 1 --measurement-time 3`
//!
//! On Linux the measurement is the benchmark thread's **CPU time**
//! (`CLOCK_THREAD_CPUTIME_ID`), not wall time: the budget is "on one core", and on a shared
//! machine wall time mostly measures the other processes. Set `MAPLOC_BENCH_WALL=1` for
//! criterion's wall-clock measurement.

use std::hint::black_box;
use std::path::PathBuf;

use criterion::measurement::Measurement;
use criterion::{criterion_main, Criterion};
use maploc_cloud::filters::{
    remove_nan, EdgeFilter, EdgeFilterParams, FilterChain, FilterChainParams, RadiusOutlierRemoval,
    StatisticalOutlierRemoval, VoxelGrid,
};
use maploc_cloud::projection::{project_depth, DepthRange};
use maploc_geom::cloud::Point;
use maploc_geom::{DepthFrame, Intrinsics, MonoTime, PointCloud};

// One thread-CPU-time measurement for every crate's benches (register owns the file).
#[path = "../../register/benches/cpu_time.rs"]
mod cpu_time;

const KINECT: Intrinsics = Intrinsics {
    fx: 525.0,
    fy: 525.0,
    cx: 319.5,
    cy: 239.5,
};

/// The real TUM Kinect frame (640x480, 81 % of pixels with depth).
fn tum_frame() -> DepthFrame {
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/fixtures/tum_frame/TUM_depth.png");
    let file = std::fs::File::open(&path).expect("TUM fixture");
    let mut reader = png::Decoder::new(file).read_info().expect("png header");
    let mut buf = vec![0; reader.output_buffer_size()];
    let info = reader.next_frame(&mut buf).expect("png data");
    DepthFrame {
        t: MonoTime::default(),
        width: info.width,
        height: info.height,
        data: buf[..info.buffer_size()]
            .chunks_exact(2)
            .map(|b| u16::from_be_bytes([b[0], b[1]]))
            .collect(),
        scale_m: 1.0 / 5000.0,
        intrinsics: KINECT,
    }
}

/// A 640x480 frame with depth at every pixel (307,200 points): the inside of a box room seen
/// from 0.3 m off-centre, 1 mm units, so every pixel is in the 0.8-3.5 m range.
fn dense_frame() -> DepthFrame {
    let (w, h) = (640u32, 480u32);
    let data = (0..h)
        .flat_map(|v| {
            (0..w).map(move |u| {
                let rx = (u as f64 - KINECT.cx) / KINECT.fx;
                let ry = (v as f64 - KINECT.cy) / KINECT.fy;
                // Back wall at 3.2 m, side walls at x = -1.5 / +1.2 m, floor/ceiling at +-1.1 m.
                let mut z: f64 = 3.2;
                if rx < 0.0 {
                    z = z.min(-1.5 / rx);
                } else if rx > 0.0 {
                    z = z.min(1.2 / rx);
                }
                if ry.abs() > 0.0 {
                    z = z.min(1.1 / ry.abs());
                }
                (z.max(0.85) * 1000.0).round() as u16
            })
        })
        .collect();
    DepthFrame {
        t: MonoTime::default(),
        width: w,
        height: h,
        data,
        scale_m: 0.001,
        intrinsics: KINECT,
    }
}

/// 100k points on the surfaces of a 6 x 5 x 3 m room with 5 mm noise (a prepared map).
fn room_map() -> PointCloud {
    let mut state = 0x2545_F491_4F6C_DD1Du64;
    let mut rnd = move || {
        state ^= state << 13;
        state ^= state >> 7;
        state ^= state << 17;
        (state >> 40) as f32 / (1u64 << 24) as f32
    };
    let pts = (0..100_000)
        .map(|i| {
            let (a, b, n) = (rnd(), rnd(), (rnd() - 0.5) * 0.01);
            match i % 6 {
                0 => Point::new(a * 6.0, b * 5.0, n),
                1 => Point::new(a * 6.0, b * 5.0, 3.0 + n),
                2 => Point::new(n, a * 5.0, b * 3.0),
                3 => Point::new(6.0 + n, a * 5.0, b * 3.0),
                4 => Point::new(a * 6.0, n, b * 3.0),
                _ => Point::new(a * 6.0, 5.0 + n, b * 3.0),
            }
        })
        .collect();
    PointCloud::from_points(pts)
}

fn bench_frame<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let range = DepthRange::default();
    for (name, frame) in [("tum", tum_frame()), ("dense", dense_frame())] {
        let mut cloud = PointCloud::new();
        let mut dense = PointCloud::new();
        let mut out = PointCloud::new();
        project_depth(&frame, &range, &mut cloud);
        c.bench_function(&format!("{name}/project_640x480"), |b| {
            b.iter(|| project_depth(black_box(&frame), &range, &mut cloud))
        });
        c.bench_function(&format!("{name}/remove_nan"), |b| {
            b.iter(|| remove_nan(black_box(&cloud), &mut dense))
        });
        let mut edge = EdgeFilter::new(EdgeFilterParams::default());
        c.bench_function(&format!("{name}/edge_filter_organized"), |b| {
            b.iter(|| edge.apply(black_box(&cloud), &mut out))
        });
        c.bench_function(&format!("{name}/edge_and_nan_one_pass"), |b| {
            b.iter(|| edge.apply_and_remove_nan(black_box(&cloud), &mut out))
        });
        remove_nan(&cloud, &mut dense);
        for leaf in [0.05f32, 0.025] {
            let mut vg = VoxelGrid::new(leaf);
            c.bench_function(&format!("{name}/voxel_{leaf}"), |b| {
                b.iter(|| vg.apply(black_box(&dense), &mut out))
            });
            c.bench_function(&format!("{name}/project+nan+voxel_{leaf}"), |b| {
                b.iter(|| {
                    project_depth(black_box(&frame), &range, &mut cloud);
                    remove_nan(&cloud, &mut dense);
                    vg.apply(&dense, &mut out);
                })
            });
        }
        for leaf in [0.05f32, 0.025] {
            // The chain fuses NaN removal into the voxel pass (no intermediate cloud).
            let mut chain = FilterChain::new(FilterChainParams {
                edge: None,
                voxel_leaf_m: Some(leaf),
                sor: None,
                ror: None,
            });
            c.bench_function(&format!("{name}/project+chain(nan,voxel_{leaf})"), |b| {
                b.iter(|| {
                    project_depth(black_box(&frame), &range, &mut cloud);
                    chain.apply(&cloud, &mut out)
                })
            });
        }
        let mut chain = FilterChain::new(FilterChainParams::default());
        c.bench_function(
            &format!("{name}/project+default_chain(nan,edge,voxel0.05)"),
            |b| {
                b.iter(|| {
                    project_depth(black_box(&frame), &range, &mut cloud);
                    chain.apply(&cloud, &mut out)
                })
            },
        );
    }
}

fn bench_outliers<M: Measurement + 'static>(c: &mut Criterion<M>) {
    let frame = tum_frame();
    let mut cloud = PointCloud::new();
    let mut dense = PointCloud::new();
    project_depth(&frame, &DepthRange::default(), &mut cloud);
    remove_nan(&cloud, &mut dense);
    let map = room_map();
    let mut g = c.benchmark_group("outliers");
    g.sample_size(10);
    for leaf in [0.05f32, 0.025] {
        let mut voxelized = PointCloud::new();
        VoxelGrid::new(leaf).apply(&dense, &mut voxelized);
        let mut out = PointCloud::new();
        let mut sor = StatisticalOutlierRemoval::new(50, 3.0);
        g.bench_function(
            format!("tum_voxel_{leaf}_{}pts/sor_50_3", voxelized.len()),
            |b| b.iter(|| sor.apply(black_box(&voxelized), &mut out)),
        );
        let mut ror = RadiusOutlierRemoval::new(0.06, 4);
        g.bench_function(
            format!("tum_voxel_{leaf}_{}pts/ror_0.06_4", voxelized.len()),
            |b| b.iter(|| ror.apply(black_box(&voxelized), &mut out)),
        );
    }
    let mut out = PointCloud::new();
    let mut sor = StatisticalOutlierRemoval::new(50, 3.0);
    g.bench_function("map_100k/sor_50_3", |b| {
        b.iter(|| sor.apply(black_box(&map), &mut out))
    });
    let mut ror = RadiusOutlierRemoval::new(0.06, 4);
    g.bench_function("map_100k/ror_0.06_4", |b| {
        b.iter(|| ror.apply(black_box(&map), &mut out))
    });
    g.finish();
}

fn run_all<M: Measurement + 'static>(mut c: Criterion<M>) {
    bench_frame(&mut c);
    bench_outliers(&mut c);
    c.final_summary();
}

fn benches() {
    if cpu_time::use_wall_clock() {
        run_all(Criterion::default().configure_from_args());
    } else {
        run_all(
            Criterion::default()
                .with_measurement(cpu_time::ThreadCpuTime)
                .configure_from_args(),
        );
    }
}

criterion_main!(benches);
