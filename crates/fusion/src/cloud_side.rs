//! The cloud half: per frame, filter -> CAM to IMU axes -> registration from the predicted
//! pose (or multi-start acquisition) -> quality gates -> a [`Correction`].

use nalgebra::{Isometry3, Translation3, Unit, UnitQuaternion, Vector3};

use maploc_geom::cloud::is_finite;
use maploc_geom::{CloudFrame, PointCloud, Pose};

use crate::error::FusionError;
use crate::fit_history::{FitBounds, FitHistory};
use crate::gate::QualityGate;
use crate::measurement::measurement;
use crate::params::{LocalizerParams, Mode};
use crate::reanchor::RelativeNoise;
use crate::registrar::{Effort, FrameFilter, Registrar, Registration};
use crate::track_gate::{displacement, TrackGate};
use crate::types::{Correction, PoseEstimate, RejectReason, TrackingState};

/// One multi-start offset: yaw about gravity (rad) and a translation normal to it (m).
#[derive(Copy, Clone, Debug, PartialEq)]
struct Start {
    yaw: f64,
    a: f64,
    b: f64,
}

/// An acquisition hypothesis waiting for the next frame: where the frame captured at `t` was
/// found, and the IMU side's prediction then (the next prediction relative to it is the
/// IMU's motion in between, right even while the absolute pose is lost).
#[derive(Copy, Clone, Debug, PartialEq)]
struct Pending {
    t: maploc_geom::MonoTime,
    hypothesis: Pose,
    /// The hypothesis' own fix covariance.
    covariance: maploc_geom::Covariance6,
    predicted: Pose,
}

/// The cloud half of the localizer, generic over the frame filter and registration engine.
pub struct CloudSide<F: FrameFilter, R: Registrar> {
    params: LocalizerParams,
    filter: F,
    registrar: R,
    t_imu_cam: Isometry3<f32>,
    up: Unit<Vector3<f64>>,
    filtered: PointCloud,
    source: PointCloud,
    coarse: PointCloud,
    starts: Vec<Start>,
    /// Next grid start while acquiring (walks the grid over successive frames).
    cursor: usize,
    ranked: Vec<(f64, Registration)>,
    refined: Vec<Registration>,
    pending: Option<Pending>,
    /// The previous frame's best hypothesis while acquiring around a prediction that is not
    /// lost, with that frame's prediction: refined again on the next frame, moved by the
    /// IMU's motion in between, so a right pose found once is not lost to a coarse ranking
    /// that puts an alias above it on the next frame.
    carried: Option<(Pose, Pose)>,
    /// What recent right (tracking) fits scored: the bound an acquired hypothesis must meet.
    fits: FitHistory,
    track_gate: TrackGate,
}

impl<F: FrameFilter, R: Registrar> CloudSide<F, R> {
    /// `gravity_map`: gravity in MAP (from the IMU side); acquisition yaws about it.
    pub fn new(
        params: &LocalizerParams,
        filter: F,
        registrar: R,
        gravity_map: Vector3<f64>,
    ) -> Result<Self, FusionError> {
        let t = params
            .rig
            .t_imu_cam
            .pose()
            .map_err(FusionError::Extrinsic)?;
        let ra = &params.reacquire;
        let mut starts = Vec::new();
        let (ny, nt) = (ra.yaw_steps as i32, ra.translation_steps as i32);
        for iy in -ny..=ny {
            let yaw = iy as f64 * ra.yaw_step;
            // +-180 deg are the same start.
            if yaw.abs() > std::f64::consts::PI + 1e-9 || yaw <= -std::f64::consts::PI + 1e-9 {
                continue;
            }
            for ia in -nt..=nt {
                for ib in -nt..=nt {
                    starts.push(Start {
                        yaw,
                        a: ia as f64 * ra.translation_step,
                        b: ib as f64 * ra.translation_step,
                    });
                }
            }
        }
        // Nearest starts first: ties in the coarse ranking go to the smaller offset.
        starts.sort_by(|x, y| {
            let n = |s: &Start| s.yaw.abs() + s.a.abs() + s.b.abs();
            n(x).total_cmp(&n(y))
        });
        Ok(CloudSide {
            params: *params,
            filter,
            registrar,
            t_imu_cam: t.cast::<f32>(),
            up: Unit::new_normalize(-gravity_map),
            filtered: PointCloud::with_capacity(320 * 240),
            source: PointCloud::with_capacity(320 * 240),
            coarse: PointCloud::with_capacity(ra.coarse_points + 1),
            ranked: Vec::with_capacity(starts.len()),
            refined: Vec::with_capacity(ra.refine_best.max(1)),
            pending: None,
            carried: None,
            fits: FitHistory::default(),
            track_gate: TrackGate::default(),
            cursor: 0,
            starts,
        })
    }

