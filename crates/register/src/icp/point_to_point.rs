//! PCL's point-to-point iteration: exact nearest pairs inside the gate, the closed-form SVD
//! update left-multiplied onto the estimate, PCL's stopping rules.

use maploc_geom::Pose;

use super::correspondence::nearest;
use super::rigid::{f32s, v3, Rt};
use super::termination::{beyond_max_correction, PclCriteria};
use super::Icp;
use crate::error::RegisterError;
use crate::map_index::MapIndex;
use crate::result::StopReason;
use crate::svd::CorrelationSums;

impl Icp {
    /// One point-to-point run from `initial` over the sample: (pose, iterations, stop).
    pub(super) fn run_point_to_point(
        &self,
        map: &MapIndex,
        initial: &Pose,
    ) -> Result<(Pose, u32, StopReason), RegisterError> {
        let p = &self.params;
        let gate = p.final_gate();
        let gate2 = gate * gate;
        let mut criteria = PclCriteria::new(p);
        let mut t = *initial;
        let mut it = 0u32;
        loop {
            let rt = Rt::of(&t);
            let mut sums = CorrelationSums::default();
            let mut sq_sum = 0.0;
            for s in &self.sample {
                let q = rt.apply(s);
                let Some(j) = nearest(map, p.search, &f32s(&q)) else {
                    continue;
                };
                let m = v3(&map.points[j]);
                let d2 = (q - m).norm_squared();
                if d2 <= gate2 {
                    sums.add(&q, &m);
                    sq_sum += d2;
                }
            }
            if sums.n < p.min_correspondences {
                return Ok((t, it + 1, StopReason::TooFewCorrespondences));
            }
            let delta = sums
                .solve()
                .map_err(|singular_values| RegisterError::DegenerateSvd {
                    iteration: it + 1,
                    count: sums.n,
                    singular_values,
                })?;
            // PCL: `final = delta * final`.
            let next = delta * t;
            it += 1;
            if !next.to_homogeneous().iter().all(|x| x.is_finite())
                || beyond_max_correction(p.max_correction, initial, &next)
            {
                return Ok((t, it, StopReason::Diverged));
            }
            t = next;
            if let Some(stop) = criteria.check(it, &delta, sq_sum / sums.n as f64) {
                return Ok((t, it, stop));
            }
        }
    }
}
