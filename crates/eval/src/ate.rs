//! Absolute trajectory error: position and rotation error at associated stamps, in MAP.
//!
//! Definitions (evo `evo_ape`, pose relations `trans_part` and `angle_deg`):
//! - position error `e_i = p_est_i' - p_gt_i` (metres, MAP axes), where `est'` is the estimate
//!   after the optional alignment (none by default: maploc claims MAP-frame poses);
//! - rotation error: the angle of `R_gt_i^T R_est_i'` in degrees.

use maploc_geom::StampedPose;
use nalgebra::Vector3;
use serde::{Deserialize, Serialize};

use crate::align::{umeyama, AlignMode, Alignment};
use crate::associate::{associate, Match};
use crate::error::EvalError;
use crate::stats::Stats;

/// evo's default association tolerance (`--t_max_diff`), seconds.
pub const DEFAULT_MAX_DIFF_S: f64 = 0.01;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AteOptions {
    /// Association tolerance, seconds.
    pub max_diff_s: f64,
    pub align: AlignMode,
}

impl Default for AteOptions {
    fn default() -> Self {
        AteOptions {
            max_diff_s: DEFAULT_MAX_DIFF_S,
            align: AlignMode::None,
        }
    }
}

/// The error at one associated stamp.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct AteResidual {
    /// Ground-truth stamp, seconds on the sequence clock.
    pub t_s: f64,
    pub m: Match,
    pub gt_position: Vector3<f64>,
    /// Estimated position after alignment, MAP.
    pub est_position: Vector3<f64>,
    /// `est - gt`, metres, MAP axes.
    pub error: Vector3<f64>,
    pub rotation_error_deg: f64,
}

/// Per-stamp residuals and the alignment that was applied.
#[derive(Debug, Clone, PartialEq)]
pub struct AteResiduals {
    pub alignment: Option<Alignment>,
    pub residuals: Vec<AteResidual>,
}

/// Summary of the absolute errors.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct AteReport {
    pub gt_poses: usize,
    pub est_poses: usize,
    pub matched: usize,
    pub max_diff_s: f64,
    pub align: AlignMode,
    /// The alignment applied to the estimate (`x_gt = s R x_est + t`), when one was asked for.
    pub alignment: Option<Alignment>,
    /// Norm of the position error, metres.
    pub translation_m: Stats,
    /// Rotation error angle, degrees.
    pub rotation_deg: Stats,
}

/// Associates, aligns if asked, and returns the error at every matched stamp.
pub fn ate_residuals(
    gt: &[StampedPose],
    est: &[StampedPose],
    opts: &AteOptions,
) -> Result<AteResiduals, EvalError> {
    let matches = associate(gt, est, opts.max_diff_s)?;
    residuals_for(gt, est, &matches, opts.align)
}

/// Residuals for already associated poses.
pub fn residuals_for(
    gt: &[StampedPose],
    est: &[StampedPose],
    matches: &[Match],
    align: AlignMode,
) -> Result<AteResiduals, EvalError> {
    let alignment = match align {
        AlignMode::None => None,
        AlignMode::Se3 | AlignMode::Sim3 => {
            let (x, y): (Vec<_>, Vec<_>) = matches
                .iter()
                .map(|m| {
                    (
                        est[m.est].pose.translation.vector,
                        gt[m.gt].pose.translation.vector,
                    )
                })
                .unzip();
            Some(umeyama(&x, &y, align == AlignMode::Sim3)?)
        }
    };
    let residuals = matches
        .iter()
        .map(|&m| {
            let g = &gt[m.gt];
            let e = match &alignment {
                Some(a) => a.apply_pose(&est[m.est].pose),
                None => est[m.est].pose,
            };
            let gt_position = g.pose.translation.vector;
            let est_position = e.translation.vector;
            AteResidual {
                t_s: g.t.as_secs_f64(),
                m,
                gt_position,
                est_position,
                error: est_position - gt_position,
                rotation_error_deg: g.pose.rotation.angle_to(&e.rotation).to_degrees(),
            }
        })
        .collect();
    Ok(AteResiduals {
        alignment,
        residuals,
    })
}