    pub fn registrar_mut(&mut self) -> &mut R {
        &mut self.registrar
    }

    /// Sizes the buffers for frames of `points` pixels, so that a live stream never allocates
    /// (a frame with more points after filtering than any before would otherwise grow them).
    pub fn reserve(&mut self, points: usize) {
        self.filter.reserve(points);
        self.filtered.points.reserve(points);
        self.source.points.reserve(points);
    }

    /// The last filtered frame in IMU axes (for drawing and debugging).
    pub fn source(&self) -> &PointCloud {
        &self.source
    }

    /// Filters and transforms a frame into `self.source` (IMU axes). Returns finite raw points.
    pub fn prepare(&mut self, frame: &CloudFrame) -> usize {
        let raw = frame.cloud.points.iter().filter(|p| is_finite(p)).count();
        self.filter.filter(&frame.cloud, &mut self.filtered);
        self.source.clear();
        let t = self.t_imu_cam;
        self.source.points.extend(
            self.filtered
                .points
                .iter()
                .filter(|p| is_finite(p))
                .map(|p| t * p),
        );
        self.source.set_unorganized();
        // The camera in IMU axes: registration culls map faces turned away from it.
        self.source.viewpoint = t * self.filtered.viewpoint;
        raw
    }

    /// Search instead of track: LOST, the origin not confirmed by a fix yet, or a prediction
    /// too uncertain to start one registration from.
    fn wants_acquisition(&self, predicted: &PoseEstimate) -> bool {
        let ra = &self.params.reacquire;
        self.params.mode == Mode::Eskf
            && ra.enabled
            && (predicted.state == TrackingState::Lost
                || !predicted.anchored
                || !self.prediction_is_informative(predicted))
    }

    /// Tight enough to track from: within the acquisition trigger's sigmas.
    fn prediction_is_informative(&self, predicted: &PoseEstimate) -> bool {
        let ra = &self.params.reacquire;
        predicted.sigma_position() <= ra.trigger_sigma_position
            && predicted.sigma_rotation() <= ra.trigger_sigma_rotation
    }

    fn quality_gate(&self, acquisition: bool) -> QualityGate {
        let g = &self.params.gate;
        match (self.params.mode, acquisition) {
            // The thesis accepted every converged fix; only non-convergence is caught.
            (Mode::Thesis, _) => QualityGate {
                min_correspondences: 3,
                min_inlier_ratio: 0.0,
                max_inlier_rmse: f64::INFINITY,
            },
            (Mode::Eskf, false) => QualityGate::tracking(g),
            (Mode::Eskf, true) => {
                let ra = &self.params.reacquire;
                let (mut ratio, mut rmse) = (ra.min_inlier_ratio, ra.max_inlier_rmse);
                if let Some(b) = self.fits.bounds() {
                    ratio = ratio.max(b.min_inlier_ratio);
                    rmse = rmse.min(b.max_inlier_rmse);
                }
                QualityGate {
                    min_correspondences: g.min_correspondences,
                    min_inlier_ratio: ratio,
                    max_inlier_rmse: rmse,
                }
            }
        }
    }

    /// Capture time of a frame on the IMU clock (stamp + `rig.time_offset`).
    pub fn capture_time(&self, frame: &CloudFrame) -> maploc_geom::MonoTime {
        self.capture_time_of(frame.t)
    }

    /// Capture time on the IMU clock of a frame stamped `stamp`.
    pub fn capture_time_of(&self, stamp: maploc_geom::MonoTime) -> maploc_geom::MonoTime {
        stamp + self.params.rig.time_offset_nanos()
    }

    /// One frame against the map from `predicted` (the estimate at the frame's capture time):
    /// [`Self::prepare`] then [`Self::register`].
    pub fn on_frame(&mut self, frame: &CloudFrame, predicted: &PoseEstimate) -> Correction {
        let raw = self.prepare(frame);
        self.register(self.capture_time(frame), raw, predicted)
    }

