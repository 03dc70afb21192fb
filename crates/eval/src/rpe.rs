//! Relative pose error over a time or a travelled-distance delta, as evo's `evo_rpe` defines it.
//!
//! For a pose pair `(i, j)` of associated poses the error is
//! `E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j)`; the translation error is `|t(E)|` (m) and the
//! rotation error the angle of `R(E)` (deg) — evo's `trans_part` and `angle_deg` relations.
//!
//! Pairs are evo's *consecutive* pairs (`all_pairs` off), chosen on one trajectory — the
//! estimate by default, as evo does unless `--pairs_from_reference`:
//! - distance (`--delta D --delta_unit m`): index 0 starts; walk forward adding the distance
//!   between successive positions, and when the sum reaches `D` (`>=`) that index is the next
//!   one and the sum restarts at 0; pairs are successive selected indices
//!   (`filters.filter_pairs_by_path`). The overshoot is discarded, as in evo.
//! - time: evo has no time unit (its `--delta_unit` takes only f, d, r, m), so maploc defines
//!   the same rule on stamps: the next index is the first whose stamp is at least `delta_s`
//!   after the current one. On a trajectory sampled every `delta_s / N` this selects exactly
//!   evo's `--delta N --delta_unit f` pairs, which is how it is cross-checked.
//!
//! RPE is invariant to a rigid alignment of the estimate (it cancels in `est_i^-1 est_j`), so
//! none is applied.

use maploc_geom::{Pose, StampedPose};
use serde::{Deserialize, Serialize};

use crate::associate::{associate, Match};
use crate::ate::DEFAULT_MAX_DIFF_S;
use crate::error::EvalError;
use crate::stats::Stats;

/// Which trajectory's stamps or path choose the pose pairs.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PairsFrom {
    /// evo's default.
    #[default]
    Estimate,
    /// evo `--pairs_from_reference`.
    Reference,
}

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RpeOptions {
    /// Association tolerance, seconds.
    pub max_diff_s: f64,
    pub pairs_from: PairsFrom,
}

impl Default for RpeOptions {
    fn default() -> Self {
        RpeOptions {
            max_diff_s: DEFAULT_MAX_DIFF_S,
            pairs_from: PairsFrom::Estimate,
        }
    }
}

/// The unit of an RPE delta.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum DeltaUnit {
    Seconds,
    Meters,
}

impl DeltaUnit {
    pub fn symbol(self) -> &'static str {
        match self {
            DeltaUnit::Seconds => "s",
            DeltaUnit::Meters => "m",
        }
    }
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct RpeReport {
    pub delta: f64,
    pub unit: DeltaUnit,
    pub pairs_from: PairsFrom,
    pub matched: usize,
    pub pairs: usize,
    /// `|t(E)|`, metres.
    pub translation_m: Stats,
    /// Angle of `R(E)`, degrees.
    pub rotation_deg: Stats,
}

/// One relative error, for plots: the pair in matched-pose indices and the errors.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct RelativeError {
    pub i: usize,
    pub j: usize,
    pub translation_m: f64,
    pub rotation_deg: f64,
}

/// RPE over a time delta (seconds).
pub fn rpe_time(
    gt: &[StampedPose],
    est: &[StampedPose],
    delta_s: f64,
    opts: &RpeOptions,
) -> Result<RpeReport, EvalError> {
    check_delta("the RPE time delta (s)", delta_s)?;
    let matches = associate(gt, est, opts.max_diff_s)?;
    let stamps: Vec<i64> = matches
        .iter()
        .map(|m| match opts.pairs_from {
            PairsFrom::Estimate => est[m.est].t.nanos(),
            PairsFrom::Reference => gt[m.gt].t.nanos(),
        })
        .collect();
    let pairs = pairs_by_time(&stamps, (delta_s * 1e9).round() as i64);
    let span = (stamps[stamps.len() - 1] - stamps[0]) as f64 * 1e-9;
    report(
        gt,
        est,
        &matches,
        &pairs,
        delta_s,
        DeltaUnit::Seconds,
        span,
        opts,
    )
}

/// RPE over a travelled-distance delta (metres).
pub fn rpe_distance(
    gt: &[StampedPose],
    est: &[StampedPose],
    delta_m: f64,
    opts: &RpeOptions,
) -> Result<RpeReport, EvalError> {
    check_delta("the RPE distance delta (m)", delta_m)?;
    let matches = associate(gt, est, opts.max_diff_s)?;
    let positions: Vec<_> = matches
        .iter()
        .map(|m| match opts.pairs_from {
            PairsFrom::Estimate => est[m.est].pose.translation.vector,
            PairsFrom::Reference => gt[m.gt].pose.translation.vector,
        })
        .collect();
    let pairs = pairs_by_path(&positions, delta_m);
    let span: f64 = positions.windows(2).map(|w| (w[1] - w[0]).norm()).sum();
    report(
        gt,
        est,
        &matches,
        &pairs,
        delta_m,
        DeltaUnit::Meters,
        span,
        opts,
    )
}

