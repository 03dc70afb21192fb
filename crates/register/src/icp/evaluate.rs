//! The result of a run: diagnostics of its final pose over every finite source point (fit,
//! inlier ratio, information, covariance, degeneracy) and the inlier-ratio verdict; and
//! PCL's fitness score.

use maploc_geom::cloud::is_finite;
use maploc_geom::{PointCloud, Pose};
use nalgebra::Matrix6;

use super::correspondence::Matcher;
use super::rigid::{f32s, v3, Rt};
use super::{sensor_of, Icp};
use crate::diagnostics::{covariance_and_degeneracy, plane_jacobian};
use crate::map_index::MapIndex;
use crate::result::{RegistrationResult, StopReason};

impl Icp {
    /// Diagnostics of the final pose over every finite source point.
    pub(super) fn evaluate(
        &self,
        map: &MapIndex,
        source: &PointCloud,
        finite: usize,
        transform: Pose,
        iterations: u32,
        stop: StopReason,
    ) -> RegistrationResult {
        let p = &self.params;
        let gate = p.final_gate();
        let gate2 = gate * gate;
        let matcher = Matcher::new(
            map,
            p.search,
            Rt::of(&transform),
            &sensor_of(source),
            p.cull_back_faces_at_final_gate,
        );
        let rt = matcher.rt;
        let mut h = Matrix6::<f64>::zeros();
        let mut correspondences = 0usize;
        let mut d2_sum = 0.0;
        let mut plane_count = 0usize;
        let mut r2_sum = 0.0;
        let warm = self.links.fresh_for(finite);
        for (k, pt) in source.points.iter().filter(|p| is_finite(p)).enumerate() {
            let s = [pt.x, pt.y, pt.z];
            let q = rt.apply(&s);
            let qf = f32s(&q);
            let Some(j) = self
                .links
                .nearest(k, warm, map, p.search, &qf)
                .and_then(|j| matcher.visible(j, &qf))
            else {
                continue;
            };
            let diff = q - v3(&map.points[j]);
            let d2 = diff.norm_squared();
            if d2 > gate2 {
                continue;
            }
            correspondences += 1;
            d2_sum += d2;
            if map.normal_ok[j] {
                let n = v3(&map.normals[j]);
                let r = n.dot(&diff);
                let jac = plane_jacobian(&v3(&s), &(rt.r.transpose() * n));
                h.syger(1.0, &jac, &jac, 1.0);
                plane_count += 1;
                r2_sum += r * r;
            }
        }
        h.fill_upper_triangle_with_lower_triangle();
        let residual_variance = if plane_count > 6 {
            r2_sum / (plane_count - 6) as f64
        } else {
            f64::MAX.sqrt()
        };
        let (covariance, degeneracy) = covariance_and_degeneracy(
            &h,
            residual_variance,
            &p.covariance,
            p.degeneracy_condition_max,
        );
        let inlier_ratio = correspondences as f64 / finite as f64;
        let stop = if stop.is_converged() && inlier_ratio < p.min_inlier_ratio {
            StopReason::PoorFit
        } else {
            stop
        };
        RegistrationResult {
            transform,
            iterations,
            starts: 1,
            stop,
            fitness: if correspondences > 0 {
                d2_sum / correspondences as f64
            } else {
                f64::MAX
            },
            correspondences,
            inlier_ratio,
            inlier_rmse: if plane_count > 0 {
                (r2_sum / plane_count as f64).sqrt()
            } else {
                0.0
            },
            information: h,
            covariance,
            degeneracy,
        }
    }
}

/// PCL's `Registration::getFitnessScore(max_range)`: mean squared distance from each finite
/// source point, moved by `transform`, to its exact nearest map point, over the points whose
/// squared distance is `<= max_range` (PCL compares the squared distance with `max_range`
/// itself, not its square; pass `f64::MAX` for PCL's default). `f64::MAX` when no point qualifies.
pub fn fitness_score(map: &MapIndex, source: &PointCloud, transform: &Pose, max_range: f64) -> f64 {
    let rt = Rt::of(transform);
    let (mut sum, mut n) = (0.0, 0usize);
    for pt in source.points.iter().filter(|p| is_finite(p)) {
        let q = rt.apply(&[pt.x, pt.y, pt.z]);
        let (j, _) = map.nearest_exact(&f32s(&q));
        let d2 = (q - v3(&map.points[j])).norm_squared();
        if d2 <= max_range {
            sum += d2;
            n += 1;
        }
    }
    if n > 0 {
        sum / n as f64
    } else {
        f64::MAX
    }
}
