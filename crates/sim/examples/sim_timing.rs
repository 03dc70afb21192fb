//! Times one default simulation (furnished room, figure-eight, 10 s, 640x480 @ 30 Hz, 250 Hz
//! IMU, 2 cm map): `cargo run --release -p maploc-sim --example sim_timing [SECONDS]`.

use std::time::Instant;

use maploc_sim::{simulate, SimConfig};

fn main() {
    let duration = std::env::args()
        .nth(1)
        .map(|s| s.parse::<f64>().expect("SECONDS must be a number"))
        .unwrap_or(10.0);
    let cfg = SimConfig {
        duration_s: duration,
        ..SimConfig::default()
    };
    let start = Instant::now();
    let out = simulate(&cfg).expect("the default configuration is valid");
    let dt = start.elapsed().as_secs_f64();
    println!(
        "{duration} s sequence: {} frames {}x{}, {} IMU samples, {} map points in {dt:.2} s \
         ({:.1} ms per frame overall)",
        out.sequence.frames.len(),
        cfg.camera.width,
        cfg.camera.height,
        out.sequence.imu.len(),
        out.map.len(),
        1e3 * dt / out.sequence.frames.len() as f64
    );
}
