//! The coarse-to-fine schedule ([`crate::Schedule`]): per iteration the correspondence gate,
//! the kernel scale tied to it, the factor and which source points are paired.

use maploc_geom::Vector6;
use nalgebra::Vector3;

use super::factor::Factor;
use crate::params::IcpParams;

/// Lever arm that turns an update's rotation into a distance for the gate schedule, m: the
/// far half of a depth frame's range.
const SETTLE_LEVER_M: f64 = 3.0;

/// What one iteration uses.
#[derive(Copy, Clone, Debug)]
pub(super) struct Stage {
    /// Correspondence gate, m.
    pub gate: f64,
    /// The gate has reached the final one: only now may the run converge.
    pub at_final: bool,
    /// Scale of the robust kernel, m.
    pub kernel_scale: f64,
    pub factor: Factor,
    /// Pair every finite source point (point-to-plane) instead of the sample: the sample's
    /// noise would bias the estimate.
    pub every_point: bool,
}

/// The gate, shrinking once an update has settled.
pub(super) struct GateSchedule {
    gate: f64,
    final_gate: f64,
    shrink: f64,
    settle_ratio: f64,
    kernel_scale_ratio: f64,
    kernel_min_scale_m: f64,
    point_to_point_above_m: Option<f64>,
    full_resolution_at_final_gate: bool,
}

impl GateSchedule {
    /// Without a schedule the final gate holds from the first iteration (PCL).
    pub fn new(p: &IcpParams) -> Self {
        let final_gate = p.final_gate();
        GateSchedule {
            gate: p.schedule.map_or(final_gate, |s| s.start_m.max(final_gate)),
            final_gate,
            shrink: p.schedule.map_or(1.0, |s| s.shrink),
            settle_ratio: p.schedule.map_or(f64::INFINITY, |s| s.settle_ratio),
            kernel_scale_ratio: p.kernel_scale_ratio,
            kernel_min_scale_m: p.kernel_min_scale_m,
            point_to_point_above_m: p.point_to_point_above_m,
            full_resolution_at_final_gate: p.full_resolution_at_final_gate,
        }
    }

    pub fn stage(&self) -> Stage {
        let gate = self.gate;
        let at_final = gate <= self.final_gate;
        let every_point = at_final && self.full_resolution_at_final_gate;
        let point_to_point = self.point_to_point_above_m.is_some_and(|d| gate > d);
        Stage {
            gate,
            at_final,
            kernel_scale: (self.kernel_scale_ratio * gate).max(self.kernel_min_scale_m),
            factor: if point_to_point && !every_point {
                Factor::PointToPoint
            } else {
                Factor::PointToPlane
            },
            every_point,
        }
    }

    /// After the update `delta` (rotation first): an update that moved (translation plus
    /// the lever arm times rotation) at most `settle_ratio` times the gate shrinks it.
    pub fn settle(&mut self, delta: &Vector6) {
        let moved = Vector3::new(delta[3], delta[4], delta[5]).norm()
            + SETTLE_LEVER_M * Vector3::new(delta[0], delta[1], delta[2]).norm();
        if moved <= self.settle_ratio * self.gate {
            self.gate = (self.gate * self.shrink).max(self.final_gate);
        }
    }
}