/// ATE of `est` against `gt` (see the module docs).
pub fn ate(
    gt: &[StampedPose],
    est: &[StampedPose],
    opts: &AteOptions,
) -> Result<AteReport, EvalError> {
    let r = ate_residuals(gt, est, opts)?;
    summarize(gt.len(), est.len(), opts, &r)
}

/// The report of already computed residuals; [`EvalError::NoResiduals`] when there are none.
pub fn summarize(
    gt_poses: usize,
    est_poses: usize,
    opts: &AteOptions,
    r: &AteResiduals,
) -> Result<AteReport, EvalError> {
    let mut scratch = Vec::with_capacity(r.residuals.len());
    let trans: Vec<f64> = r.residuals.iter().map(|x| x.error.norm()).collect();
    let rot: Vec<f64> = r.residuals.iter().map(|x| x.rotation_error_deg).collect();
    let (Some(translation_m), Some(rotation_deg)) = (
        Stats::of(&trans, &mut scratch),
        Stats::of(&rot, &mut scratch),
    ) else {
        return Err(EvalError::NoResiduals);
    };
    Ok(AteReport {
        gt_poses,
        est_poses,
        matched: r.residuals.len(),
        max_diff_s: opts.max_diff_s,
        align: opts.align,
        alignment: r.alignment,
        translation_m,
        rotation_deg,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::{MonoTime, Pose};
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn pose(x: f64, y: f64, z: f64, yaw_deg: f64) -> Pose {
        Isometry3::from_parts(
            Translation3::new(x, y, z),
            UnitQuaternion::from_euler_angles(0.0, 0.0, yaw_deg.to_radians()),
        )
    }

    fn traj(poses: &[Pose], dt_ms: i64, t0_ms: i64) -> Vec<StampedPose> {
        poses
            .iter()
            .enumerate()
            .map(|(k, &pose)| StampedPose {
                t: MonoTime((t0_ms + k as i64 * dt_ms) * 1_000_000),
                pose,
            })
            .collect()
    }

    #[test]
    fn hand_computed_case() {
        let gt = traj(
            &[
                pose(0.0, 0.0, 0.0, 0.0),
                pose(1.0, 0.0, 0.0, 0.0),
                pose(2.0, 0.0, 0.0, 0.0),
            ],
            100,
            0,
        );
        // Errors: (0, 3, 4) -> 5, (0, 0, 0) -> 0, (-1, 0, 0) -> 1; yaw errors 10, 0, 30 deg.
        // Stamps 2 ms late: associated within the default 10 ms.
        let est = traj(
            &[
                pose(0.0, 3.0, 4.0, 10.0),
                pose(1.0, 0.0, 0.0, 0.0),
                pose(1.0, 0.0, 0.0, -30.0),
            ],
            100,
            2,
        );
        let r = ate(&gt, &est, &AteOptions::default()).unwrap();
        assert_eq!(r.matched, 3);
        let t = r.translation_m;
        assert_eq!(t.sse, 26.0);
        assert_eq!(t.rmse, (26.0f64 / 3.0).sqrt());
        assert_eq!(t.mean, 2.0);
        assert_eq!(t.median, 1.0);
        assert_eq!(t.max, 5.0);
        assert_eq!(t.min, 0.0);
        assert!((t.std - (14.0f64 / 3.0).sqrt()).abs() < 1e-15);
        let d = r.rotation_deg;
        assert!((d.max - 30.0).abs() < 1e-12);
        assert!((d.mean - 40.0 / 3.0).abs() < 1e-12);
        assert!((d.rmse - (1000.0f64 / 3.0).sqrt()).abs() < 1e-12);
    }

    fn figure_eight(n: usize) -> Vec<Pose> {
        (0..n)
            .map(|k| {
                let a = k as f64 * 0.05;
                Isometry3::from_parts(
                    Translation3::new(2.0 * a.sin(), (2.0 * a).sin(), 1.0 + 0.2 * a.cos()),
                    UnitQuaternion::from_euler_angles(0.1 * a.sin(), 0.05, a),
                )
            })
            .collect()
    }

    #[test]
    fn rigid_offset_without_and_with_alignment() {
        let gt = traj(&figure_eight(200), 20, 0);
        let offset = Isometry3::from_parts(
            Translation3::new(0.3, -0.4, 0.0),
            UnitQuaternion::from_euler_angles(0.0, 0.0, 0.0),
        );
        let est: Vec<StampedPose> = gt
            .iter()
            .map(|s| StampedPose {
                t: s.t,
                pose: offset * s.pose,
            })
            .collect();
        let raw = ate(&gt, &est, &AteOptions::default()).unwrap();
        // A pure 0.5 m translation offset: every position error is exactly 0.5 m.
        assert!((raw.translation_m.rmse - 0.5).abs() < 1e-12);
        assert!((raw.translation_m.min - 0.5).abs() < 1e-12);
        assert!(raw.rotation_deg.max < 1e-6);
        let aligned = ate(
            &gt,
            &est,
            &AteOptions {
                align: AlignMode::Se3,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(aligned.translation_m.max < 1e-9);
        let a = aligned.alignment.unwrap();
        assert!((a.translation - Vector3::new(-0.3, 0.4, 0.0)).norm() < 1e-9);
    }

    #[test]
    fn rotated_offset_is_recovered_by_alignment() {
        let gt = traj(&figure_eight(200), 20, 0);
        let offset = Isometry3::from_parts(
            Translation3::new(1.0, 2.0, -0.5),
            UnitQuaternion::from_euler_angles(0.05, -0.02, 0.6),
        );
        let est: Vec<StampedPose> = gt
            .iter()
            .map(|s| StampedPose {
                t: s.t,
                pose: offset * s.pose,
            })
            .collect();
        let raw = ate(&gt, &est, &AteOptions::default()).unwrap();
        // Without alignment each rotation error is the offset's angle exactly (left offset).
        let angle = offset.rotation.angle().to_degrees();
        assert!((raw.rotation_deg.min - angle).abs() < 1e-9);
        assert!((raw.rotation_deg.max - angle).abs() < 1e-9);
        // Each position error is |offset * p - p| for that pose: check one by hand.
        let p = gt[17].pose.translation.vector;
        let expected = (offset.transform_point(&p.into()).coords - p).norm();
        let res = ate_residuals(&gt, &est, &AteOptions::default()).unwrap();
        assert!((res.residuals[17].error.norm() - expected).abs() < 1e-12);
        for mode in [AlignMode::Se3, AlignMode::Sim3] {
            let r = ate(
                &gt,
                &est,
                &AteOptions {
                    align: mode,
                    ..Default::default()
                },
            )
            .unwrap();
            assert!(r.translation_m.max < 1e-9, "{mode:?}");
            assert!(r.rotation_deg.max < 1e-6, "{mode:?}");
        }
    }

    #[test]
    fn nothing_to_summarize_is_an_error() {
        let empty = AteResiduals {
            alignment: None,
            residuals: Vec::new(),
        };
        let err = summarize(3, 0, &AteOptions::default(), &empty).unwrap_err();
        assert_eq!(err.to_string(), "there are no matched poses to summarize");
    }

    #[test]
    fn scale_needs_sim3() {
        let gt = traj(&figure_eight(100), 20, 0);
        let est: Vec<StampedPose> = gt
            .iter()
            .map(|s| {
                let mut p = s.pose;
                p.translation.vector *= 1.1;
                StampedPose { t: s.t, pose: p }
            })
            .collect();
        let se3 = ate(
            &gt,
            &est,
            &AteOptions {
                align: AlignMode::Se3,
                ..Default::default()
            },
        )
        .unwrap();
        let sim3 = ate(
            &gt,
            &est,
            &AteOptions {
                align: AlignMode::Sim3,
                ..Default::default()
            },
        )
        .unwrap();
        assert!(se3.translation_m.rmse > 0.01);
        assert!(sim3.translation_m.max < 1e-9);
        assert!((sim3.alignment.unwrap().scale - 1.0 / 1.1).abs() < 1e-12);
    }
}
