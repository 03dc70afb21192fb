//! Starting later or from a saved state: `--from` on a recording, and `--state-dir` resuming
//! after a restart in flight.

use anyhow::bail;

use maploc_geom::Sequence;

use super::RunArgs;
use crate::config::Config;

/// Drops what a recording holds before `from_s` seconds (its first sample's time is 0).
pub(super) fn start_at(seq: &mut Sequence, from_s: f64) -> anyhow::Result<()> {
    if from_s == 0.0 {
        return Ok(());
    }
    if !(from_s.is_finite() && from_s > 0.0) {
        bail!("--from {from_s}: must be positive seconds");
    }
    let t0 = seq
        .imu
        .first()
        .map_or(maploc_geom::MonoTime::ZERO, |r| r.sample.t);
    let from = maploc_geom::MonoTime(t0.0 + (from_s * 1e9).round() as i64);
    seq.imu.retain(|r| r.sample.t >= from);
    seq.frames.retain(|f| f.t >= from);
    if seq.imu.len() < 2 || seq.frames.is_empty() {
        bail!("--from {from_s}: the recording ends before that");
    }
    Ok(())
}

/// The saved state to resume from, when `--state-dir` has a fresh and tracked one.
pub(super) fn resume_state(
    args: &RunArgs,
    cfg: &Config,
) -> Option<maploc_rt::resume::PersistedState> {
    let dir = args.state_dir.as_deref()?;
    match maploc_rt::resume::read_fresh(
        dir,
        cfg.run.resume_within_s,
        maploc_rt::resume::unix_now_s(),
    ) {
        Ok(s) => {
            println!(
                "run: resuming from the state saved {:.1} s ago in {} (no rest recording)",
                maploc_rt::resume::unix_now_s() - s.unix_time_s,
                dir.display()
            );
            Some(s)
        }
        Err(why) => {
            println!("run: starting afresh: {why}");
            None
        }
    }
}

/// Starts the filter from a saved state: its pose as the origin, its gravity and biases as
/// known, and an uncertainty wide enough that the first frames go through acquisition (the
/// rig moved on while the daemon was down).
pub(super) fn resume_from(
    s: &maploc_rt::resume::PersistedState,
    params: &mut maploc_fusion::LocalizerParams,
    origin: &mut maploc_geom::Pose,
) {
    let [x, y, z, w] = s.orientation_xyzw;
    *origin = maploc_geom::Pose::from_parts(
        nalgebra::Translation3::from(nalgebra::Vector3::from(s.position)),
        nalgebra::UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(w, x, y, z)),
    );
    let e = &mut params.eskf;
    e.gravity_map = Some(s.gravity_map);
    e.initial_accel_bias = Some(s.accel_bias);
    e.initial_gyro_bias = Some(s.gyro_bias);
    let ra = &params.reacquire;
    e.initial_sigma_position = e
        .initial_sigma_position
        .max(1.5 * ra.trigger_sigma_position);
    e.initial_sigma_rotation = e
        .initial_sigma_rotation
        .max(1.5 * ra.trigger_sigma_rotation);
    e.initial_sigma_velocity = e.initial_sigma_velocity.max(1.0);
}
