//! The IMU half: propagates at IMU rate, publishes [`PoseEstimate`]s and decides on the cloud
//! side's corrections. It composes, in the order a sample or a fix meets them:
//! - [`crate::init`]: gravity in MAP and the estimators' first states;
//! - the estimator: [`DelayedEskf`] (the ESKF, correcting a fix at its capture time) or the
//!   thesis' dead reckoning ([`ThesisEstimator`]);
//! - the fix gates: chi-square on the innovation, with the fix covariance scaled by
//!   [`CovarianceMatching`];
//! - [`StateMachine`]: TRACKING / DEGRADED / LOST.

use nalgebra::{Matrix3, Vector3};
use serde::Serialize;

use maploc_geom::{Covariance6, ImuRecord, MonoTime, Pose};

use crate::chi2::chi2_quantile;
use crate::covariance_matching::CovarianceMatching;
use crate::delayed::DelayedEskf;
use crate::error::FusionError;
use crate::eskf::{self, Filter, Model};
use crate::init::{eskf_start, gravity_in_map, thesis_covariance, Init};
use crate::measurement::tilt_floor;
use crate::model_error::ModelErrorMatching;
use crate::params::{LocalizerParams, Mode};
use crate::reanchor::{Refused, RefusedRun, RelativeNoise};
use crate::thesis::ThesisEstimator;
use crate::tracking::StateMachine;
use crate::types::{Correction, FixOutcome, PoseEstimate, RejectReason, TrackingState, Verdict};

/// Counters for the summary.
#[derive(Clone, Debug, Default, PartialEq, Serialize)]
pub struct FixStats {
    pub accepted: u64,
    pub accepted_partial: u64,
    pub reacquired: u64,
    /// Pose resets to a run of refused fixes that agreed (see `reanchor`).
    pub reanchored: u64,
    pub rejected: u64,
    /// Rejections per reason key (see `RejectReason::key`).
    pub rejected_by_reason: std::collections::BTreeMap<&'static str, u64>,
    /// IMU samples skipped because their stamp did not increase.
    pub skipped_samples: u64,
}

enum Estimator {
    Eskf(Box<DelayedEskf>),
    Thesis(Box<ThesisEstimator>),
}

/// The IMU half of the localizer.
pub struct ImuSide {
    params: LocalizerParams,
    gravity_map: Vector3<f64>,
    est: Estimator,
    /// Thesis mode's constant pose covariance.
    thesis_cov: Covariance6,
    matching: CovarianceMatching,
    /// The model-error factor learnt from the innovations.
    model_error: ModelErrorMatching,
    tracking: StateMachine,
    /// The newest sample's stamp: a sample not after it is skipped.
    latest: Option<MonoTime>,
    /// Well-constrained fixes the innovation gate refused in a row.
    refused: RefusedRun,
    stats: FixStats,
}

impl ImuSide {
    pub fn new(params: &LocalizerParams, init: &Init) -> Result<Self, FusionError> {
        params.validate()?;
        let gravity_map = gravity_in_map(params, init)?;
        let est = match params.mode {
            Mode::Eskf => Estimator::Eskf(Box::new(DelayedEskf::new(
                Model::new(&params.eskf, gravity_map),
                eskf_start(params, init, gravity_map),
                params.eskf.history_len,
            ))),
            Mode::Thesis => Estimator::Thesis(Box::new(ThesisEstimator::new(
                &params.thesis,
                &init.origin,
                init.rest,
                gravity_map.norm(),
            )?)),
        };
        Ok(ImuSide {
            params: *params,
            gravity_map,
            est,
            thesis_cov: thesis_covariance(params),
            matching: CovarianceMatching::new(&params.measurement),
            model_error: ModelErrorMatching::new(),
            tracking: StateMachine::new(&params.gate),
            latest: None,
            refused: RefusedRun::default(),
            stats: FixStats::default(),
        })
    }

    pub fn gravity_map(&self) -> Vector3<f64> {
        self.gravity_map
    }

    /// The ESKF's current nominal state (biases, gravity estimate); `None` in thesis mode.
    pub fn nominal(&self) -> Option<eskf::Nominal> {
        match &self.est {
            Estimator::Eskf(e) => Some(e.current().x),
            Estimator::Thesis(_) => None,
        }
    }

    pub fn state(&self) -> TrackingState {
        self.tracking.state()
    }

    pub fn stats(&self) -> &FixStats {
        &self.stats
    }

    pub fn mode(&self) -> Mode {
        self.params.mode
    }

    /// The learnt factor on the model-error rates (see `model_error`).
    pub fn model_error_scale(&self) -> f64 {
        self.model_error.scale()
    }