    /// Registration of the prepared source and the quality gates.
    pub fn register(
        &mut self,
        t_capture: maploc_geom::MonoTime,
        points_raw: usize,
        predicted: &PoseEstimate,
    ) -> Correction {
        let acquisition = self.wants_acquisition(predicted);
        let mut c = Correction {
            t_capture,
            initial: predicted.t_map_imu,
            registration: None,
            measurement: None,
            rejected: None,
            acquisition,
            starts: 0,
            points_raw,
            points_filtered: self.source.len(),
            typical_fit: false,
        };
        if self.source.len() < self.params.gate.min_points {
            c.rejected = Some(RejectReason::TooFewPoints {
                points: self.source.len(),
            });
            return c;
        }
        if !acquisition {
            self.pending = None;
            self.carried = None;
            self.cursor = 0;
            return self.track(c, predicted);
        }
        // Acquisition. While LOST, a hypothesis resets the pose, so it must be confirmed by
        // the next frame first; otherwise (the origin not confirmed yet, or a prediction too
        // uncertain) the best hypothesis goes to the IMU side's innovation gate like any fix,
        // where refused ones that agree re-anchor (`reanchor`).
        let lost = predicted.state == TrackingState::Lost;
        let carried = self
            .carried
            .take()
            .filter(|_| !lost)
            .map(|(hypothesis, then)| moved_by_imu(&hypothesis, &then, &predicted.t_map_imu));
        if !lost {
            // Searching around a prediction that is not lost: the nearest starts first,
            // every frame (the grid is walked over frames only while LOST).
            self.pending = None;
            self.cursor = 0;
        }
        if let Some(p) = self.pending.take() {
            if let Some(reg) = self.confirm(&p, t_capture, predicted) {
                c.starts = 1;
                c.registration = Some(reg);
                c.measurement = Some(self.measure(&reg));
                // `confirm` checked it against the acquisition gates, which include the
                // fit history.
                c.typical_fit = true;
                return c;
            }
        }
        // Not LOST: the prediction's own 3-sigma bounds the search (the start is checked
        // against the origin's stated covariance, not the whole room).
        let within = (!lost).then(|| {
            (
                3.0 * predicted.sigma_rotation(),
                3.0 * predicted.sigma_position(),
            )
        });
        let Some((best, runner_up)) =
            self.acquire(&predicted.t_map_imu, within, carried, &mut c.starts)
        else {
            c.rejected = Some(RejectReason::RegistrationFailed);
            return c;
        };
        if !lost {
            self.carried = Some((best.transform, predicted.t_map_imu));
        }
        c.registration = Some(best);
        if let Err(r) = self.quality_gate(true).check(&best) {
            c.rejected = Some(r);
            return c;
        }
        c.typical_fit = true;
        if let Some(ru) = runner_up {
            let ratio = (1.0 - best.inlier_ratio).max(1e-3) / (1.0 - ru.inlier_ratio).max(1e-3);
            if ratio > self.params.reacquire.max_ambiguity {
                if !lost {
                    // Nothing clearly better than elsewhere (a corridor along its axis, a
                    // symmetric room): the prediction stands, tracked from as usual.
                    return self.track(c, predicted);
                }
                c.rejected = Some(RejectReason::Ambiguous { ratio });
                return c;
            }
        }
        let m = self.measure(&best);
        // Not LOST, or LOST but where an IMU-only prediction still tight enough to track
        // from says it may be (a camera away for a moment): the IMU corroborates it, no
        // second frame needed. A prediction past the acquisition trigger corroborates
        // nothing: its covariance would take any hypothesis in the room.
        if !lost
            || (self.prediction_is_informative(predicted)
                && within_prediction(&best.transform, &m.covariance, predicted, &self.params))
        {
            c.measurement = Some(m);
            return c;
        }
        self.pending = Some(Pending {
            t: t_capture,
            hypothesis: best.transform,
            covariance: self.measure(&best).covariance,
            predicted: predicted.t_map_imu,
        });
        c.rejected = Some(RejectReason::Unconfirmed);
        c
    }

