//! The IMU half: propagates at IMU rate, publishes [`PoseEstimate`]s, applies corrections at
//! their capture time (ESKF) and runs the TRACKING / DEGRADED / LOST state machine.
//!
//! Transitions (all documented on [`TrackingState`]):
//! - start: DEGRADED (nothing confirmed the origin yet);
//! - accepted fix in all directions -> TRACKING; accepted in some directions -> DEGRADED;
//! - rejected fix -> DEGRADED, or LOST after `gate.lost_after_rejections` in a row;
//! - no accepted fix for `gate.degraded_after_s` -> DEGRADED, `gate.lost_after_s` -> LOST;
//!   position 1-sigma above `gate.lost_sigma_position` -> LOST;
//! - LOST -> TRACKING only through an accepted fix (while LOST the cloud side only produces
//!   multi-start acquisition fixes, which passed the stricter gates; the ESKF resets its pose
//!   to such a fix instead of blending it with a prediction known to be wrong).

use nalgebra::{Matrix6, Vector3};
use serde::Serialize;

use maploc_geom::{Covariance6, ImuRecord, MonoTime, Pose};

use crate::chi2::chi2_quantile;
use crate::error::FusionError;
use crate::eskf::{self, Filter, ImuInput, Model, Nominal};
use crate::history::{Entry, History};
use crate::params::{LocalizerParams, Mode};
use crate::thesis::ThesisEstimator;
use crate::types::{Correction, FixOutcome, PoseEstimate, RejectReason, TrackingState, Verdict};

/// What the localizer starts from.
#[derive(Copy, Clone, Debug)]
pub struct Init<'a> {
    /// t_map_imu at the first IMU sample (origin.txt).
    pub origin: Pose,
    /// The rest recording (imu_calibration.txt), taken at the origin attitude. May be empty:
    /// then gravity must be configured or `fallback_rest` is used.
    pub rest: &'a [ImuRecord],
    /// Used when `rest` is empty: e.g. the first samples of the sequence, rig at rest.
    pub fallback_rest: &'a [ImuRecord],
}

/// Counters for the summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FixStats {
    pub accepted: u64,
    pub accepted_partial: u64,
    pub reacquired: u64,
    pub rejected: u64,
    /// Rejections per reason key (see `RejectReason::key`).
    pub rejected_by_reason: std::collections::BTreeMap<&'static str, u64>,
    /// IMU samples skipped because their stamp did not increase.
    pub skipped_samples: u64,
}

struct EskfEstimator {
    model: Model,
    f: Filter,
    hist: History,
    /// The newest sample as the filter uses it (the next interval's start).
    last_sample: Option<ImuInput>,
    /// The state right after the latest correction (it sits between history entries).
    last_corrected: Option<Filter>,
}

enum Estimator {
    Eskf(Box<EskfEstimator>),
    Thesis(Box<ThesisEstimator>),
}

/// The IMU half of the localizer.
pub struct ImuSide {
    params: LocalizerParams,
    est: Estimator,
    gravity_map: Vector3<f64>,
    state: TrackingState,
    start: Option<MonoTime>,
    latest: Option<MonoTime>,
    consecutive_rejections: u32,
    last_accept: Option<MonoTime>,
    last_fix_t: Option<MonoTime>,
    thesis_cov: Covariance6,
    stats: FixStats,
    /// Learnt scale of the fix covariances (covariance matching), and the running mean of
    /// NIS per degree of freedom it is driven by.
    r_scale: f64,
    nis_mean: f64,
}

/// Gravity in MAP: configured, or `-R_origin * mean(specific force at rest)` scaled to the
/// configured magnitude (MAP is not assumed level).
pub fn gravity_in_map(params: &LocalizerParams, init: &Init) -> Result<Vector3<f64>, FusionError> {
    if let Some(g) = params.eskf.gravity_map {
        let g = Vector3::from(g);
        if !(g.norm() > 1.0 && g.iter().all(|v| v.is_finite())) {
            return Err(FusionError::GravityMap(g));
        }
        return Ok(g);
    }
    let rest = if init.rest.is_empty() {
        init.fallback_rest
    } else {
        init.rest
    };
    if rest.is_empty() {
        return Err(FusionError::NoRestData);
    }
    let ba = params
        .eskf
        .initial_accel_bias
        .map(Vector3::from)
        .unwrap_or_default();
    let f = rest.iter().map(|r| r.sample.accel).sum::<Vector3<f64>>() / rest.len() as f64 - ba;
    if f.norm() < 1.0 {
        return Err(FusionError::RestNotGravity(f.norm()));
    }
    Ok(-(init.origin.rotation * f).normalize() * params.eskf.gravity_magnitude)
}

