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
    /// with 6 degrees of freedom at `probability`).
    pub fn agrees(&self, needed: usize, probability: f64, noise: &RelativeNoise) -> bool {
        if needed < 2 || self.len < needed {
            return false;
        }
        let Some(gate) = chi2_quantile(6, probability) else {
            return false;
        };
        let run = &self.items[self.len - needed..self.len];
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
                let d = b.offset - a.offset;
                if (d.transpose() * s_inv * d)[(0, 0)] > gate {
                    return false;
                }
            }
        }
        true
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
}