    /// One registration from the prediction, through the tracking gates.
    fn track(&mut self, mut c: Correction, predicted: &PoseEstimate) -> Correction {
        c.starts += 1;
        c.registration = None;
        // Thesis mode registers as the thesis did: its own engine from its own guess.
        let start_gate = match self.params.mode {
            Mode::Thesis => f64::INFINITY,
            Mode::Eskf => self.track_gate.start_gate(displacement(
                predicted.sigma_position(),
                predicted.sigma_rotation(),
            )),
        };
        let bounds = self.fits.bounds();
        let near = self
            .registrar
            .track(&self.source, &predicted.t_map_imu, start_gate);
        // A fit from the narrowed gate that scores worse than right fits do may be a
        // prediction further off than it should be (a kidnap): the configured schedule's wide
        // basin then decides, as without the narrowing, and the gates judge its result.
        let reg = match near {
            Ok(r) if !start_gate.is_finite() || self.is_typical(&r, bounds) => Ok(r),
            _ => {
                c.starts += 1;
                self.registrar
                    .align(&self.source, &predicted.t_map_imu, Effort::Full)
            }
        };
        let Ok(reg) = reg else {
            c.rejected = Some(RejectReason::RegistrationFailed);
            return c;
        };
        c.registration = Some(reg);
        match self.quality_gate(false).check(&reg) {
            Ok(()) => {
                c.typical_fit = self.is_typical(&reg, bounds);
                if predicted.anchored && predicted.state == TrackingState::Tracking {
                    self.fits.push(reg.inlier_ratio, reg.inlier_rmse);
                    let (t, r) =
                        maploc_geom::pose::pose_distance(&predicted.t_map_imu, &reg.transform);
                    self.track_gate.push(displacement(t, r));
                }
                c.measurement = Some(self.measure(&reg))
            }
            Err(r) => c.rejected = Some(r),
        }
        c
    }

    /// Passes the tracking gates and scores within `bounds`, the fit history's (none: no
    /// history yet to judge by).
    fn is_typical(&self, reg: &Registration, bounds: Option<FitBounds>) -> bool {
        self.quality_gate(false).check(reg).is_ok()
            && bounds.is_none_or(|b| {
                reg.inlier_ratio >= b.min_inlier_ratio && reg.inlier_rmse <= b.max_inlier_rmse
            })
    }

    fn measure(&self, reg: &Registration) -> crate::types::Measurement {
        measurement(reg, &self.params.measurement)
    }

    /// The pending hypothesis moved by the IMU's motion since, registered again: confirmed
    /// when the frame lands where that motion says (chi-square of the fix against the moved
    /// hypothesis, with both fixes' covariances and the motion's own uncertainty over the
    /// interval) and passes the gates.
    fn confirm(
        &mut self,
        p: &Pending,
        t_capture: maploc_geom::MonoTime,
        predicted: &PoseEstimate,
    ) -> Option<Registration> {
        let guess = moved_by_imu(&p.hypothesis, &p.predicted, &predicted.t_map_imu);
        let reg = self
            .registrar
            .align(&self.source, &guess, Effort::Full)
            .ok()?;
        self.quality_gate(true).check(&reg).ok()?;
        let m = self.measure(&reg);
        if m.degenerate_dims > 0 {
            return None;
        }
        let e = &self.params.eskf;
        let velocity = predicted
            .velocity_covariance_map
            .map(|v| v.symmetric_eigenvalues().max().max(0.0))
            .unwrap_or(e.initial_sigma_velocity.powi(2));
        let noise = RelativeNoise {
            rotation_per_s: e.model_error_rotation.powi(2) + e.gyro_noise_density.powi(2),
            position_per_s: e.model_error_position.powi(2),
            velocity,
        };
        let dt = t_capture.secs_since(p.t).abs();
        let s = p.covariance + m.covariance + noise.covariance(dt);
        let z = maploc_geom::pose::right_difference(&guess, &reg.transform);
        let gate = crate::chi2::chi2_quantile(6, self.params.gate.innovation_probability)?;
        let nis = (z.transpose() * s.try_inverse()? * z)[(0, 0)];
        (nis <= gate).then_some(reg)
    }

