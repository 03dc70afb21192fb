//! What the two halves of the localizer exchange and publish.
//!
//! Covariances of poses are 6x6 over the right perturbation `T * exp([rot; trans])`: rotation
//! (rad) first, then translation (m) in the child (IMU) axes.

use nalgebra::{Matrix3, Vector3};
use serde::{Deserialize, Serialize};

use maploc_geom::{Covariance6, MonoTime, Pose};

use crate::registrar::Registration;

/// How far the localizer trusts itself. Transitions (see `tracking`):
/// - TRACKING: the last fix was accepted in all six directions, and recently.
/// - DEGRADED: the last accepted fix constrained only some directions, or a fix was rejected,
///   or none was accepted for `gate.degraded_after_s`.
/// - LOST: `gate.lost_after_rejections` consecutive rejections, or no fix for
///   `gate.lost_after_s`, or the position 1-sigma above `gate.lost_sigma_position`. Only an
///   accepted fix leaves LOST (with ESKF re-acquisition on, an acquired one: stricter gates).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Hash, Serialize, Deserialize)]
#[serde(rename_all = "UPPERCASE")]
pub enum TrackingState {
    Tracking,
    Degraded,
    Lost,
}

impl TrackingState {
    pub fn as_str(self) -> &'static str {
        match self {
            TrackingState::Tracking => "TRACKING",
            TrackingState::Degraded => "DEGRADED",
            TrackingState::Lost => "LOST",
        }
    }
}

/// The IMU-rate output: what the daemon publishes and replay writes.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct PoseEstimate {
    pub t: MonoTime,
    pub t_map_imu: Pose,
    /// Velocity of the IMU in MAP, m/s.
    pub velocity_map: Vector3<f64>,
    /// Right-perturbation covariance of `t_map_imu` (rotation, then translation in IMU axes).
    /// Thesis mode has no covariance model and always reports the configured initial one
    /// (`eskf.initial_sigma_*`): a constant placeholder, not a filter output.
    pub covariance: Covariance6,
    /// Covariance of `velocity_map`, MAP axes, (m/s)^2; `None` where the estimator has none
    /// (thesis mode).
    pub velocity_covariance_map: Option<Matrix3<f64>>,
    pub state: TrackingState,
    /// A fix has been accepted since the start: the origin was confirmed. Until then the
    /// cloud side searches around it instead of trusting it.
    pub anchored: bool,
    /// 0 (lost) ..= 1: min(1, 1 cm / position sigma), halved when DEGRADED.
    pub quality: f64,
}

impl PoseEstimate {
    /// Position covariance in MAP axes, m^2.
    pub fn position_covariance_map(&self) -> Matrix3<f64> {
        let r = self.t_map_imu.rotation.to_rotation_matrix().into_inner();
        r * self.covariance.fixed_view::<3, 3>(3, 3) * r.transpose()
    }

    /// 1-sigma of position (square root of the largest eigenvalue), metres.
    pub fn sigma_position(&self) -> f64 {
        let c = self.covariance.fixed_view::<3, 3>(3, 3).into_owned();
        c.symmetric_eigenvalues().max().max(0.0).sqrt()
    }

    /// 1-sigma of rotation (largest eigenvalue), radians.
    pub fn sigma_rotation(&self) -> f64 {
        let c = self.covariance.fixed_view::<3, 3>(0, 0).into_owned();
        c.symmetric_eigenvalues().max().max(0.0).sqrt()
    }
}

/// Why a fix was not used.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(tag = "reason", rename_all = "snake_case")]
pub enum RejectReason {
    /// Too few points left after filtering.
    TooFewPoints {
        points: usize,
    },
    /// The registration engine returned an error or did not converge.
    RegistrationFailed,
    TooFewCorrespondences {
        correspondences: usize,
    },
    LowInlierRatio {
        inlier_ratio: f64,
    },
    HighResidual {
        inlier_rmse: f64,
    },
    /// Innovation inconsistent with the prediction: normalized innovation squared vs gate.
    Innovation {
        nis: f64,
        gate: f64,
    },
    /// The frame is older than the IMU history or than the last applied fix.
    Stale,
    /// The estimate has not seen an IMU sample yet.
    NotInitialized,
    /// Acquisition: the best hypothesis is not clearly better than a different one (ratio of
    /// their outlier fractions, best / runner-up, above `reacquire.max_ambiguity`).
    Ambiguous {
        ratio: f64,
    },
    /// Acquisition: a hypothesis found, waiting for the next frame to confirm it.
    Unconfirmed,
}

impl RejectReason {
    /// A short, stable key for counting.
    pub fn key(&self) -> &'static str {
        match self {
            RejectReason::TooFewPoints { .. } => "too_few_points",
            RejectReason::RegistrationFailed => "registration_failed",
            RejectReason::TooFewCorrespondences { .. } => "too_few_correspondences",
            RejectReason::LowInlierRatio { .. } => "low_inlier_ratio",
            RejectReason::HighResidual { .. } => "high_residual",
            RejectReason::Innovation { .. } => "innovation",
            RejectReason::Stale => "stale",
            RejectReason::NotInitialized => "not_initialized",
            RejectReason::Ambiguous { .. } => "ambiguous",
            RejectReason::Unconfirmed => "unconfirmed",
        }
    }
}

