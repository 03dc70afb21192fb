//! One Madgwick step (MARG and IMU-only) and one moving-average push.

use criterion::{black_box, criterion_group, criterion_main, Criterion};
use maploc_geom::{ImuSample, MonoTime};
use maploc_imu::{Madgwick, MadgwickParams, MovingAverage};
use nalgebra::Vector3;

fn sample(k: i64, mag: bool) -> ImuSample {
    ImuSample {
        t: MonoTime::from_micros(4_000 * k),
        accel: Vector3::new(0.1, -0.2, 9.8),
        gyro: Vector3::new(0.01, 0.02, -0.3),
        mag: mag.then(|| Vector3::new(0.2, 0.1, -0.4)),
    }
}

fn bench(c: &mut Criterion) {
    for (name, mag) in [("madgwick_marg_step", true), ("madgwick_imu_step", false)] {
        let mut f = Madgwick::new(MadgwickParams::default());
        let mut k = 0;
        f.update(&sample(k, true));
        c.bench_function(name, |b| {
            b.iter(|| {
                k += 1;
                black_box(f.update(black_box(&sample(k, mag))))
            })
        });
    }
    let mut avg = MovingAverage::new(20).unwrap();
    c.bench_function("moving_average_push_20", |b| {
        b.iter(|| black_box(avg.push(black_box(Vector3::new(0.1, 0.2, 9.8)))))
    });
}

criterion_group!(benches, bench);
criterion_main!(benches);
