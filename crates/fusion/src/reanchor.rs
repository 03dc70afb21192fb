//! Re-anchoring: evidence against the prediction.
//!
//! A fix the innovation gate refuses is either an outlier or a sign that the prediction is
//! off (the IMU's integrated motion and the map disagree: map error, IMU scale or bias drift).
//! One refusal cannot tell which; a run can. Outliers scatter, while fixes that all see the
//! same offset from the prediction — well constrained, agreeing with each other once the
//! prediction's own relative uncertainty between them is allowed for — say the prediction
//! moved away from the map. The localizer then re-anchors to the newest of them (a pose
//! reset, counted like a re-acquisition) instead of refusing them until it is LOST.

use maploc_geom::{Covariance6, MonoTime, Vector6};
use nalgebra::Vector3;

use crate::chi2::chi2_quantile;

/// Longest run kept (fixed storage: no allocation on the IMU path).
pub const MAX_RUN: usize = 8;

/// One refused fix: when, its offset from the prediction (the innovation, right perturbation
/// of the predicted pose: rotation then translation in IMU axes), and the fix's covariance.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Refused {
    pub t: MonoTime,
    pub offset: Vector6,
    pub covariance: Covariance6,
}

/// How much the prediction's own error may change between two fixes `dt` seconds apart:
/// rotation and position variance per second (the model-error rates) and the velocity
/// variance (m^2/s^2), whose error moves the prediction by `sigma_v * dt`.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct RelativeNoise {
    pub rotation_per_s: f64,
    pub position_per_s: f64,
    pub velocity: f64,
}

impl RelativeNoise {
    /// The covariance of that change over `dt` seconds.
    pub fn covariance(&self, dt: f64) -> Covariance6 {
        let mut c = Covariance6::zeros();
        for i in 0..3 {
            c[(i, i)] = self.rotation_per_s * dt;
            c[(i + 3, i + 3)] = self.position_per_s * dt + self.velocity * dt * dt;
        }
        c
    }
}

/// The fixes refused in a row since the last accepted one.
#[derive(Clone, Debug, Default)]
pub struct RefusedRun {
    items: [Option<Refused>; MAX_RUN],
    len: usize,
}

