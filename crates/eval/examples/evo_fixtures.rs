//! Writes the trajectory pair of the evo cross-check, `tests/fixtures/eval/evo_{gt,est}.txt`
//! (deterministic; run `cargo run -p maploc-eval --example evo_fixtures` to regenerate, then
//! re-run evo as `tests/fixtures/eval/README.md` says and update the recorded figures).
//!
//! Ground truth: a 20 s figure-eight with yaw and a little roll/pitch at 100 Hz. Estimate:
//! 50 Hz, from 0.5 s to 19.5 s, stamped 3 ms after a ground-truth stamp (so association has
//! to choose), with a constant map offset, a position random walk, white position and
//! rotation noise.

use std::f64::consts::PI;
use std::path::PathBuf;

use maploc_formats::tum::write_tum;
use maploc_geom::{MonoTime, Pose, StampedPose};
use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};
use rand::SeedableRng;
use rand_distr::{Distribution, Normal};

fn truth(t: f64) -> Pose {
    let w = 2.0 * PI / 15.0;
    Isometry3::from_parts(
        Translation3::new(
            2.0 * (w * t).sin(),
            1.2 * (2.0 * w * t).sin(),
            1.0 + 0.2 * (0.5 * w * t).sin(),
        ),
        UnitQuaternion::from_euler_angles(
            0.05 * (3.0 * w * t).sin(),
            0.04 * (2.0 * w * t).cos(),
            0.8 * (w * t).sin() + 0.1 * t,
        ),
    )
}

/// Rounds to what a file needs (µm, 1e-9 of a quaternion), keeping the fixtures small.
fn rounded(p: &Pose) -> Pose {
    let r = |x: f64, s: f64| (x * s).round() / s;
    let t = p.translation.vector.map(|x| r(x, 1e6));
    let q = p.rotation.quaternion();
    let q = nalgebra::Quaternion::new(r(q.w, 1e9), r(q.i, 1e9), r(q.j, 1e9), r(q.k, 1e9));
    Isometry3::from_parts(Translation3::from(t), UnitQuaternion::new_unchecked(q))
}

fn main() -> Result<(), Box<dyn std::error::Error>> {
    let dir = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("../../tests/fixtures/eval");
    let gt: Vec<StampedPose> = (0..=2000)
        .map(|k| StampedPose {
            t: MonoTime::from_millis_f64(10.0 * k as f64),
            pose: rounded(&truth(0.01 * k as f64)),
        })
        .collect();

    let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(20261213);
    let white_pos = Normal::new(0.0, 0.01)?;
    let white_rot = Normal::new(0.0, 0.3f64.to_radians())?;
    let walk = Normal::new(0.0, 0.002)?;
    let offset = Isometry3::from_parts(
        Translation3::new(0.05, -0.03, 0.02),
        UnitQuaternion::from_euler_angles(0.0, 0.0, 1.0f64.to_radians()),
    );
    let mut drift = Vector3::zeros();
    let mut est = Vec::new();
    for k in 25..=975 {
        let t_ms = 20.0 * k as f64 + 3.0;
        let mut p = offset * truth(t_ms * 1e-3);
        drift += Vector3::from_fn(|_, _| walk.sample(&mut rng));
        p.translation.vector += drift + Vector3::from_fn(|_, _| white_pos.sample(&mut rng));
        let noise = Vector3::from_fn(|_, _| white_rot.sample(&mut rng));
        p.rotation *= UnitQuaternion::from_scaled_axis(noise);
        est.push(StampedPose {
            t: MonoTime::from_millis_f64(t_ms),
            pose: rounded(&p),
        });
    }
    write_tum(dir.join("evo_gt.txt"), &gt)?;
    write_tum(dir.join("evo_est.txt"), &est)?;
    println!(
        "wrote {} + {} poses to {}",
        gt.len(),
        est.len(),
        dir.display()
    );
    Ok(())
}
