//! Timestamp association of two trajectories.
//!
//! The rule is evo's `matching_time_indices` (nearest-time sync): walk the trajectory with
//! fewer poses (the estimate when both have as many) in time order and pair each stamp with
//! the nearest stamp of the other trajectory, if it lies within `max_diff`; on an exact tie the
//! earlier stamp wins. One difference, so that each pose is used at most once: when two stamps
//! of the sparser trajectory have the same nearest partner, only the closer one keeps it (the
//! earlier on a tie) and the other stays unmatched, where evo would use that pose twice.
//! Matches come out in time order on both sides. Stamps are compared as integer nanoseconds.

use maploc_geom::StampedPose;
use serde::{Deserialize, Serialize};

use crate::error::{EvalError, Which};

/// A ground-truth index and an estimate index whose stamps were associated.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
pub struct Match {
    pub gt: usize,
    pub est: usize,
}

/// Checks that a trajectory is non-empty and strictly increasing in time.
pub fn check_trajectory(poses: &[StampedPose], which: Which) -> Result<(), EvalError> {
    if poses.is_empty() {
        return Err(EvalError::Empty { which });
    }
    match poses.windows(2).position(|w| w[1].t <= w[0].t) {
        Some(i) => Err(EvalError::Unsorted {
            which,
            index: i + 1,
        }),
        None => Ok(()),
    }
}