impl ImuSide {
    pub fn new(params: &LocalizerParams, init: &Init) -> Result<Self, FusionError> {
        params.validate()?;
        let gravity_map = gravity_in_map(params, init)?;
        let est = match params.mode {
            Mode::Eskf => {
                let rest = if init.rest.is_empty() {
                    init.fallback_rest
                } else {
                    init.rest
                };
                let n = rest.len().max(1) as f64;
                let bg = rest.iter().map(|r| r.sample.gyro).sum::<Vector3<f64>>() / n;
                let ba = params
                    .eskf
                    .initial_accel_bias
                    .map(Vector3::from)
                    .unwrap_or_default();
                let rest_force = if rest.is_empty() {
                    init.origin.rotation.inverse() * -gravity_map
                } else {
                    rest.iter().map(|r| r.sample.accel).sum::<Vector3<f64>>() / n - ba
                };
                Estimator::Eskf(Box::new(EskfEstimator {
                    model: Model::new(&params.eskf, gravity_map),
                    f: Filter {
                        x: Nominal {
                            t: MonoTime::ZERO,
                            p: init.origin.translation.vector,
                            v: Vector3::zeros(),
                            q: init.origin.rotation,
                            ba,
                            bg,
                            g: gravity_map,
                        },
                        p: eskf::initial_covariance(
                            &params.eskf,
                            &rest_force,
                            &init.origin.rotation,
                        ),
                    },
                    hist: History::new(params.eskf.history_len),
                    last_sample: None,
                    last_corrected: None,
                }))
            }
            Mode::Thesis => Estimator::Thesis(Box::new(ThesisEstimator::new(
                &params.thesis,
                &init.origin,
                init.rest,
                gravity_map.norm(),
            )?)),
        };
        let mut thesis_cov = Matrix6::zeros();
        for i in 0..3 {
            thesis_cov[(i, i)] = params.eskf.initial_sigma_rotation.powi(2);
            thesis_cov[(i + 3, i + 3)] = params.eskf.initial_sigma_position.powi(2);
        }
        Ok(ImuSide {
            params: *params,
            est,
            gravity_map,
            state: TrackingState::Degraded,
            start: None,
            latest: None,
            consecutive_rejections: 0,
            last_accept: None,
            last_fix_t: None,
            thesis_cov,
            stats: FixStats::default(),
            r_scale: 1.0,
            nis_mean: 1.0,
        })
    }

    pub fn gravity_map(&self) -> Vector3<f64> {
        self.gravity_map
    }

    /// The ESKF's current nominal state (biases, gravity estimate); `None` in thesis mode.
    pub fn nominal(&self) -> Option<eskf::Nominal> {
        match &self.est {
            Estimator::Eskf(e) => Some(e.f.x),
            Estimator::Thesis(_) => None,
        }
    }

    pub fn state(&self) -> TrackingState {
        self.state
    }

    pub fn stats(&self) -> &FixStats {
        &self.stats
    }

    pub fn mode(&self) -> Mode {
        self.params.mode
    }

    /// The learnt fix-covariance scale (1 when `measurement.adaptive` is off).
    pub fn measurement_scale(&self) -> f64 {
        self.r_scale
    }

    /// Covariance matching: the mean NIS per dof of accepted fixes should be 1; nudge the
    /// scale towards it (square root: the NIS responds to the scale only partly, through
    /// the measurement's share of the innovation covariance).
    fn adapt(&mut self, nis: f64, dof: usize) {
        let m = &self.params.measurement;
        if !m.adaptive || dof == 0 {
            return;
        }
        let a = 1.0 / m.adaptive_window.max(1.0);
        self.nis_mean += a * (nis / dof as f64 - self.nis_mean);
        let target = (self.r_scale * self.nis_mean.sqrt()).clamp(m.adaptive_min, m.adaptive_max);
        self.r_scale += a * (target - self.r_scale);
    }

    /// One IMU sample. Uses the recorded orientation (FIX_R_IMU) in thesis mode only; the
    /// ESKF integrates the gyro itself. Allocation-free.
    pub fn on_imu(&mut self, r: &ImuRecord) -> PoseEstimate {
        let t = r.sample.t;
        if self.latest.is_some_and(|l| t <= l) {
            self.stats.skipped_samples += 1;
            return self.current();
        }
        self.start.get_or_insert(t);
        self.latest = Some(t);
        match &mut self.est {
            Estimator::Eskf(e) => {
                let sample = ImuInput {
                    accel: r.sample.accel,
                    gyro: r.sample.gyro,
                };
                let input = match e.last_sample {
                    Some(prev) => {
                        let input = ImuInput::interval(&prev, &sample);
                        e.model.propagate_to(&mut e.f, &input, t);
                        input
                    }
                    None => {
                        e.f.x.t = t;
                        sample
                    }
                };
                e.last_sample = Some(sample);
                e.hist.push(Entry { input, filter: e.f });
            }
            Estimator::Thesis(th) => {
                th.on_imu(r);
            }
        }
        self.update_timers(t);
        self.current()
    }

