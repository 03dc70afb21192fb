//! The ICP driver: correspondence search, the two update rules and their stopping rules.
//!
//! # Point-to-point (PCL-compatible)
//! Follows `pcl::IterativeClosestPoint` (PCL 1.13) with `TransformationEstimationSVD` and
//! `DefaultConvergenceCriteria`:
//! - the initial guess is applied first; each iteration pairs every source point with its exact
//!   nearest map point (k-d tree), keeps pairs with squared distance `<= max_correspondence_distance^2`,
//!   stops with too few pairs (PCL: fewer than 3), computes the SVD update from the moved points
//!   and **left**-multiplies it onto the estimate (PCL: `final = delta * final`);
//! - the stopping rules are checked after each update in PCL's order: iterations reached
//!   `max_iterations`; the update's rotation cosine `>= transformation_rotation_epsilon` (or
//!   `1 - transformation_epsilon`) and squared translation `<= transformation_epsilon`; the
//!   absolute (`mse_absolute_epsilon`) then relative (`euclidean_fitness_epsilon`) change of
//!   the mean squared pair distance measured *before* the update; each rule only fires after
//!   `max_iterations_similar_transforms` consecutive similar iterations.
//!
//! Deliberate differences from PCL: running out of iterations is [`StopReason::MaxIterations`],
//! not "converged"; a degenerate SVD (collinear or coincident pairs) is an error instead of an
//! arbitrary rotation; NaN source points are skipped instead of being undefined behaviour; an
//! optional `max_correction` bound reports divergence; arithmetic is f64 (PCL: float for
//! `PointXYZ`); the result carries diagnostics PCL does not compute.
//!
//! # Point-to-plane (default)
//! Gauss-Newton on SE(3) with right perturbation `T <- T exp([phi; rho])` (rotation first, the
//! Jacobian of [`crate::diagnostics::plane_jacobian`]), iteratively reweighted by the robust
//! kernel, with a coarse-to-fine correspondence gate ([`crate::Schedule`]) and the kernel scale
//! tied to the gate. Correspondences come from the map's dense nearest-point grid refined by a
//! descent on the neighbour graph ([`MapIndex::nearest_fast`]) or the k-d tree, and only from
//! map points with a good normal. (The grid cell's candidate alone is off by up to a cell
//! along the surface: on the simulator's furnished room that biased the optimum by 5-10 mm.) The source is
//! subsampled to `max_source_points` evenly strided points per iteration. Convergence is
//! declared only at the final gate.
//!
//! Visibility: the source's viewpoint is its sensor; a map point whose normal is oriented
//! ([`MapIndex::is_oriented`]: a face of a thin structure) and turned away from the sensor is
//! never a correspondence, in the iterations or the diagnostics: the nearest point of the
//! structure's visible face replaces it ([`MapIndex::visible`]). Without this a frame a
//! board's thickness off matches the hidden face as well as the visible one. In the sampled
//! (coarse) iterations a pair also needs the source normal and the map normal within
//! `max_normal_angle_deg`.

use maploc_geom::cloud::is_finite;
use maploc_geom::pose::{self, pose_distance};
use maploc_geom::{PointCloud, Pose, Vector6};
use nalgebra::{Matrix3, Matrix6, SymmetricEigen, Vector3};

use crate::diagnostics::{covariance_and_degeneracy, plane_jacobian};
use crate::error::RegisterError;
use crate::map_index::MapIndex;
use crate::params::{IcpParams, Method, Rescue, Search};
use crate::result::{RegistrationResult, StopReason};
use crate::source_normals::SourceNormals;
use crate::svd::CorrelationSums;