    /// The learnt fix-covariance scale (1 when `measurement.adaptive` is off).
    pub fn measurement_scale(&self) -> f64 {
        self.matching.scale()
    }

    /// One IMU sample. Uses the recorded orientation (FIX_R_IMU) in thesis mode only; the
    /// ESKF integrates the gyro itself. Allocation-free.
    pub fn on_imu(&mut self, r: &ImuRecord) -> PoseEstimate {
        let t = r.sample.t;
        if self.latest.is_some_and(|l| t <= l) {
            self.stats.skipped_samples += 1;
            return self.current();
        }
        self.latest = Some(t);
        match &mut self.est {
            Estimator::Eskf(e) => e.on_sample(&r.sample),
            Estimator::Thesis(th) => {
                th.on_imu(r);
            }
        }
        let est = &self.est;
        self.tracking.on_sample(t, || match est {
            Estimator::Eskf(e) => Some(sigma_position(e.current())),
            Estimator::Thesis(_) => None,
        });
        self.current()
    }

    /// The latest estimate (at the latest sample or correction time).
    pub fn current(&self) -> PoseEstimate {
        match &self.est {
            Estimator::Eskf(e) => self.estimate(e.current()),
            Estimator::Thesis(th) => self.finish(
                th.time().unwrap_or(MonoTime::ZERO),
                th.pose(),
                th.velocity(),
                self.thesis_cov,
                None,
            ),
        }
    }

    /// The filter state at time `t` from the history (ESKF), without changing anything:
    /// the prediction a frame captured at `t` registers from. Thesis mode has no history and
    /// returns the current estimate.
    pub fn estimate_at(&self, t: MonoTime) -> PoseEstimate {
        match &self.est {
            Estimator::Eskf(e) => match e.state_at(t) {
                Some((f, _)) => self.estimate(&f),
                None => self.estimate(e.current()),
            },
            Estimator::Thesis(_) => self.current(),
        }
    }

    fn estimate(&self, f: &Filter) -> PoseEstimate {
        self.finish(
            f.x.t,
            f.x.pose(),
            f.x.v,
            eskf::pose_covariance(f),
            Some(eskf::velocity_covariance(f)),
        )
    }