    fn update_timers(&mut self, t: MonoTime) {
        if self.state == TrackingState::Lost {
            return;
        }
        let since = t.secs_since(self.last_accept.or(self.start).unwrap_or(t));
        let g = &self.params.gate;
        if since > g.lost_after_s {
            self.state = TrackingState::Lost;
        } else if since > g.degraded_after_s && self.state == TrackingState::Tracking {
            self.state = TrackingState::Degraded;
        }
        if let Estimator::Eskf(e) = &self.est {
            let c = e.f.p.fixed_view::<3, 3>(eskf::POS, eskf::POS).into_owned();
            if c.symmetric_eigenvalues().max().max(0.0).sqrt() > g.lost_sigma_position {
                self.state = TrackingState::Lost;
            }
        }
    }

    fn estimate(&self, f: &Filter) -> PoseEstimate {
        self.finish(f.x.t, f.x.pose(), f.x.v, eskf::pose_covariance(f))
    }

    fn finish(
        &self,
        t: MonoTime,
        pose: Pose,
        v: Vector3<f64>,
        covariance: Covariance6,
    ) -> PoseEstimate {
        let mut e = PoseEstimate {
            t,
            t_map_imu: pose,
            velocity_map: v,
            covariance,
            state: self.state,
            quality: 0.0,
        };
        e.quality = match self.state {
            TrackingState::Lost => 0.0,
            s => {
                let q = (0.01 / e.sigma_position().max(1e-9)).min(1.0);
                if s == TrackingState::Degraded {
                    q * 0.5
                } else {
                    q
                }
            }
        };
        e
    }

    /// The latest estimate (at the latest sample or correction time).
    pub fn current(&self) -> PoseEstimate {
        match &self.est {
            Estimator::Eskf(e) => self.estimate(&e.f),
            Estimator::Thesis(th) => self.finish(
                th.time().unwrap_or(MonoTime::ZERO),
                th.pose(),
                th.velocity(),
                self.thesis_cov,
            ),
        }
    }

    /// The filter state at time `t` from the history (ESKF), without changing anything:
    /// the prediction a frame captured at `t` registers from. Thesis mode has no history and
    /// returns the current estimate.
    pub fn estimate_at(&self, t: MonoTime) -> PoseEstimate {
        match &self.est {
            Estimator::Eskf(e) => match base_at(e, t) {
                Some(f) => self.estimate(&f),
                None => self.estimate(&e.f),
            },
            Estimator::Thesis(_) => self.current(),
        }
    }

    /// Applies a correction from the cloud side: gates it, corrects at its capture time and
    /// re-propagates to now (ESKF), or resets the dead reckoning (thesis mode).
    pub fn apply_correction(&mut self, c: &Correction) -> FixOutcome {
        let verdict = self.decide(c);
        match verdict {
            Verdict::Rejected(reason) => self.note_rejection(reason),
            Verdict::Accepted { .. } | Verdict::Reacquired => self.note_accept(c.t_capture, false),
            Verdict::AcceptedPartial { .. } => self.note_accept(c.t_capture, true),
        }
        FixOutcome {
            verdict,
            state: self.state,
        }
    }

    fn note_rejection(&mut self, reason: RejectReason) {
        self.stats.rejected += 1;
        *self
            .stats
            .rejected_by_reason
            .entry(reason.key())
            .or_insert(0) += 1;
        self.consecutive_rejections += 1;
        if self.consecutive_rejections >= self.params.gate.lost_after_rejections {
            self.state = TrackingState::Lost;
        } else if self.state == TrackingState::Tracking {
            self.state = TrackingState::Degraded;
        }
    }

    fn note_accept(&mut self, t: MonoTime, partial: bool) {
        self.consecutive_rejections = 0;
        self.last_accept = Some(t);
        self.last_fix_t = Some(t);
        self.state = if partial {
            TrackingState::Degraded
        } else {
            TrackingState::Tracking
        };
    }

