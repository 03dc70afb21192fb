//! The rescue ([`Rescue`]): restarts around the guess of a run that slid away from it and
//! settled doubtfully, and the choice among the results.

use maploc_geom::pose::{self, pose_distance};
use maploc_geom::{Pose, Vector6};

use crate::error::RegisterError;
use crate::params::Rescue;
use crate::result::{RegistrationResult, StopReason};

/// Restarts from around `initial` when `first` slid away from it and settled doubtfully;
/// `attempt` runs and evaluates one start. The best result.
pub(super) fn rescue(
    rescue: &Rescue,
    initial: &Pose,
    first: RegistrationResult,
    mut attempt: impl FnMut(&Pose) -> Result<RegistrationResult, RegisterError>,
) -> Result<RegistrationResult, RegisterError> {
    let d = rescue.translation_m;
    let a = rescue.rotation_deg.to_radians();
    let settled_well =
        |r: &RegistrationResult| r.stop.is_converged() && r.inlier_ratio >= rescue.confirm_below;
    // Only a run that slid away from its start (half the restart offsets or more) can have
    // fallen into a neighbouring minimum; a poor fit that stayed put is a map that does not
    // cover the frame (moved furniture), which restarts cannot mend.
    let (moved_t, moved_r) = pose_distance(initial, &first.transform);
    let slid = moved_t >= 0.5 * d || moved_r >= 0.5 * a;
    let doubtful =
        first.stop == StopReason::PoorFit || (first.stop.is_converged() && !settled_well(&first));
    if !slid || !doubtful {
        return Ok(first);
    }
    let mut best = first;
    for k in 0..12 {
        let start = initial * pose::exp(&restart_offset(k, d, a));
        let mut r = attempt(&start)?;
        r.starts = best.starts + 1;
        // Settled well beats the rest, and among those the smaller residual (a slip a few cm
        // off keeps the frame inside the gate but fits its planes worse); then converged
        // beats poor fit, then the larger share of the frame explained.
        let better = match (settled_well(&r), settled_well(&best)) {
            (true, true) => r.inlier_rmse < best.inlier_rmse,
            (true, false) => true,
            (false, true) => false,
            (false, false) => {
                (r.stop.is_converged(), r.inlier_ratio)
                    > (best.stop.is_converged(), best.inlier_ratio)
            }
        };
        if better {
            best = r;
        } else {
            best.starts = r.starts;
        }
    }
    // Far from its start, a fit needs the stronger evidence: unconfirmed, it is poor.
    if best.stop.is_converged() && !settled_well(&best) {
        best.stop = StopReason::PoorFit;
    }
    Ok(best)
}

/// Restart `k` of 12 as a right perturbation (rotation first): `d` m along the source axes
/// x, y, z, then -x, -y, -z (k < 6); then `a` rad about them in the same order.
fn restart_offset(k: usize, d: f64, a: f64) -> Vector6 {
    let axis = k % 3;
    let sign = if (k / 3).is_multiple_of(2) { 1.0 } else { -1.0 };
    let mut delta = Vector6::zeros();
    if k < 6 {
        delta[3 + axis] = sign * d;
    } else {
        delta[axis] = sign * a;
    }
    delta
}