impl RefusedRun {
    pub fn clear(&mut self) {
        self.len = 0;
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// Adds a refusal; the oldest is dropped when the run is full.
    pub fn push(&mut self, r: Refused) {
        if self.len == MAX_RUN {
            self.items.rotate_left(1);
            self.len -= 1;
        }
        self.items[self.len] = Some(r);
        self.len += 1;
    }

    /// True when the newest `needed` refusals all agree: every pair's offsets differ by no
    /// more than their covariances plus `noise` over the time between them allow (chi-square
    /// with 6 degrees of freedom at `probability`), once a run of three or more is rid of
    /// its [`drift`](Self::drift): a prediction whose velocity is off (wrong fixes taken
    /// before, a bias) slides along the fixes at a constant rate, and fixes that agree with
    /// each other up to that slide are as much evidence against it as fixes that see one
    /// offset.
    pub fn agrees(&self, needed: usize, probability: f64, noise: &RelativeNoise) -> bool {
        if needed < 2 || self.len < needed {
            return false;
        }
        let Some(gate) = chi2_quantile(6, probability) else {
            return false;
        };
        let drift = self.drift(needed).unwrap_or_else(Vector3::zeros);
        let run = &self.items[self.len - needed..self.len];
        let Some(Some(newest)) = run.last() else {
            return false;
        };
        let detrended = |r: &Refused| {
            let mut o = r.offset;
            let back = r.t.secs_since(newest.t);
            for a in 0..3 {
                o[3 + a] -= drift[a] * back;
            }
            o
        };
        for (i, a) in run.iter().enumerate() {
            for b in &run[i + 1..] {
                let (Some(a), Some(b)) = (a, b) else {
                    return false;
                };
                let dt = b.t.secs_since(a.t).abs();
                let s = a.covariance + b.covariance + noise.covariance(dt);
                let Some(s_inv) = s.try_inverse() else {
                    return false;
                };
                let d = detrended(b) - detrended(a);
                if (d.transpose() * s_inv * d)[(0, 0)] > gate {
                    return false;
                }
            }
        }
        true
    }

    /// About the 1-sigma (m/s) of [`drift`](Self::drift) over the newest `needed`: the first
    /// and last fixes' translation noise over their time apart (0 without a span).
    pub fn drift_sigma(&self, needed: usize) -> f64 {
        if needed < 2 || self.len < needed {
            return 0.0;
        }
        let (Some(a), Some(b)) = (&self.items[self.len - needed], &self.items[self.len - 1]) else {
            return 0.0;
        };
        let span = b.t.secs_since(a.t);
        if span <= 0.0 {
            return 0.0;
        }
        let var = |r: &Refused| {
            r.covariance
                .fixed_view::<3, 3>(3, 3)
                .into_owned()
                .symmetric_eigenvalues()
                .max()
                .max(0.0)
        };
        (var(a) + var(b)).sqrt() / span
    }

    /// The rate (m/s, IMU axes) at which the newest `needed` offsets' translation changes:
    /// the least-squares slope over time, `None` for fewer than three (two always fit a
    /// line) or a run without time between its fixes. The prediction's velocity is off by
    /// minus this.
    pub fn drift(&self, needed: usize) -> Option<Vector3<f64>> {
        if needed < 3 || self.len < needed {
            return None;
        }
        let items = &self.items[self.len - needed..self.len];
        let t0 = items[0].as_ref()?.t;
        let (mut st, mut so) = (0.0, Vector3::zeros());
        for r in items.iter().flatten() {
            st += r.t.secs_since(t0);
            so += r.offset.fixed_rows::<3>(3).into_owned();
        }
        let n = needed as f64;
        let (tm, om) = (st / n, so / n);
        let (mut stt, mut sto) = (0.0, Vector3::zeros());
        for r in items.iter().flatten() {
            let dt = r.t.secs_since(t0) - tm;
            stt += dt * dt;
            sto += (r.offset.fixed_rows::<3>(3).into_owned() - om) * dt;
        }
        (stt > 1e-12).then(|| sto / stt)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    const NOISE: RelativeNoise = RelativeNoise {
        rotation_per_s: 0.0,
        position_per_s: 1e-4,
        velocity: 0.0,
    };

    fn refused(t_s: f64, x: f64) -> Refused {
        Refused {
            t: MonoTime::from_millis_f64(t_s * 1e3),
            offset: Vector6::new(0.0, 0.0, 0.0, x, 0.0, 0.0),
            covariance: Covariance6::identity() * 1e-4,
        }
    }

    #[test]
    fn fixes_that_see_the_same_offset_agree_and_scattered_ones_do_not() {
        // 5 cm offset seen three times, 1 cm fix sigma: pairwise chi-square of 0.
        let mut run = RefusedRun::default();
        for k in 0..3 {
            run.push(refused(k as f64 * 0.033, 0.05));
        }
        assert!(run.agrees(3, 0.999, &NOISE));
        // One fix 20 cm further: (0.2)^2 / (2e-4 + 1e-4 * dt) = 200 > 22.5.
        run.push(refused(0.1, 0.25));
        assert!(!run.agrees(3, 0.999, &NOISE));
        assert!(!run.agrees(2, 0.999, &NOISE));
    }

    #[test]
    fn a_run_shorter_than_needed_never_agrees_and_clear_empties_it() {
        let mut run = RefusedRun::default();
        run.push(refused(0.0, 0.05));
        run.push(refused(0.1, 0.05));
        assert!(!run.agrees(3, 0.999, &NOISE));
        assert!(run.agrees(2, 0.999, &NOISE));
        run.clear();
        assert!(run.is_empty());
        assert!(!run.agrees(2, 0.999, &NOISE));
    }

    #[test]
    fn the_prediction_may_drift_between_fixes_far_apart() {
        // Offsets 3 cm apart, 1 cm sigmas: refused 33 ms apart (chi2 = 9e-4 / 2e-4 = 4.5 with
        // the drift negligible) they agree; with a 1 m/s velocity sigma and 1 s apart the
        // velocity term alone allows 1 m.
        let mut run = RefusedRun::default();
        run.push(refused(0.0, 0.0));
        run.push(refused(1.0, 0.5));
        assert!(!run.agrees(2, 0.999, &NOISE));
        let loose = RelativeNoise {
            velocity: 1.0,
            ..NOISE
        };
        assert!(run.agrees(2, 0.999, &loose));
    }

    #[test]
    fn the_run_keeps_the_newest_when_full() {
        let mut run = RefusedRun::default();
        for k in 0..MAX_RUN + 3 {
            run.push(refused(k as f64, if k < 4 { 1.0 } else { 0.0 }));
        }
        assert_eq!(run.len(), MAX_RUN);
        assert!(run.agrees(MAX_RUN - 1, 0.999, &NOISE));
    }

    /// A prediction 3 m/s off slides along exact fixes by 10 cm a frame: seen as one
    /// offset they disagree (chi-square 50 and 200 between 1 cm fixes), rid of the slide
    /// they agree, and the drift is the slide's rate.
    #[test]
    fn a_constant_slide_is_the_drift_and_agrees() {
        let mut run = RefusedRun::default();
        for k in 0..3 {
            let t = k as f64 * 0.033;
            run.push(refused(t, 0.5 + 3.0 * t));
        }
        assert!(run.agrees(3, 0.999, &NOISE));
        let d = run.drift(3).unwrap();
        assert!((d.x - 3.0).abs() < 1e-9 && d.yz().norm() < 1e-12, "{d:?}");
        // 1 cm fixes 66 ms apart: sqrt(2) cm / 0.066 s.
        assert!((run.drift_sigma(3) - 0.01 * 2f64.sqrt() / 0.066).abs() < 1e-6);
        // Two always fit a line: no drift, the plain offsets are compared.
        assert_eq!(run.drift(2), None);
        assert!(!run.agrees(2, 0.999, &NOISE));
        // A jump that is not a slide still disagrees (the test above).
        run.push(refused(0.1, 0.0));
        assert!(!run.agrees(3, 0.999, &NOISE));
    }
}