    fn finish(
        &self,
        t: MonoTime,
        pose: Pose,
        v: Vector3<f64>,
        covariance: Covariance6,
        velocity_covariance_map: Option<Matrix3<f64>>,
    ) -> PoseEstimate {
        let state = self.tracking.state();
        let mut e = PoseEstimate {
            t,
            t_map_imu: pose,
            velocity_map: v,
            covariance,
            velocity_covariance_map,
            state,
            anchored: self.tracking.last_accept().is_some(),
            quality: 0.0,
        };
        e.quality = match state {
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

    /// Applies a correction from the cloud side: gates it, corrects at its capture time and
    /// re-propagates to now (ESKF), or resets the dead reckoning (thesis mode); then counts
    /// it and moves the state machine.
    pub fn apply_correction(&mut self, c: &Correction) -> FixOutcome {
        let verdict = self.decide(c);
        if !matches!(verdict, Verdict::Rejected(RejectReason::Innovation { .. })) {
            self.refused.clear();
        }
        match verdict {
            Verdict::Rejected(reason) => {
                self.stats.rejected += 1;
                *self
                    .stats
                    .rejected_by_reason
                    .entry(reason.key())
                    .or_insert(0) += 1;
                self.tracking.on_rejection();
            }
            Verdict::Accepted { .. } | Verdict::Reacquired | Verdict::Reanchored => {
                self.tracking.on_accept(c.t_capture, false)
            }
            Verdict::AcceptedPartial { .. } => self.tracking.on_accept(c.t_capture, true),
        }
        FixOutcome {
            verdict,
            state: self.tracking.state(),
        }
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
        if self
            .tracking
            .last_accept()
            .is_some_and(|t| c.t_capture <= t)
        {
            return Verdict::Rejected(RejectReason::Stale);
        }
        let lost = self.tracking.state() == TrackingState::Lost;
        let r_meas = m.covariance * self.matching.scale()
            + tilt_floor(
                &m.t_map_imu,
                &-self.gravity_map.normalize(),
                &self.params.measurement,
                self.model_error.scale(),
            );
        let e = match &mut self.est {
            Estimator::Thesis(th) => {
                th.apply_fix(c.t_capture, &m.t_map_imu);
                self.stats.accepted += 1;
                return Verdict::Accepted { nis: 0.0 };
            }
            Estimator::Eskf(e) => e,
        };
        // The state at capture time and its place in the history, or the current state when
        // delays are not compensated.
        let (mut f, k) = if self.params.eskf.delay_compensation {
            match e.state_at(c.t_capture) {
                Some((f, k)) => (f, Some(k)),
                None => return Verdict::Rejected(RejectReason::Stale),
            }
        } else {
            (*e.current(), None)
        };
        let Some(inn) = eskf::innovation(&f, &m.t_map_imu, &r_meas) else {
            return Verdict::Rejected(RejectReason::RegistrationFailed);
        };
        // A confirmed acquisition resets the pose when LOST. Otherwise an acquired fix is an
        // ordinary one: before the first fix the gate checks it against the origin's stated
        // covariance, and a start far outside it is refused until the refused fixes agree
        // (re-anchoring), so no poor fit near a wrong origin is taken for it.
        let verdict = if c.acquisition && lost {
            eskf::reset_pose(&mut f, &m.t_map_imu, &r_meas, 0.5);
            self.stats.reacquired += 1;
            Verdict::Reacquired
        } else {
            let dof = 6usize.saturating_sub(m.degenerate_dims as usize);
            let gate = chi2_quantile(dof.max(1), self.params.gate.innovation_probability)
                .unwrap_or(f64::INFINITY);
            if dof == 0 {
                return Verdict::Rejected(RejectReason::RegistrationFailed);
            }
            self.model_error.learn(inn.nis, dof, gate);
            e.model_mut()
                .set_model_error_scale(self.model_error.scale());
            if inn.nis > gate {
                let refused = Refused {
                    t: c.t_capture,
                    offset: inn.z,
                    covariance: r_meas,
                };
                if !c.typical_fit {
                    // Not evidence against the prediction: the run is broken.
                    self.refused.clear();
                    return Verdict::Rejected(RejectReason::Innovation { nis: inn.nis, gate });
                }
                if m.degenerate_dims > 0
                    || !run_agrees(&mut self.refused, refused, &self.params, &f)
                {
                    return Verdict::Rejected(RejectReason::Innovation { nis: inn.nis, gate });
                }
                // The prediction's velocity was off by the run's drift: mended with the pose,
                // and as uncertain as two fixes' noise over the run's span makes it.
                let needed = self.params.gate.reanchor_after as usize;
                if let Some(drift) = self.refused.drift(needed) {
                    f.x.v += f.x.q * drift;
                }
                eskf::reset_pose(
                    &mut f,
                    &m.t_map_imu,
                    &r_meas,
                    self.refused.drift_sigma(needed),
                );
                self.stats.reanchored += 1;
                match k {
                    Some(k) => e.replay_from(f, k),
                    None => e.replace_current(f),
                }
                return Verdict::Reanchored;
            }
            if !eskf::correct(e.model(), &mut f, &inn, &r_meas) {
                return Verdict::Rejected(RejectReason::RegistrationFailed);
            }
            self.matching.learn(inn.nis, dof);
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
            Some(k) => e.replay_from(f, k),
            None => e.replace_current(f),
        }
        verdict
    }
}

/// Adds a refused well-constrained fix to the run and says whether the run now agrees enough
/// to re-anchor; `f`: the filter at the fix's capture time (its velocity uncertainty).
fn run_agrees(run: &mut RefusedRun, refused: Refused, p: &LocalizerParams, f: &Filter) -> bool {
    run.push(refused);
    let e = &p.eskf;
    let v = f.p.fixed_view::<3, 3>(eskf::VEL, eskf::VEL).into_owned();
    let noise = RelativeNoise {
        rotation_per_s: e.model_error_rotation.powi(2) + e.gyro_noise_density.powi(2),
        position_per_s: e.model_error_position.powi(2),
        velocity: v.symmetric_eigenvalues().max().max(0.0),
    };
    run.agrees(
        p.gate.reanchor_after as usize,
        p.gate.innovation_probability,
        &noise,
    )
}

/// Position 1-sigma of a filter state (square root of the largest eigenvalue), metres.
fn sigma_position(f: &Filter) -> f64 {
    let c = f.p.fixed_view::<3, 3>(eskf::POS, eskf::POS).into_owned();
    c.symmetric_eigenvalues().max().max(0.0).sqrt()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::init::tests::rest;
    use maploc_geom::ImuSample;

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
        let (mut side, r) = level_at_rest();
        assert_eq!(side.state(), TrackingState::Degraded);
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
            typical_fit: true,
        };
        assert_eq!(
            side.apply_correction(&c).verdict,
            Verdict::Rejected(RejectReason::NotInitialized)
        );
        side.on_imu(&r);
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

    /// A side initialized level at the origin from one rest sample, and that sample.
    fn level_at_rest() -> (ImuSide, ImuRecord) {
        let r = [rest(Vector3::new(0.0, 0.0, 9.8))];
        let init = Init {
            origin: Pose::identity(),
            rest: &r,
            fallback_rest: &[],
        };
        (
            ImuSide::new(&LocalizerParams::default(), &init).unwrap(),
            r[0],
        )
    }

    /// A side tracking at rest at the origin, its first fix accepted, and a correction
    /// builder for a fix at `x` metres along IMU x, 1 cm sigma, at the newest sample.
    fn tracking_at_rest() -> (ImuSide, MonoTime) {
        let (mut side, r) = level_at_rest();
        let r = [r];
        let mut t = MonoTime::ZERO;
        for k in 0..50 {
            t = MonoTime::from_millis_f64(4.0 * k as f64);
            side.on_imu(&ImuRecord {
                sample: ImuSample { t, ..r[0].sample },
                ..r[0]
            });
        }
        let first = side.apply_correction(&fix_at(t, 0.0, true));
        assert!(
            matches!(first.verdict, Verdict::Accepted { .. }),
            "{first:?}"
        );
        (side, t)
    }

    fn fix_at(t: MonoTime, x: f64, typical_fit: bool) -> Correction {
        use crate::types::Measurement;
        use nalgebra::Translation3;
        Correction {
            t_capture: t,
            initial: Pose::identity(),
            registration: None,
            measurement: Some(Measurement {
                t_map_imu: Pose::from_parts(Translation3::new(x, 0.0, 0.0), Default::default()),
                covariance: Covariance6::identity() * 1e-4,
                degenerate_dims: 0,
                weakest_direction: [0.0; 6],
            }),
            rejected: None,
            acquisition: false,
            starts: 1,
            points_raw: 1000,
            points_filtered: 1000,
            typical_fit,
        }
    }

    /// Three fixes 0.5 m off a rest prediction that agree re-anchor there, when they fit the
    /// map like right fits do; a registration settled in a wrong minimum (an atypical fit)
    /// never re-anchors however consistently it repeats.
    #[test]
    fn agreeing_refused_fixes_reanchor_only_when_their_fits_are_typical() {
        for typical in [true, false] {
            let (mut side, start) = tracking_at_rest();
            let mut verdicts = Vec::new();
            for k in 1..=4 {
                let t = MonoTime::from_millis_f64(
                    start.secs_since(MonoTime::ZERO) * 1e3 + 33.0 * k as f64,
                );
                let r = rest(Vector3::new(0.0, 0.0, 9.8));
                side.on_imu(&ImuRecord {
                    sample: ImuSample { t, ..r.sample },
                    ..r
                });
                verdicts.push(side.apply_correction(&fix_at(t, 0.5, typical)).verdict);
            }
            let refused =
                |v: &Verdict| matches!(v, Verdict::Rejected(RejectReason::Innovation { .. }));
            assert!(verdicts[..2].iter().all(refused), "{typical}: {verdicts:?}");
            if typical {
                assert_eq!(verdicts[2], Verdict::Reanchored, "{verdicts:?}");
                let x = side.nominal().unwrap().p.x;
                assert!((x - 0.5).abs() < 1e-6, "re-anchored at the fix: {x}");
            } else {
                assert!(verdicts.iter().all(refused), "{verdicts:?}");
                assert_eq!(side.stats().reanchored, 0);
            }
        }
    }

    /// Fixes that move at 3 m/s while the prediction stays at rest (its velocity that far
    /// off, as after wrong fixes) slide 10 cm per frame against it: they agree once the
    /// slide is allowed for, and the re-anchoring mends the velocity with the pose.
    #[test]
    fn refused_fixes_sliding_at_a_constant_rate_reanchor_and_mend_the_velocity() {
        let (mut side, start) = tracking_at_rest();
        let t_of = |k: usize| {
            MonoTime::from_millis_f64(start.secs_since(MonoTime::ZERO) * 1e3 + 33.0 * k as f64)
        };
        let mut verdicts = Vec::new();
        for k in 1..=3 {
            let t = t_of(k);
            let r = rest(Vector3::new(0.0, 0.0, 9.8));
            side.on_imu(&ImuRecord {
                sample: ImuSample { t, ..r.sample },
                ..r
            });
            let x = 0.5 + 3.0 * 0.033 * k as f64;
            verdicts.push(side.apply_correction(&fix_at(t, x, true)).verdict);
        }
        assert!(
            verdicts[..2]
                .iter()
                .all(|v| matches!(v, Verdict::Rejected(RejectReason::Innovation { .. }))),
            "{verdicts:?}"
        );
        assert_eq!(verdicts[2], Verdict::Reanchored, "{verdicts:?}");
        let v = side.nominal().unwrap().v;
        assert!((v.x - 3.0).abs() < 0.05 && v.yz().norm() < 1e-3, "{v:?}");
    }
}