/// Associates `gt` and `est` by time (see the module docs). Both must be non-empty and
/// strictly increasing; `max_diff_s` must be finite and non-negative. An empty result is
/// [`EvalError::NoMatches`].
pub fn associate(
    gt: &[StampedPose],
    est: &[StampedPose],
    max_diff_s: f64,
) -> Result<Vec<Match>, EvalError> {
    check_trajectory(gt, Which::GroundTruth)?;
    check_trajectory(est, Which::Estimate)?;
    if !(max_diff_s.is_finite() && max_diff_s >= 0.0) {
        return Err(EvalError::InvalidParameter {
            what: "the association tolerance max_diff (s)",
            value: max_diff_s,
        });
    }
    let max_diff = (max_diff_s * 1e9).round() as i64;
    let est_is_short = est.len() <= gt.len();
    let (short, long) = if est_is_short { (est, gt) } else { (gt, est) };

    // (short index, long index, |dt| ns)
    let mut found: Vec<(usize, usize, i64)> = Vec::with_capacity(short.len());
    let mut j = 0usize; // first long index with stamp > the current short stamp
    for (i, s) in short.iter().enumerate() {
        while j < long.len() && long[j].t <= s.t {
            j += 1;
        }
        let after = long.get(j).map(|l| l.t - s.t);
        let before = j.checked_sub(1).map(|k| s.t - long[k].t);
        let best = match (before, after) {
            (Some(b), Some(a)) if a < b => (j, a),
            (Some(b), _) => (j - 1, b),
            (None, Some(a)) => (j, a),
            (None, None) => continue,
        };
        if best.1 > max_diff {
            continue;
        }
        if let Some(last) = found.last_mut() {
            if last.1 == best.0 {
                if best.1 < last.2 {
                    *last = (i, best.0, best.1);
                }
                continue;
            }
        }
        found.push((i, best.0, best.1));
    }
    if found.is_empty() {
        return Err(EvalError::NoMatches {
            max_diff_s,
            gt_start_s: gt[0].t.as_secs_f64(),
            gt_end_s: gt[gt.len() - 1].t.as_secs_f64(),
            est_start_s: est[0].t.as_secs_f64(),
            est_end_s: est[est.len() - 1].t.as_secs_f64(),
        });
    }
    Ok(found
        .into_iter()
        .map(|(s, l, _)| {
            if est_is_short {
                Match { gt: l, est: s }
            } else {
                Match { gt: s, est: l }
            }
        })
        .collect())
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::{MonoTime, Pose};

    fn at_ms(ms: &[i64]) -> Vec<StampedPose> {
        ms.iter()
            .map(|&m| StampedPose {
                t: MonoTime(m * 1_000_000),
                pose: Pose::identity(),
            })
            .collect()
    }

    fn pairs(m: &[Match]) -> Vec<(usize, usize)> {
        m.iter().map(|m| (m.gt, m.est)).collect()
    }

    #[test]
    fn nearest_within_tolerance() {
        let gt = at_ms(&[0, 10, 20, 30, 40, 50]);
        // 3 -> 0 (3 ms), 16 -> 20 (4 ms), 25 is 5 ms from both: tie to the earlier, 20 -> taken
        // by 16 (4 ms) which is closer, so 25 stays unmatched; 47 -> 50; 80 is too far.
        let est = at_ms(&[3, 16, 25, 47, 80]);
        let m = associate(&gt, &est, 0.005).unwrap();
        assert_eq!(pairs(&m), vec![(0, 0), (2, 1), (5, 3)]);
        // Tie to the earlier stamp when it is free.
        let m = associate(&gt, &at_ms(&[25]), 0.005).unwrap();
        assert_eq!(pairs(&m), vec![(2, 0)]);
        // Tolerance is inclusive and exact in nanoseconds.
        let m = associate(&gt, &at_ms(&[3, 16]), 0.004).unwrap();
        assert_eq!(pairs(&m), vec![(0, 0), (2, 1)]);
        let m = associate(&gt, &at_ms(&[3, 16]), 0.0039).unwrap();
        assert_eq!(pairs(&m), vec![(0, 0)]);
    }

    #[test]
    fn walks_the_sparser_trajectory() {
        // Ground truth sparser than the estimate: each gt stamp takes its nearest estimate.
        let gt = at_ms(&[10, 30]);
        let est = at_ms(&[0, 8, 12, 20, 29, 33]);
        let m = associate(&gt, &est, 0.01).unwrap();
        assert_eq!(pairs(&m), vec![(0, 1), (1, 4)]);
    }

    #[test]
    fn shared_nearest_partner_goes_to_the_closer() {
        let gt = at_ms(&[0, 100]);
        let est = at_ms(&[-4, 2]);
        // Both estimate stamps have gt 0 nearest; 2 ms beats 4 ms.
        let m = associate(&gt, &est, 0.01).unwrap();
        assert_eq!(pairs(&m), vec![(0, 1)]);
    }

    proptest::proptest! {
        #[test]
        fn matches_are_one_to_one_ordered_and_within_tolerance(
            gt_ms in proptest::collection::btree_set(0i64..2000, 1..60),
            est_ms in proptest::collection::btree_set(0i64..2000, 1..60),
            tol_ms in 0i64..30,
        ) {
            let gt = at_ms(&gt_ms.into_iter().collect::<Vec<_>>());
            let est = at_ms(&est_ms.into_iter().collect::<Vec<_>>());
            let tol = tol_ms as f64 * 1e-3;
            let Ok(m) = associate(&gt, &est, tol) else {
                // Only allowed when no pair of stamps is within the tolerance.
                let none = gt.iter().all(|g| est.iter().all(|e| (g.t - e.t).abs() > tol_ms * 1_000_000));
                proptest::prop_assert!(none);
                return Ok(());
            };
            for w in m.windows(2) {
                proptest::prop_assert!(w[0].gt < w[1].gt && w[0].est < w[1].est);
            }
            for x in &m {
                proptest::prop_assert!((gt[x.gt].t - est[x.est].t).abs() <= tol_ms * 1_000_000);
            }
        }
    }

    #[test]
    fn errors_name_the_problem() {
        let gt = at_ms(&[0, 10]);
        let err = associate(&gt, &at_ms(&[1000, 1010]), 0.01).unwrap_err();
        assert!(
            err.to_string()
                .contains("ground truth spans 0.000000..0.010000 s"),
            "{err}"
        );
        let err = associate(&gt, &at_ms(&[5, 5]), 0.01).unwrap_err();
        assert_eq!(
            err,
            EvalError::Unsorted {
                which: Which::Estimate,
                index: 1
            }
        );
        assert!(err
            .to_string()
            .contains("estimate trajectory is not in strict time order at pose 1"));
        let err = associate(&[], &gt, 0.01).unwrap_err();
        assert_eq!(err.to_string(), "the ground truth trajectory is empty");
        assert!(matches!(
            associate(&gt, &gt, f64::NAN),
            Err(EvalError::InvalidParameter { .. })
        ));
    }
}