    /// Multi-start: coarse registrations from a yaw x translation grid around the prediction
    /// (only the starts `within` (yaw rad, translation m) of it, when given) on a subsampled
    /// source, the best few distinct ones refined at full effort, and `carried` (the previous
    /// frame's best moved by the IMU's motion) refined too unless one of them is it; returns the
    /// best refined result (highest inlier ratio, then lowest residual) and the best one that
    /// is a different hypothesis, if any.
    fn acquire(
        &mut self,
        predicted: &Pose,
        within: Option<(f64, f64)>,
        carried: Option<Pose>,
        starts_tried: &mut u32,
    ) -> Option<(Registration, Option<Registration>)> {
        let ra = self.params.reacquire;
        let step = (self.source.len() / ra.coarse_points.max(1)).max(1);
        self.coarse.clear();
        self.coarse
            .points
            .extend(self.source.points.iter().step_by(step).copied());
        self.coarse.set_unorganized();
        // Two axes normal to "up".
        let up = self.up.into_inner();
        let helper = if up.x.abs() < 0.9 {
            Vector3::x()
        } else {
            Vector3::y()
        };
        let e1 = up.cross(&helper).normalize();
        let e2 = up.cross(&e1);
        self.ranked.clear();
        let n = self.starts.len();
        let take = ra.max_starts_per_frame.clamp(1, n.max(1));
        for k in 0..take.min(n) {
            let s = &self.starts[(self.cursor + k) % n];
            if let Some((yaw_max, trans_max)) = within {
                // The nearest start (no offset) is always tried.
                let outside = s.yaw.abs() > yaw_max + 1e-9
                    || s.a.abs() > trans_max + 1e-9
                    || s.b.abs() > trans_max + 1e-9;
                if outside && (s.yaw != 0.0 || s.a != 0.0 || s.b != 0.0) {
                    continue;
                }
            }
            let rot = UnitQuaternion::from_axis_angle(&self.up, s.yaw) * predicted.rotation;
            let pos = predicted.translation.vector + e1 * s.a + e2 * s.b;
            let guess = Pose::from_parts(Translation3::from(pos), rot);
            *starts_tried += 1;
            if let Ok(r) = self.registrar.align(&self.coarse, &guess, Effort::Coarse) {
                if r.converged {
                    self.ranked.push((score(&r), r));
                }
            }
        }
        self.cursor = (self.cursor + take) % n.max(1);
        self.ranked.sort_by(|a, b| b.0.total_cmp(&a.0));
        // Refine the best coarse results that are different hypotheses (starts that settled
        // on the same pose are one), so the runner-up is a real alternative.
        let distinct = self.params.reacquire.distinct_m;
        self.refined.clear();
        let mut chosen = 0;
        for i in 0..self.ranked.len() {
            if chosen == ra.refine_best.max(1) {
                break;
            }
            let guess = self.ranked[i].1.transform;
            if self.ranked[..i]
                .iter()
                .filter(|(s, _)| s.is_finite())
                .any(|(_, r)| !distinct_poses(&r.transform, &guess, distinct))
            {
                // The same hypothesis as one refined already: marked so it is not compared
                // with again.
                self.ranked[i].0 = f64::NAN;
                continue;
            }
            chosen += 1;
            if let Ok(r) = self.registrar.align(&self.source, &guess, Effort::Refine) {
                if r.converged {
                    self.refined.push(r);
                }
            }
        }
        if let Some(guess) = carried.filter(|g| {
            self.refined
                .iter()
                .all(|r| distinct_poses(&r.transform, g, distinct))
        }) {
            *starts_tried += 1;
            if let Ok(r) = self.registrar.align(&self.source, &guess, Effort::Refine) {
                if r.converged {
                    self.refined.push(r);
                }
            }
        }
        let best = *self
            .refined
            .iter()
            .max_by(|a, b| score(a).total_cmp(&score(b)))?;
        let runner_up = self
            .refined
            .iter()
            .filter(|r| distinct_poses(&r.transform, &best.transform, distinct))
            .max_by(|a, b| score(a).total_cmp(&score(b)))
            .copied();
        Some((best, runner_up))
    }
}

/// The fix lies inside the prediction's covariance (chi-square of the difference with both
/// covariances, at the innovation gate's probability).
fn within_prediction(
    fix: &Pose,
    fix_covariance: &maploc_geom::Covariance6,
    predicted: &PoseEstimate,
    params: &LocalizerParams,
) -> bool {
    let z = maploc_geom::pose::right_difference(&predicted.t_map_imu, fix);
    let s = predicted.covariance + fix_covariance;
    let (Some(s_inv), Some(gate)) = (
        s.try_inverse(),
        crate::chi2::chi2_quantile(6, params.gate.innovation_probability),
    ) else {
        return false;
    };
    (z.transpose() * s_inv * z)[(0, 0)] <= gate
}

/// A `hypothesis` found when the IMU side predicted `then`, moved by the IMU's motion since
/// (`then` to `now`): right even while the absolute prediction is off.
fn moved_by_imu(hypothesis: &Pose, then: &Pose, now: &Pose) -> Pose {
    hypothesis * (then.inverse() * now)
}