fn check_delta(what: &'static str, value: f64) -> Result<(), EvalError> {
    if value.is_finite() && value > 0.0 {
        Ok(())
    } else {
        Err(EvalError::InvalidParameter { what, value })
    }
}

/// Consecutive pairs whose stamps (ns, increasing) are at least `delta_ns` apart (see the
/// module docs).
pub fn pairs_by_time(stamps: &[i64], delta_ns: i64) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    let mut start = 0usize;
    for (i, &t) in stamps.iter().enumerate().skip(1) {
        if t - stamps[start] >= delta_ns {
            pairs.push((start, i));
            start = i;
        }
    }
    pairs
}

/// Consecutive pairs by accumulated path length, exactly evo's `filter_pairs_by_path` with
/// `all_pairs` off (see the module docs).
pub fn pairs_by_path(positions: &[nalgebra::Vector3<f64>], delta_m: f64) -> Vec<(usize, usize)> {
    let mut pairs = Vec::new();
    let mut start = 0usize;
    let mut path = 0.0;
    for i in 1..positions.len() {
        path += (positions[i] - positions[i - 1]).norm();
        if path >= delta_m {
            pairs.push((start, i));
            start = i;
            path = 0.0;
        }
    }
    pairs
}

/// `E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j)`.
pub fn relative_error(gt_i: &Pose, gt_j: &Pose, est_i: &Pose, est_j: &Pose) -> Pose {
    (gt_i.inverse() * gt_j).inverse() * (est_i.inverse() * est_j)
}

/// Relative errors of the given pairs (indices into `matches`).
pub fn relative_errors(
    gt: &[StampedPose],
    est: &[StampedPose],
    matches: &[Match],
    pairs: &[(usize, usize)],
) -> Vec<RelativeError> {
    pairs
        .iter()
        .map(|&(i, j)| {
            let (a, b) = (matches[i], matches[j]);
            let e = relative_error(
                &gt[a.gt].pose,
                &gt[b.gt].pose,
                &est[a.est].pose,
                &est[b.est].pose,
            );
            RelativeError {
                i,
                j,
                translation_m: e.translation.vector.norm(),
                rotation_deg: e.rotation.angle().to_degrees(),
            }
        })
        .collect()
}