/// Reusable ICP state: parameters (validated once) and the source sample buffer.
pub struct Icp {
    params: IcpParams,
    sample: Vec<[f32; 3]>,
    /// Map point matched by each finite source point in the previous full-resolution
    /// iteration ([`NO_LINK`] = none): the next one starts its graph descent there.
    links: Vec<u32>,
    /// `links` hold the final pose's matches up to a small last step (this call's last
    /// iteration was at full resolution and moved little): the diagnostics start from them.
    links_fresh: bool,
    /// Normals of the sample for normal-compatible coarse correspondences.
    source_normals: SourceNormals,
}

/// No correspondence in [`Icp::links`].
const NO_LINK: u32 = u32::MAX;

/// Source points whose links are reserved up front (a VGA frame voxelized at 2-5 cm has
/// 8-30k); a larger frame grows the buffer once.
const LINKS_RESERVED: usize = 32_768;

/// The estimate as a matrix and vector, for fast point transforms.
#[derive(Copy, Clone)]
struct Rt {
    r: Matrix3<f64>,
    t: Vector3<f64>,
}

impl Rt {
    fn of(p: &Pose) -> Rt {
        Rt {
            r: *p.rotation.to_rotation_matrix().matrix(),
            t: p.translation.vector,
        }
    }

    #[inline]
    fn apply(&self, p: &[f32; 3]) -> Vector3<f64> {
        self.r * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + self.t
    }
}

/// The sensor's origin in the source's axes (the cloud's viewpoint, e.g. `t_imu_cam`).
fn sensor_of(source: &PointCloud) -> [f32; 3] {
    source.viewpoint.translation.vector.into()
}

