//! One Gauss-Newton run on SE(3): per iteration the schedule's stage, the pairs, the normal
//! equations, a trust-region step `T <- T exp([phi; rho])`, and the stopping rules.

use maploc_geom::cloud::is_finite;
use maploc_geom::pose;
use maploc_geom::{PointCloud, Pose, Vector6};
use nalgebra::Vector3;

use super::correspondence::Matcher;
use super::factor::{Factor, Factors};
use super::normal_equations::NormalEquations;
use super::rigid::{f32s, Rt};
use super::schedule::{GateSchedule, Stage};
use super::termination::{beyond_max_correction, GaussNewtonCriteria};
use super::{sensor_of, Icp};
use crate::map_index::MapIndex;
use crate::params::Search;
use crate::result::StopReason;

/// Largest rotation of one Gauss-Newton step, rad.
const MAX_STEP_ROTATION: f64 = 0.2;

impl Icp {
    /// One Gauss-Newton run from `initial`: (pose, iterations, stop).
    pub(super) fn run_point_to_plane(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        initial: &Pose,
    ) -> (Pose, u32, StopReason) {
        let p = self.params;
        let mut schedule = GateSchedule::new(&p);
        let mut criteria = GaussNewtonCriteria::new(&p);
        let sensor = sensor_of(source);
        let mut t = *initial;
        // The previous iteration's robust residual sigma.
        let mut spread: Option<f64> = None;
        for it in 1..=p.max_iterations {
            self.links.begin_iteration();
            let stage = schedule.stage();
            let cull = !stage.at_final || p.cull_back_faces_at_final_gate;
            let matcher = Matcher::new(map, p.search, Rt::of(&t), &sensor, cull);
            let scale = kernel_scale(&p, &stage, spread);
            let factors = Factors::new(&p, &matcher.rt.r, stage.gate, scale);
            let mut eq = NormalEquations::new(stage.gate);
            if stage.every_point {
                self.pair_every_point(&matcher, &factors, source, &mut eq);
            } else {
                self.pair_sample(&matcher, &factors, &stage, &mut eq);
            }
            if eq.count < p.min_correspondences {
                return (t, it, StopReason::TooFewCorrespondences);
            }
            spread = eq.spread.sigma();
            let delta = clamp_step(eq.solve(p.update_condition_max), stage.gate);
            let next = pose::perturb(&t, &delta);
            if !delta.iter().all(|x| x.is_finite())
                || beyond_max_correction(p.max_correction, initial, &next)
            {
                return (t, it, StopReason::Diverged);
            }
            t = next;
            self.links
                .after_step(&delta, stage.every_point && p.search == Search::VoxelLookup);
            if let Some(stop) = criteria.check(stage.gate, stage.at_final, &delta, eq.mse()) {
                return (t, it, stop);
            }
            schedule.settle(&delta);
        }
        (t, p.max_iterations, StopReason::MaxIterations)
    }

    /// Point-to-plane pairs of every finite source point, starting from the previous
    /// iteration's links when the step was small.
    fn pair_every_point(
        &mut self,
        matcher: &Matcher,
        factors: &Factors,
        source: &PointCloud,
        eq: &mut NormalEquations,
    ) {
        let warm = self.links.begin_pass(matcher.search);
        for (k, pt) in source.points.iter().filter(|p| is_finite(p)).enumerate() {
            let s = [pt.x, pt.y, pt.z];
            let q = matcher.rt.apply(&s);
            let qf = f32s(&q);
            let j = self
                .links
                .nearest(k, warm, matcher.map, matcher.search, &qf)
                .and_then(|j| matcher.visible(j, &qf));
            self.links.record(k, warm, j);
            if let Some(j) = j {
                factors.add(Factor::PointToPlane, eq, matcher.map, &s, &q, j);
            }
        }
        self.links.end_pass();
    }

    /// Pairs of the sample for the stage's factor; point-to-plane pairs need compatible
    /// normals when the source has them.
    fn pair_sample(
        &self,
        matcher: &Matcher,
        factors: &Factors,
        stage: &Stage,
        eq: &mut NormalEquations,
    ) {
        let p = &self.params;
        // Unused without source normals (the pairs then carry `None`).
        let min_normal_cos = p
            .max_normal_angle_deg
            .map_or(-1.0, |a| a.to_radians().cos());
        let normals = &self.source_normals.normals;
        let pair_all = |eq: &mut NormalEquations, with_normals: bool| {
            for (k, s) in self.sample.iter().enumerate() {
                let normal = normals.get(k).copied().flatten().filter(|_| with_normals);
                if let Some((q, j)) = matcher.pair(s, stage.factor, normal, min_normal_cos) {
                    factors.add(stage.factor, eq, matcher.map, s, &q, j);
                }
            }
        };
        pair_all(eq, true);
        if stage.factor == Factor::PointToPlane
            && eq.count < p.min_correspondences
            && !normals.is_empty()
        {
            // A guess rotated further off than the normal test allows (a tuning pair 30+ deg
            // apart): this iteration pairs by distance alone.
            eq.reset();
            pair_all(eq, false);
        }
    }
}

/// The stage's gate-tied kernel scale, or at the final gate `kernel_residual_sigmas` times
/// the previous iteration's residual sigma within `[kernel_min_scale_m, gate-tied]`.
fn kernel_scale(p: &crate::params::IcpParams, stage: &Stage, spread: Option<f64>) -> f64 {
    match spread {
        Some(sigma) if stage.at_final && p.kernel_residual_sigmas > 0.0 => {
            (p.kernel_residual_sigmas * sigma).clamp(
                p.kernel_min_scale_m.min(stage.kernel_scale),
                stage.kernel_scale,
            )
        }
        _ => stage.kernel_scale,
    }
}

/// Scales a step down so it rotates at most [`MAX_STEP_ROTATION`] and translates at most the
/// current gate: a trust region against the huge steps an ill-conditioned first iteration
/// (a small object seen through a wide gate) would otherwise take.
fn clamp_step(delta: Vector6, gate: f64) -> Vector6 {
    let rot = Vector3::new(delta[0], delta[1], delta[2]).norm();
    let trans = Vector3::new(delta[3], delta[4], delta[5]).norm();
    let s = (MAX_STEP_ROTATION / rot).min(gate / trans).min(1.0);
    if s.is_finite() {
        delta * s
    } else {
        delta
    }
}