#[allow(clippy::too_many_arguments)]
fn report(
    gt: &[StampedPose],
    est: &[StampedPose],
    matches: &[Match],
    pairs: &[(usize, usize)],
    delta: f64,
    unit: DeltaUnit,
    span: f64,
    opts: &RpeOptions,
) -> Result<RpeReport, EvalError> {
    let errors = relative_errors(gt, est, matches, pairs);
    let trans: Vec<f64> = errors.iter().map(|e| e.translation_m).collect();
    let rot: Vec<f64> = errors.iter().map(|e| e.rotation_deg).collect();
    let mut scratch = Vec::with_capacity(errors.len());
    let no_pairs = EvalError::NoPairs {
        delta,
        unit: unit.symbol(),
        poses: matches.len(),
        span,
    };
    let (Some(translation_m), Some(rotation_deg)) = (
        Stats::of(&trans, &mut scratch),
        Stats::of(&rot, &mut scratch),
    ) else {
        return Err(no_pairs);
    };
    Ok(RpeReport {
        delta,
        unit,
        pairs_from: opts.pairs_from,
        matched: matches.len(),
        pairs: pairs.len(),
        translation_m,
        rotation_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::MonoTime;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion, Vector3};

    fn stamped(ms: i64, x: f64, y: f64, yaw_deg: f64) -> StampedPose {
        StampedPose {
            t: MonoTime(ms * 1_000_000),
            pose: Isometry3::from_parts(
                Translation3::new(x, y, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()),
            ),
        }
    }

    #[test]
    fn time_pairs_follow_the_consecutive_rule() {
        // 0.4 s steps with a gap: 0 -> 1.2 (first >= 1 s after 0), 1.2 -> 3.0, 3.0 -> 4.0.
        let ms = [0, 400, 800, 1200, 1600, 3000, 3400, 3800, 4000, 4100];
        let stamps: Vec<i64> = ms.iter().map(|m| m * 1_000_000).collect();
        assert_eq!(
            pairs_by_time(&stamps, 1_000_000_000),
            vec![(0, 3), (3, 5), (5, 8)]
        );
        // Uniform sampling: exactly every N-th index (evo's frame delta N).
        let uniform: Vec<i64> = (0..11).map(|k| k * 20_000_000).collect();
        assert_eq!(pairs_by_time(&uniform, 100_000_000), vec![(0, 5), (5, 10)]);
    }

    #[test]
    fn path_pairs_follow_evo_and_discard_the_overshoot() {
        // Steps of 0.4 m along x: sums 0.4, 0.8, 1.2 -> select 3 (overshoot 0.2 dropped),
        // then 0.4, 0.8, 1.2 -> 6; then 0.4 only: no more pairs.
        let p: Vec<_> = (0..8)
            .map(|k| Vector3::new(0.4 * k as f64, 0.0, 0.0))
            .collect();
        assert_eq!(pairs_by_path(&p, 1.0), vec![(0, 3), (3, 6)]);
        // Standing still adds nothing; reaching the delta exactly counts (>=).
        let q = [
            Vector3::zeros(),
            Vector3::zeros(),
            Vector3::new(0.0, 0.5, 0.0),
            Vector3::new(0.0, 1.0, 0.0),
            Vector3::new(0.0, 1.0, 1.0),
        ];
        assert_eq!(pairs_by_path(&q, 1.0), vec![(0, 3), (3, 4)]);
    }

    #[test]
    fn hand_computed_relative_error() {
        // gt moves 1 m along x; the estimate moves 1 m along x while turning 90 deg, plus a
        // constant offset that must cancel.
        let gt = [stamped(0, 0.0, 0.0, 0.0), stamped(1000, 1.0, 0.0, 0.0)];
        let est = [stamped(0, 5.0, 5.0, 0.0), stamped(1000, 6.0, 5.0, 90.0)];
        let r = rpe_time(&gt, &est, 1.0, &RpeOptions::default()).unwrap();
        assert_eq!(r.pairs, 1);
        assert!(r.translation_m.max.abs() < 1e-12);
        assert!((r.rotation_deg.max - 90.0).abs() < 1e-12);
        // Estimate moves (1, 1) instead of (1, 0), no rotation: E translation (0, 1).
        let est = [stamped(0, 0.0, 0.0, 0.0), stamped(1000, 1.0, 1.0, 0.0)];
        let r = rpe_time(&gt, &est, 1.0, &RpeOptions::default()).unwrap();
        assert!((r.translation_m.rmse - 1.0).abs() < 1e-12);
        assert!(r.rotation_deg.max < 1e-12);
        // Same numbers over distance: the estimate travels sqrt(2) >= 1 m.
        let r = rpe_distance(&gt, &est, 1.0, &RpeOptions::default()).unwrap();
        assert_eq!((r.pairs, r.unit), (1, DeltaUnit::Meters));
        assert!((r.translation_m.rmse - 1.0).abs() < 1e-12);
    }

    #[test]
    fn error_is_expressed_in_the_first_pose_frame() {
        // gt_i yawed 90 deg: gt moves +y in the world (= +x in its own frame); the estimate
        // moves +y by 1.5 m. E = (gt_i^-1 gt_j)^-1 (est_i^-1 est_j) = translation (0.5, 0, 0).
        let gt = [stamped(0, 0.0, 0.0, 90.0), stamped(1000, 0.0, 1.0, 90.0)];
        let est = [stamped(0, 0.0, 0.0, 90.0), stamped(1000, 0.0, 1.5, 90.0)];
        let (a, b) = (gt[0].pose, gt[1].pose);
        let e = relative_error(&a, &b, &est[0].pose, &est[1].pose);
        assert!((e.translation.vector - Vector3::new(0.5, 0.0, 0.0)).norm() < 1e-12);
        let r = rpe_time(&gt, &est, 1.0, &RpeOptions::default()).unwrap();
        assert!((r.translation_m.mean - 0.5).abs() < 1e-12);
    }

    #[test]
    fn pairs_from_reference_uses_the_ground_truth_path() {
        // The estimate stands still, so only the reference path reaches 1 m.
        let gt: Vec<_> = (0..5)
            .map(|k| stamped(k * 100, 0.5 * k as f64, 0.0, 0.0))
            .collect();
        let est: Vec<_> = (0..5).map(|k| stamped(k * 100, 0.0, 0.0, 0.0)).collect();
        let err = rpe_distance(&gt, &est, 1.0, &RpeOptions::default()).unwrap_err();
        assert_eq!(
            err.to_string(),
            "RPE with delta 1 m found no pose pair among 5 matched poses (the trajectory spans \
             0 m): use a smaller delta"
        );
        let opts = RpeOptions {
            pairs_from: PairsFrom::Reference,
            ..Default::default()
        };
        let r = rpe_distance(&gt, &est, 1.0, &opts).unwrap();
        assert_eq!(r.pairs, 2);
        assert!((r.translation_m.mean - 1.0).abs() < 1e-12);
    }

    #[test]
    fn bad_delta_is_refused() {
        let gt = [stamped(0, 0.0, 0.0, 0.0), stamped(1000, 1.0, 0.0, 0.0)];
        for d in [0.0, -1.0, f64::NAN, f64::INFINITY] {
            assert!(matches!(
                rpe_time(&gt, &gt, d, &RpeOptions::default()),
                Err(EvalError::InvalidParameter { .. })
            ));
        }
        let err = rpe_time(&gt, &gt, 5.0, &RpeOptions::default()).unwrap_err();
        assert!(err.to_string().contains("delta 5 s"), "{err}");
    }
}