impl std::fmt::Display for RejectReason {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            RejectReason::TooFewPoints { points } => {
                write!(f, "only {points} points after filtering")
            }
            RejectReason::RegistrationFailed => write!(f, "registration failed or diverged"),
            RejectReason::TooFewCorrespondences { correspondences } => {
                write!(f, "only {correspondences} correspondences")
            }
            RejectReason::LowInlierRatio { inlier_ratio } => {
                write!(f, "inlier ratio {inlier_ratio:.2} too low")
            }
            RejectReason::HighResidual { inlier_rmse } => {
                write!(f, "inlier RMSE {:.1} mm too high", inlier_rmse * 1e3)
            }
            RejectReason::Innovation { nis, gate } => {
                write!(f, "innovation NIS {nis:.1} above gate {gate:.1}")
            }
            RejectReason::Stale => write!(f, "fix older than the history"),
            RejectReason::NotInitialized => write!(f, "no IMU sample yet"),
            RejectReason::Ambiguous { ratio } => write!(
                f,
                "acquisition ambiguous: the best hypothesis has {ratio:.2} of the runner-up's outliers"
            ),
            RejectReason::Unconfirmed => {
                write!(f, "acquisition hypothesis waits for the next frame")
            }
        }
    }
}

/// A pose measurement derived from a registration.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Measurement {
    pub t_map_imu: Pose,
    /// Right-perturbation covariance (floor and inflation applied, degenerate directions
    /// given `measurement.degenerate_variance`).
    pub covariance: Covariance6,
    /// Number of degenerate directions (0 = fully constrained).
    pub degenerate_dims: u8,
    /// Unit 6-vector (rotation, translation) of the least constrained direction.
    pub weakest_direction: [f64; 6],
}

/// The cloud side's output for one frame.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Correction {
    /// Capture time on the IMU clock (frame stamp + camera time offset).
    pub t_capture: MonoTime,
    /// The initial guess registration started from.
    pub initial: Pose,
    /// Best registration, when one ran.
    pub registration: Option<Registration>,
    /// The measurement, when the registration passed the quality gates.
    pub measurement: Option<Measurement>,
    /// Why the cloud side already rejected it (quality gates), if it did.
    pub rejected: Option<RejectReason>,
    /// True when this came from multi-start acquisition (stricter gates applied).
    pub acquisition: bool,
    /// Registration starts tried (1 when tracking).
    pub starts: u32,
    /// Points in the frame: finite raw points, after the filter chain.
    pub points_raw: usize,
    pub points_filtered: usize,
    /// The fit scores like the recent right fits on this map (`fit_history`), or there is
    /// no history yet to judge by. Only such fixes are evidence against the prediction: a
    /// registration that settled in a wrong minimum (a kidnap, clutter) scores worse.
    pub typical_fit: bool,
}

/// The IMU side's decision on a correction.
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum Verdict {
    /// Applied in all directions.
    Accepted {
        nis: f64,
    },
    /// Applied only in the constrained directions (degenerate geometry).
    AcceptedPartial {
        nis: f64,
        degenerate_dims: u8,
    },
    /// Re-acquired: the state was reset to the fix.
    Reacquired,
    /// Re-anchored: refused fixes agreed with each other against the prediction, so the pose
    /// was reset to the newest of them (a jump, like a re-acquisition).
    Reanchored,
    Rejected(RejectReason),
}

impl Verdict {
    pub fn is_accepted(&self) -> bool {
        !matches!(self, Verdict::Rejected(_))
    }

    /// The NIS the decision was taken on, when an innovation was gated.
    pub fn nis(&self) -> Option<f64> {
        match *self {
            Verdict::Accepted { nis } | Verdict::AcceptedPartial { nis, .. } => Some(nis),
            Verdict::Rejected(RejectReason::Innovation { nis, .. }) => Some(nis),
            Verdict::Reacquired | Verdict::Reanchored | Verdict::Rejected(_) => None,
        }
    }
}

/// The frame log's spelling: `accepted`, `partial`, `reacquired` or `rejected:<reason key>`.
impl std::fmt::Display for Verdict {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            Verdict::Accepted { .. } => f.write_str("accepted"),
            Verdict::AcceptedPartial { .. } => f.write_str("partial"),
            Verdict::Reacquired => f.write_str("reacquired"),
            Verdict::Reanchored => f.write_str("reanchored"),
            Verdict::Rejected(r) => write!(f, "rejected:{}", r.key()),
        }
    }
}

/// As its [`Display`](std::fmt::Display) string: summary.json's `verdict`.
impl Serialize for Verdict {
    fn serialize<S: serde::Serializer>(&self, s: S) -> Result<S::Ok, S::Error> {
        s.collect_str(self)
    }
}

/// Result of applying a correction.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct FixOutcome {
    pub verdict: Verdict,
    pub state: TrackingState,
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn verdicts_serialize_as_the_frame_log_strings() {
        let json = |v: Verdict| serde_json::to_string(&v).unwrap();
        assert_eq!(json(Verdict::Accepted { nis: 2.0 }), r#""accepted""#);
        let partial = Verdict::AcceptedPartial {
            nis: 1.0,
            degenerate_dims: 1,
        };
        assert_eq!(json(partial), r#""partial""#);
        assert_eq!(json(Verdict::Reacquired), r#""reacquired""#);
        assert_eq!(json(Verdict::Reanchored), r#""reanchored""#);
        let stale = Verdict::Rejected(RejectReason::Stale);
        assert_eq!(json(stale), r#""rejected:stale""#);
        let gated = Verdict::Rejected(RejectReason::Innovation {
            nis: 30.0,
            gate: 22.458,
        });
        assert_eq!(json(gated), r#""rejected:innovation""#);
        assert_eq!(gated.nis(), Some(30.0));
        assert_eq!(stale.nis(), None);
    }
}