/// Two hypotheses are different when they are `distinct_m` apart, rotation counted at 1 m.
fn distinct_poses(a: &Pose, b: &Pose, distinct_m: f64) -> bool {
    let (t, r) = maploc_geom::pose::pose_distance(a, b);
    t + r > distinct_m
}

/// Higher is better: inlier ratio, with the inlier RMSE (metres, so a few hundredths at most)
/// as a tie-breaker.
fn score(r: &Registration) -> f64 {
    r.inlier_ratio - r.inlier_rmse
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::pose::pose_distance;
    use maploc_geom::{Covariance6, MonoTime, Point};
    use nalgebra::Matrix6;

    struct PassThrough;
    impl FrameFilter for PassThrough {
        fn filter(&mut self, input: &PointCloud, out: &mut PointCloud) {
            out.clone_from(input);
        }
    }

    /// Two minima: on the first frame every start lands on `right`; afterwards a coarse
    /// pass from anywhere and a refinement from farther than 5 cm land on `alias`, which
    /// fits a little worse (a ghosted map's other layer).
    struct TwoMinima {
        right: Pose,
        alias: Pose,
        first_frame: bool,
    }

    impl Registrar for TwoMinima {
        fn align(
            &mut self,
            _source: &PointCloud,
            initial: &Pose,
            effort: Effort,
        ) -> Result<Registration, FusionError> {
            let near = pose_distance(initial, &self.right).0 < 0.05 && effort != Effort::Coarse;
            let (transform, inlier_ratio) = if self.first_frame || near {
                (self.right, 1.0)
            } else {
                (self.alias, 0.97)
            };
            Ok(Registration {
                transform,
                iterations: 10,
                converged: true,
                fitness: 2.5e-5,
                correspondences: 1000,
                inlier_ratio,
                inlier_rmse: 0.005,
                information: Matrix6::identity() * 1e8,
                covariance: Covariance6::identity() * 1e-8,
            })
        }
    }

    fn frame(t: MonoTime) -> CloudFrame {
        let mut cloud = PointCloud {
            points: (0..500)
                .map(|i| Point::new((i % 25) as f32 * 0.1, (i / 25) as f32 * 0.1, 2.0))
                .collect(),
            ..Default::default()
        };
        cloud.set_unorganized();
        CloudFrame { t, cloud }
    }

    /// A start 30 cm off that the origin's stated covariance does not confirm yet.
    fn unanchored(t: MonoTime, pose: Pose) -> PoseEstimate {
        let mut covariance = Covariance6::identity() * 0.1f64.powi(2);
        for i in 3..6 {
            covariance[(i, i)] = 0.15f64.powi(2);
        }
        PoseEstimate {
            t,
            t_map_imu: pose,
            velocity_map: Vector3::zeros(),
            covariance,
            velocity_covariance_map: None,
            state: TrackingState::Degraded,
            anchored: false,
            quality: 0.0,
        }
    }

    #[test]
    fn a_right_pose_found_while_acquiring_is_refined_again_on_the_next_frame_moved_by_the_imu() {
        let p = LocalizerParams::default();
        let right = Pose::translation(0.3, 0.0, 0.0);
        let registrar = TwoMinima {
            right,
            alias: Pose::translation(0.3, 0.3, 0.0),
            first_frame: true,
        };
        let g = Vector3::new(0.0, 0.0, -9.81);
        let mut side = CloudSide::new(&p, PassThrough, registrar, g).unwrap();
        let (t0, t1) = (MonoTime::from_secs_f64(1.0), MonoTime::from_secs_f64(1.1));
        let first = side.on_frame(&frame(t0), &unanchored(t0, Pose::identity()));
        assert!(first.acquisition);
        assert_eq!(first.registration.unwrap().transform, right);
        // The IMU says the rig moved 10 cm along y and turned 5 deg; the right pose moved so.
        let motion = Pose::from_parts(
            Translation3::new(0.0, 0.1, 0.0),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.087),
        );
        side.registrar.right = right * motion;
        side.registrar.first_frame = false;
        let second = side.on_frame(&frame(t1), &unanchored(t1, motion));
        let got = second.registration.unwrap().transform;
        let (dt, dr) = pose_distance(&got, &(right * motion));
        assert!(dt < 1e-9 && dr < 1e-9, "the second frame took {got:?}");
        // Still acquiring: the second frame's best is carried on in turn.
        assert!(side.carried.is_some());
    }
}