    fn decide(&mut self, c: &Correction) -> Verdict {
        if self.latest.is_none() {
            return Verdict::Rejected(RejectReason::NotInitialized);
        }
        if let Some(r) = c.rejected {
            return Verdict::Rejected(r);
        }
        let Some(m) = c.measurement else {
            return Verdict::Rejected(RejectReason::RegistrationFailed);
        };
        if self.last_fix_t.is_some_and(|t| c.t_capture <= t) {
            return Verdict::Rejected(RejectReason::Stale);
        }
        let lost = self.state == TrackingState::Lost;
        let r_meas = m.covariance * self.r_scale;
        let mut learnt: Option<(f64, usize)> = None;
        let verdict = match &mut self.est {
            Estimator::Thesis(th) => {
                th.apply_fix(c.t_capture, &m.t_map_imu);
                self.stats.accepted += 1;
                Verdict::Accepted { nis: 0.0 }
            }
            Estimator::Eskf(e) => {
                let compensate = self.params.eskf.delay_compensation;
                let (mut f, k) = if compensate {
                    match (
                        base_at(e, c.t_capture),
                        e.hist.index_at_or_before(c.t_capture),
                    ) {
                        (Some(f), Some(k)) => (f, Some(k)),
                        _ => return Verdict::Rejected(RejectReason::Stale),
                    }
                } else {
                    (e.f, None)
                };
                let verdict = if c.acquisition && lost {
                    eskf::reset_pose(&mut f, &m.t_map_imu, &r_meas, 0.5);
                    self.stats.reacquired += 1;
                    Verdict::Reacquired
                } else {
                    let Some(inn) = eskf::innovation(&f, &m.t_map_imu, &r_meas) else {
                        return Verdict::Rejected(RejectReason::RegistrationFailed);
                    };
                    let dof = 6usize.saturating_sub(m.degenerate_dims as usize);
                    let gate = chi2_quantile(dof.max(1), self.params.gate.innovation_probability)
                        .unwrap_or(f64::INFINITY);
                    if dof == 0 {
                        return Verdict::Rejected(RejectReason::RegistrationFailed);
                    }
                    if inn.nis > gate {
                        return Verdict::Rejected(RejectReason::Innovation { nis: inn.nis, gate });
                    }
                    if !eskf::correct(&e.model, &mut f, &inn, &r_meas) {
                        return Verdict::Rejected(RejectReason::RegistrationFailed);
                    }
                    learnt = Some((inn.nis, dof));
                    if m.degenerate_dims > 0 {
                        self.stats.accepted_partial += 1;
                        Verdict::AcceptedPartial {
                            nis: inn.nis,
                            degenerate_dims: m.degenerate_dims,
                        }
                    } else {
                        self.stats.accepted += 1;
                        Verdict::Accepted { nis: inn.nis }
                    }
                };
                match k {
                    Some(k) => repropagate(e, f, k),
                    None => e.f = f,
                }
                verdict
            }
        };
        if let Some((nis, dof)) = learnt {
            self.adapt(nis, dof);
        }
        verdict
    }
}

/// State at `t`: the newest history entry (or the last correction) at or before `t`,
/// propagated to `t` with the measurement of the interval containing `t`.
fn base_at(e: &EskfEstimator, t: MonoTime) -> Option<Filter> {
    let k = e.hist.index_at_or_before(t)?;
    let mut f = e.hist.get(k).filter;
    if let Some(c) = e.last_corrected {
        if c.x.t > f.x.t && c.x.t <= t {
            f = c;
        }
    }
    if f.x.t < t {
        let input = if k + 1 < e.hist.len() {
            e.hist.get(k + 1).input
        } else {
            e.last_sample?
        };
        e.model.propagate_to(&mut f, &input, t);
    }
    Some(f)
}