#[inline]
fn v3(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

#[inline]
fn f32s(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}

/// Correspondence lookup for a moved source point: map index (grid + graph descent, or exact).
#[inline]
fn lookup(map: &MapIndex, search: Search, q: &[f32; 3]) -> Option<usize> {
    match search {
        Search::KdTree => Some(map.nearest_exact(q).0),
        Search::VoxelLookup => map.nearest_fast(q).map(|(i, _)| i),
    }
}

impl Icp {
    /// Validates `params` and reserves the sample buffer.
    pub fn new(params: IcpParams) -> Result<Icp, RegisterError> {
        params.validate()?;
        Ok(Icp {
            params,
            sample: Vec::with_capacity(if params.max_source_points > 0 {
                params.max_source_points
            } else {
                0
            }),
            links_fresh: false,
            links: Vec::with_capacity(
                if params.method == Method::PointToPlane && params.search == Search::VoxelLookup {
                    LINKS_RESERVED
                } else {
                    0
                },
            ),
            source_normals: SourceNormals::with_capacity(
                if params.method == Method::PointToPlane {
                    LINKS_RESERVED
                } else {
                    0
                },
                params.max_source_points,
            ),
        })
    }

    pub fn params(&self) -> &IcpParams {
        &self.params
    }

    /// Registers `source` (any frame; for the localizer already in IMU axes) against `map`,
    /// starting from `initial` (`t_map_source`, e.g. the predicted `t_map_imu`). NaN source
    /// points are skipped. Allocates nothing once the sample buffer has reached its size (at
    /// the first call at the latest).
    pub fn align(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        initial: &Pose,
    ) -> Result<RegistrationResult, RegisterError> {
        let q = initial.rotation.coords;
        if !q.iter().all(|x| x.is_finite()) {
            return Err(RegisterError::NonFiniteInitialGuess { what: "rotation" });
        }
        if !initial.translation.vector.iter().all(|x| x.is_finite()) {
            return Err(RegisterError::NonFiniteInitialGuess {
                what: "translation",
            });
        }
        // Renormalise: a guess built from rounded numbers may be slightly off the unit sphere.
        let initial = Pose::from_parts(
            initial.translation,
            nalgebra::UnitQuaternion::new_normalize(initial.rotation.into_inner()),
        );
        if self.params.search == Search::VoxelLookup && map.grid.is_none() {
            return Err(RegisterError::InvalidParameter {
                name: "search",
                value: 0.0,
                why: "voxel_lookup needs a MapIndex built with a grid (MapIndexParams::grid)",
            });
        }
        self.links_fresh = false;
        let finite = self.fill_sample(source);
        if finite == 0 {
            return Err(RegisterError::EmptySource {
                total: source.len(),
            });
        }
        self.source_normals.normals.clear();
        if self.params.method == Method::PointToPlane && self.params.max_normal_angle_deg.is_some()
        {
            self.source_normals.compute(
                source
                    .points
                    .iter()
                    .filter(|p| is_finite(p))
                    .map(|p| p.coords.as_ref()),
                &self.sample,
                &sensor_of(source),
                self.params.source_normal_radius_m as f32,
            );
        }
        let first = self.attempt(map, source, finite, &initial)?;
        // Without the inlier-ratio verdict a partial overlap is expected, and the share of the
        // frame explained says nothing about the fit: no rescue either.
        match self
            .params
            .rescue
            .filter(|_| self.params.min_inlier_ratio > 0.0)
        {
            Some(rescue) => self.rescue(map, source, finite, &initial, first, &rescue),
            None => Ok(first),
        }
    }

    /// [`Rescue`]: restarts around `initial` when `first` slid away from it and settled
    /// doubtfully; the best result.
    fn rescue(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        finite: usize,
        initial: &Pose,
        first: RegistrationResult,
        rescue: &Rescue,
    ) -> Result<RegistrationResult, RegisterError> {
        let d = rescue.translation_m;
        let a = rescue.rotation_deg.to_radians();
        let settled_well = |r: &RegistrationResult| {
            r.stop.is_converged() && r.inlier_ratio >= rescue.confirm_below
        };
        // Only a run that slid away from its start (half the restart offsets or more) can
        // have fallen into a neighbouring minimum; a poor fit that stayed put is a map that
        // does not cover the frame (moved furniture), which restarts cannot mend.
        let (moved_t, moved_r) = pose_distance(initial, &first.transform);
        let slid = moved_t >= 0.5 * d || moved_r >= 0.5 * a;
        let doubtful = first.stop == StopReason::PoorFit
            || (first.stop.is_converged() && !settled_well(&first));
        if !slid || !doubtful {
            return Ok(first);
        }
        let mut best = first;
        for k in 0..12 {
            let axis = k % 3;
            let sign = if (k / 3) % 2 == 0 { 1.0 } else { -1.0 };
            let mut delta = Vector6::zeros();
            if k < 6 {
                delta[3 + axis] = sign * d;
            } else {
                delta[axis] = sign * a;
            }
            let start = initial * pose::exp(&delta);
            let mut r = self.attempt(map, source, finite, &start)?;
            r.starts = best.starts + 1;
            // Settled well beats the rest, and among those the smaller residual (a slip a
            // few cm off keeps the frame inside the gate but fits its planes worse); then
            // converged beats poor fit, then the larger share of the frame explained.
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

    /// One run from `initial` and the diagnostics of where it ended.
    fn attempt(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        finite: usize,
        initial: &Pose,
    ) -> Result<RegistrationResult, RegisterError> {
        self.links_fresh = false;
        let (transform, iterations, stop) = match self.params.method {
            Method::PointToPoint => self.run_point_to_point(map, initial)?,
            Method::PointToPlane => self.run_point_to_plane(map, source, initial),
        };
        Ok(self.evaluate(map, source, finite, transform, iterations, stop))
    }

    /// Evenly strided finite points, at most `max_source_points` (0 = all). Returns the
    /// number of finite points in `source`.
    fn fill_sample(&mut self, source: &PointCloud) -> usize {
        let finite = source.points.iter().filter(|p| is_finite(p)).count();
        self.sample.clear();
        let max = self.params.max_source_points;
        let stride = if max == 0 || finite <= max {
            1
        } else {
            finite.div_ceil(max)
        };
        for (k, p) in source.points.iter().filter(|p| is_finite(p)).enumerate() {
            if k % stride == 0 {
                self.sample.push([p.x, p.y, p.z]);
            }
        }
        finite
    }

    fn run_point_to_point(
        &self,
        map: &MapIndex,
        initial: &Pose,
    ) -> Result<(Pose, u32, StopReason), RegisterError> {
        let p = &self.params;
        let gate = p.final_gate();
        let gate2 = gate * gate;
        let rot_threshold = p.rotation_cosine_threshold();
        let mut t = *initial;
        let mut prev_mse = f64::MAX;
        let mut similar = 0u32;
        let mut it = 0u32;
        loop {
            let rt = Rt::of(&t);
            let mut sums = CorrelationSums::default();
            let mut sq_sum = 0.0;
            for s in &self.sample {
                let q = rt.apply(s);
                let Some(j) = lookup(map, p.search, &f32s(&q)) else {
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
            let next = delta * t;
            it += 1;
            if !next.to_homogeneous().iter().all(|x| x.is_finite())
                || self.out_of_bounds(initial, &next)
            {
                return Ok((t, it, StopReason::Diverged));
            }
            t = next;

            // PCL's DefaultConvergenceCriteria, in its order.
            if it >= p.max_iterations {
                return Ok((t, it, StopReason::MaxIterations));
            }
            let mut is_similar = false;
            let r = delta.rotation.to_rotation_matrix();
            let cos_angle = 0.5 * (r.matrix().trace() - 1.0);
            let translation_sqr = delta.translation.vector.norm_squared();
            if cos_angle >= rot_threshold && translation_sqr <= p.transformation_epsilon {
                if similar >= p.max_iterations_similar_transforms {
                    return Ok((t, it, StopReason::TransformationEpsilon));
                }
                is_similar = true;
            }
            let mse = sq_sum / sums.n as f64;
            let change = (mse - prev_mse).abs();
            if change < p.mse_absolute_epsilon || change / prev_mse < p.euclidean_fitness_epsilon {
                if similar >= p.max_iterations_similar_transforms {
                    return Ok((t, it, StopReason::FitnessEpsilon));
                }
                is_similar = true;
            }
            similar = if is_similar { similar + 1 } else { 0 };
            prev_mse = mse;
        }
    }

    fn out_of_bounds(&self, initial: &Pose, t: &Pose) -> bool {
        match self.params.max_correction {
            Some(m) => {
                let (dt, dr) = pose_distance(initial, t);
                !(dt <= m.translation_m && dr <= m.rotation_rad)
            }
            None => false,
        }
    }

    fn run_point_to_plane(
        &mut self,
        map: &MapIndex,
        source: &PointCloud,
        initial: &Pose,
    ) -> (Pose, u32, StopReason) {
        let p = self.params;
        let final_gate = p.final_gate();
        let mut warm_links = false;
        let mut small_step = false;
        let shrink = p.schedule.map_or(1.0, |s| s.shrink);
        let settle_ratio = p.schedule.map_or(f64::INFINITY, |s| s.settle_ratio);
        let mut gate = p.schedule.map_or(final_gate, |s| s.start_m.max(final_gate));
        let rot_threshold = p.rotation_cosine_threshold();
        let mut t = *initial;
        let mut prev: Option<(f64, f64)> = None; // (gate, mse) of the previous iteration
        let sensor = sensor_of(source);
        // Unused without source normals (the pairs then carry `None`).
        let min_normal_cos = p
            .max_normal_angle_deg
            .map_or(-1.0, |a| a.to_radians().cos());
        for it in 1..=p.max_iterations {
            self.links_fresh = false;
            let at_final = gate <= final_gate;
            let point_to_point = p.point_to_point_above_m.is_some_and(|d| gate > d);
            let scale = (p.kernel_scale_ratio * gate).max(p.kernel_min_scale_m);
            let mut acc = Normal::new(
                Rt::of(&t),
                &sensor,
                min_normal_cos,
                gate,
                scale,
                p.kernel,
                p.range_weight_m,
            );
            if at_final && p.full_resolution_at_final_gate {
                // Once the steps are small, consecutive poses differ by millimetres: with the
                // grid, each point's graph descent starts from its previous map point (a step
                // or two) instead of the 8 grid cells. After a large step the cold lookup is
                // needed: the graph does not connect separate surfaces.
                let warm = warm_links && small_step && p.search == Search::VoxelLookup;
                if !warm {
                    self.links.clear();
                }
                for (k, pt) in source.points.iter().filter(|p| is_finite(p)).enumerate() {
                    let s = [pt.x, pt.y, pt.z];
                    let q = acc.rt.apply(&s);
                    let qf = f32s(&q);
                    let j = match (warm, self.links.get(k).copied()) {
                        (true, Some(l)) if l != NO_LINK => Some(map.descend(l, &qf, |_| true).0),
                        _ => lookup(map, p.search, &qf),
                    }
                    .and_then(|j| map.visible(j, &qf, &acc.sensor));
                    let l = j.map_or(NO_LINK, |j| j as u32);
                    if warm {
                        self.links[k] = l;
                    } else {
                        self.links.push(l);
                    }
                    if let Some(j) = j {
                        acc.add_plane_at(map, &s, &q, j);
                    }
                }
                warm_links = true;
            } else if point_to_point {
                for s in &self.sample {
                    acc.add_point(map, p.search, s);
                }
            } else {
                let normals = &self.source_normals.normals;
                for (k, s) in self.sample.iter().enumerate() {
                    acc.add_plane(map, p.search, s, normals.get(k).copied().flatten());
                }
                if acc.count < p.min_correspondences && !normals.is_empty() {
                    // A guess rotated further off than the normal test allows (a tuning pair
                    // 30+ deg apart): this iteration pairs by distance alone.
                    acc.reset();
                    for s in &self.sample {
                        acc.add_plane(map, p.search, s, None);
                    }
                }
            }
            if acc.count < p.min_correspondences {
                return (t, it, StopReason::TooFewCorrespondences);
            }
            let delta = clamp_step(
                solve_normal_equations(&acc.information(), &acc.g, p.update_condition_max),
                gate,
            );
            let next = pose::perturb(&t, &delta);
            if !delta.iter().all(|x| x.is_finite()) || self.out_of_bounds(initial, &next) {
                return (t, it, StopReason::Diverged);
            }
            t = next;
            small_step = Vector3::new(delta[0], delta[1], delta[2]).norm() < WARM_MAX_ROTATION
                && Vector3::new(delta[3], delta[4], delta[5]).norm() < WARM_MAX_TRANSLATION;
            self.links_fresh = at_final
                && p.full_resolution_at_final_gate
                && p.search == Search::VoxelLookup
                && small_step;
            let mse = acc.r2_sum / acc.count as f64;
            if at_final {
                let phi = Vector3::new(delta[0], delta[1], delta[2]);
                let rho = Vector3::new(delta[3], delta[4], delta[5]);
                if phi.norm().cos() >= rot_threshold
                    && rho.norm_squared() <= p.transformation_epsilon
                {
                    return (t, it, StopReason::TransformationEpsilon);
                }
                // MSEs are only comparable under the same gate and point set.
                if let Some((pg, pm)) = prev {
                    let change = (mse - pm).abs();
                    if pg == gate
                        && (change < p.mse_absolute_epsilon
                            || change / pm < p.euclidean_fitness_epsilon)
                    {
                        return (t, it, StopReason::FitnessEpsilon);
                    }
                }
            }
            prev = Some((gate, mse));
            let moved = Vector3::new(delta[3], delta[4], delta[5]).norm()
                + SETTLE_LEVER_M * Vector3::new(delta[0], delta[1], delta[2]).norm();
            if moved <= settle_ratio * gate {
                gate = (gate * shrink).max(final_gate);
            }
        }
        (t, p.max_iterations, StopReason::MaxIterations)
    }

    /// Diagnostics of the final pose over every finite source point.
    fn evaluate(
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
        let rt = Rt::of(&transform);
        let sensor: [f64; 3] = rt.apply(&sensor_of(source)).into();
        let mut h = Matrix6::<f64>::zeros();
        let mut correspondences = 0usize;
        let mut d2_sum = 0.0;
        let mut plane_count = 0usize;
        let mut r2_sum = 0.0;
        let warm = self.links_fresh && self.links.len() == finite;
        for (k, pt) in source.points.iter().filter(|p| is_finite(p)).enumerate() {
            let s = [pt.x, pt.y, pt.z];
            let q = rt.apply(&s);
            let qf = f32s(&q);
            let nearest = match warm.then(|| self.links[k]) {
                Some(l) if l != NO_LINK => Some(map.descend(l, &qf, |_| true).0),
                _ => lookup(map, p.search, &qf),
            };
            let Some(j) = nearest.and_then(|j| map.visible(j, &qf, &sensor)) else {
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

/// Gauss-Newton normal equations of one iteration, robustly weighted.
struct Normal {
    rt: Rt,
    /// The sensor's position in MAP under `rt`: back-facing map points are not matched.
    sensor: [f64; 3],
    min_normal_cos: f64,
    gate2: f64,
    scale: f64,
    kernel: crate::params::RobustKernel,
    range_weight_m: Option<f64>,
    h: Matrix6<f64>,
    g: Vector6,
    count: usize,
    r2_sum: f64,
}

impl Normal {
    fn new(
        rt: Rt,
        sensor_in_source: &[f32; 3],
        min_normal_cos: f64,
        gate: f64,
        scale: f64,
        kernel: crate::params::RobustKernel,
        range_weight_m: Option<f64>,
    ) -> Self {
        Normal {
            rt,
            sensor: rt.apply(sensor_in_source).into(),
            min_normal_cos,
            range_weight_m,
            gate2: gate * gate,
            scale,
            kernel,
            h: Matrix6::zeros(),
            g: Vector6::zeros(),
            count: 0,
            r2_sum: 0.0,
        }
    }

    /// The accumulated `J^T W J`, both triangles.
    fn information(&self) -> Matrix6<f64> {
        let mut h = self.h;
        h.fill_upper_triangle_with_lower_triangle();
        h
    }

    /// Drops the accumulated pairs (same pose, gate and kernel).
    fn reset(&mut self) {
        self.h = Matrix6::zeros();
        self.g = Vector6::zeros();
        self.count = 0;
        self.r2_sum = 0.0;
    }

    #[inline]
    fn weight(&self, r: f64) -> f64 {
        if self.scale.is_finite() {
            self.kernel.weight(r, self.scale)
        } else {
            1.0
        }
    }

    /// `1 / (1 + (|s| / d0)^4)`: a structured-light camera's depth noise grows as range^2,
    /// so its variance as range^4 (the source origin is taken as the sensor).
    #[inline]
    fn range_factor(&self, s: &Vector3<f64>) -> f64 {
        match self.range_weight_m {
            Some(d0) => 1.0 / (1.0 + (s.norm_squared() / (d0 * d0)).powi(2)),
            None => 1.0,
        }
    }

    #[inline]
    fn push(&mut self, s: &Vector3<f64>, k: &Vector3<f64>, r: f64, w: f64) {
        let jac = plane_jacobian(s, k);
        // Lower triangle only (`information` fills the upper one): 21 of the 36 products.
        self.h.syger(w, &jac, &jac, 1.0);
        self.g += (w * r) * jac;
    }

    /// One point-to-plane residual `n . (T s - m)` against a map point with a good normal.
    #[inline]
    fn add_plane(
        &mut self,
        map: &MapIndex,
        search: Search,
        s: &[f32; 3],
        normal: Option<[f32; 3]>,
    ) {
        let q = self.rt.apply(s);
        let qf = f32s(&q);
        if let Some(j) = lookup(map, search, &qf).and_then(|j| map.visible(j, &qf, &self.sensor)) {
            if let Some(ns) = normal {
                let m = v3(&map.normals[j]);
                let c = (self.rt.r * v3(&ns)).dot(&m);
                let c = if map.oriented[j] { c } else { c.abs() };
                if c < self.min_normal_cos {
                    return;
                }
            }
            self.add_plane_at(map, s, &q, j);
        }
    }

    /// [`Normal::add_plane`] with the moved point `q = T s` and its (visible) map point `j`
    /// given.
    #[inline]
    fn add_plane_at(&mut self, map: &MapIndex, s: &[f32; 3], q: &Vector3<f64>, j: usize) {
        if !map.normal_ok[j] {
            return;
        }
        let diff = q - v3(&map.points[j]);
        if diff.norm_squared() > self.gate2 {
            return;
        }
        let n = v3(&map.normals[j]);
        let r = n.dot(&diff);
        let sv = v3(s);
        let w = self.weight(r) * self.range_factor(&sv);
        self.push(&sv, &(self.rt.r.transpose() * n), r, w);
        self.count += 1;
        self.r2_sum += r * r;
    }

    /// One point-to-point residual `T s - m`, as three plane residuals along the MAP axes
    /// (same Jacobian rows), weighted by the kernel of its length. Used while the gate is
    /// coarse: it has a wider basin than point-to-plane when the nearest map point lies on a
    /// different surface than the true one.
    #[inline]
    fn add_point(&mut self, map: &MapIndex, search: Search, s: &[f32; 3]) {
        let q = self.rt.apply(s);
        let Some(j) = lookup(map, search, &f32s(&q)) else {
            return;
        };
        let diff = q - v3(&map.points[j]);
        let d2 = diff.norm_squared();
        if d2 > self.gate2 {
            return;
        }
        let w = self.weight(d2.sqrt());
        let sv = v3(s);
        let rt_r = self.rt.r.transpose();
        for a in 0..3 {
            let k = rt_r.column(a).into_owned();
            self.push(&sv, &k, diff[a], w);
        }
        self.count += 1;
        self.r2_sum += d2;
    }
}

/// Largest step (rad, m) after which the next iteration may start each point's
/// correspondence search from its previous map point: 0.1 deg moves a point at 3 m by 5 mm.
const WARM_MAX_ROTATION: f64 = 0.1 * std::f64::consts::PI / 180.0;
const WARM_MAX_TRANSLATION: f64 = 0.005;

/// Lever arm that turns an update's rotation into a distance for the gate schedule, m: the
/// far half of a depth frame's range.
const SETTLE_LEVER_M: f64 = 3.0;

/// Largest rotation of one Gauss-Newton step, rad.
const MAX_STEP_ROTATION: f64 = 0.2;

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

/// Solves `H delta = -g` over the eigen-directions of `H` whose eigenvalue is at least
/// `lmax / condition_max`; the others (a corridor's axis) get no update, so an unconstrained
/// direction stays at the initial guess instead of following noise.
fn solve_normal_equations(h: &Matrix6<f64>, g: &Vector6, condition_max: f64) -> Vector6 {
    let eig = SymmetricEigen::new(*h);
    let lmax = eig.eigenvalues.iter().copied().fold(0.0f64, f64::max);
    let mut d = Vector6::zeros();
    for i in 0..6 {
        let l = eig.eigenvalues[i];
        if l > 0.0 && l * condition_max >= lmax {
            let v = eig.eigenvectors.column(i);
            d -= v * (v.dot(g) / l);
        }
    }
    d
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
