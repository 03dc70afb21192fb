//! PCD read and write of a 300k-point cloud in each encoding, to and from memory.
//!
//! The cloud is an organized 640x469 depth-camera-like frame (a tilted plane with a bump,
//! millimetre-quantized, 10 % NaN), so binary_compressed sees realistic redundancy.

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use maploc_formats::pcd::{Encoding, PcdReader, PcdWriter};
use maploc_geom::{Point, PointCloud};

fn frame() -> PointCloud {
    let (w, h) = (640u32, 469u32); // 300,160 points
    let mut pts = Vec::with_capacity((w * h) as usize);
    for v in 0..h {
        for u in 0..w {
            if (u * 31 + v * 17) % 10 == 0 {
                pts.push(Point::new(f32::NAN, f32::NAN, f32::NAN));
                continue;
            }
            let (x, y) = ((u as f32 - 320.0) / 525.0, (v as f32 - 240.0) / 525.0);
            let bump = (-((x * x + y * y) * 20.0)).exp() * 0.3;
            let z = ((2.0 + 0.5 * y - bump) * 1000.0).round() / 1000.0;
            pts.push(Point::new(x * z, y * z, z));
        }
    }
    PointCloud::organized(w, h, pts).unwrap()
}

fn bench(c: &mut Criterion) {
    let cloud = frame();
    let mut group = c.benchmark_group("pcd_300k");
    group.throughput(Throughput::Elements(cloud.len() as u64));
    let mut writer = PcdWriter::new();
    let mut reader = PcdReader::new();
    for enc in [
        Encoding::Ascii,
        Encoding::Binary,
        Encoding::BinaryCompressed,
    ] {
        let mut bytes = Vec::new();
        writer.write_to(&mut bytes, "bench", &cloud, enc).unwrap();
        eprintln!("{enc}: {} bytes", bytes.len());
        let mut out = Vec::with_capacity(bytes.len());
        group.bench_function(BenchmarkId::new("write", enc), |b| {
            b.iter(|| {
                out.clear();
                writer.write_to(&mut out, "bench", &cloud, enc).unwrap();
            })
        });
        let mut back = PointCloud::with_capacity(cloud.len());
        group.bench_function(BenchmarkId::new("read", enc), |b| {
            b.iter(|| reader.parse_into(&bytes, "bench", &mut back).unwrap())
        });
    }
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