/// After correcting `f` (at a time within entry k's interval), re-run every later sample.
fn repropagate(e: &mut EskfEstimator, mut f: Filter, k: usize) {
    e.last_corrected = Some(f);
    for j in k + 1..e.hist.len() {
        let entry = e.hist.get_mut(j);
        if entry.filter.x.t <= f.x.t {
            continue;
        }
        e.model.propagate_to(&mut f, &entry.input, entry.filter.x.t);
        entry.filter = f;
    }
    e.f = f;
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::ImuSample;

    fn rest(accel: Vector3<f64>) -> ImuRecord {
        ImuRecord {
            sample: ImuSample {
                t: MonoTime::ZERO,
                accel,
                gyro: Vector3::new(0.001, 0.0, 0.0),
                mag: None,
            },
            orientation: nalgebra::UnitQuaternion::identity(),
        }
    }

    #[test]
    fn gravity_comes_from_the_origin_and_the_rest_recording() {
        let origin = Pose::from_parts(
            Vector3::zeros().into(),
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.3),
        );
        let r = [rest(Vector3::new(0.0, 0.0, 9.7))];
        let init = Init {
            origin,
            rest: &r,
            fallback_rest: &[],
        };
        let g = gravity_in_map(&LocalizerParams::default(), &init).unwrap();
        let want = -(origin.rotation * Vector3::z()) * 9.80665;
        assert!((g - want).norm() < 1e-9, "{g:?}");
        let side = ImuSide::new(&LocalizerParams::default(), &init).unwrap();
        assert_eq!(side.state(), TrackingState::Degraded);
    }

    #[test]
    fn missing_or_implausible_rest_data_is_a_clear_error() {
        let init = Init {
            origin: Pose::identity(),
            rest: &[],
            fallback_rest: &[],
        };
        let e = gravity_in_map(&LocalizerParams::default(), &init)
            .unwrap_err()
            .to_string();
        assert!(
            e.contains("imu_calibration.txt") && e.contains("gravity_map"),
            "{e}"
        );
        let r = [rest(Vector3::new(0.0, 0.0, 0.01))];
        let init = Init { rest: &r, ..init };
        let e = gravity_in_map(&LocalizerParams::default(), &init)
            .unwrap_err()
            .to_string();
        assert!(e.contains("m/s^2"), "{e}");
        let mut p = LocalizerParams::default();
        p.eskf.gravity_map = Some([0.0, 0.0, 0.1]);
        let e = gravity_in_map(&p, &init).unwrap_err().to_string();
        assert!(e.contains("localizer.eskf.gravity_map"), "{e}");
    }

    #[test]
    fn each_interval_integrates_the_mean_of_its_two_samples() {
        // A level rig whose forward acceleration rises at 1 m/s^3, sampled at 250 Hz for 1 s:
        // v = 0.5 m/s. The interval mean integrates a linear acceleration exactly; holding the
        // newer sample would end 2 mm/s fast (half a sample period x 1 m/s^3 x 1 s).
        let g = 9.80665;
        let mut r = [rest(Vector3::new(0.0, 0.0, g))];
        r[0].sample.gyro = Vector3::zeros(); // no gyro bias to learn
        let init = Init {
            origin: Pose::identity(),
            rest: &r,
            fallback_rest: &[],
        };
        let mut side = ImuSide::new(&LocalizerParams::default(), &init).unwrap();
        let mut last = None;
        for k in 0..=250 {
            let t = k as f64 * 0.004;
            let rec = ImuRecord {
                sample: ImuSample {
                    t: MonoTime::from_millis_f64(t * 1e3),
                    accel: Vector3::new(t, 0.0, g),
                    gyro: Vector3::zeros(),
                    mag: None,
                },
                orientation: nalgebra::UnitQuaternion::identity(),
            };
            last = Some(side.on_imu(&rec));
        }
        let v = last.unwrap().velocity_map;
        assert!((v.x - 0.5).abs() < 1e-9, "{v:?}");
        assert!(v.y.abs() < 1e-12 && v.z.abs() < 1e-9, "{v:?}");
    }

    #[test]
    fn rejections_degrade_then_lose_and_a_fix_before_any_sample_is_refused() {
        let r = [rest(Vector3::new(0.0, 0.0, 9.8))];
        let init = Init {
            origin: Pose::identity(),
            rest: &r,
            fallback_rest: &[],
        };
        let mut side = ImuSide::new(&LocalizerParams::default(), &init).unwrap();
        let mut c = Correction {
            t_capture: MonoTime::ZERO,
            initial: Pose::identity(),
            registration: None,
            measurement: None,
            rejected: Some(RejectReason::LowInlierRatio { inlier_ratio: 0.1 }),
            acquisition: false,
            starts: 1,
            points_raw: 0,
            points_filtered: 0,
        };
        assert_eq!(
            side.apply_correction(&c).verdict,
            Verdict::Rejected(RejectReason::NotInitialized)
        );
        side.on_imu(&r[0]);
        // The refused fix counted as the first rejection: LOST at the fifth.
        for i in 0..4 {
            c.t_capture = MonoTime::from_millis_f64(i as f64);
            let out = side.apply_correction(&c);
            let want = if i < 3 {
                TrackingState::Degraded
            } else {
                TrackingState::Lost
            };
            assert_eq!(out.state, want, "after {} rejections", i + 2);
        }
        assert_eq!(side.stats().rejected_by_reason["low_inlier_ratio"], 4);
        assert_eq!(side.stats().rejected, 5);
    }
}
