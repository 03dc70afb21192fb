//! The whole evaluation of one estimate (ATE plus RPE over time and distance) and its text
//! table, as `maploc eval` prints them.

use std::fmt;

use maploc_geom::StampedPose;
use serde::{Deserialize, Serialize};

use crate::align::AlignMode;
use crate::ate::{
    ate_residuals, summarize, AteOptions, AteReport, AteResiduals, DEFAULT_MAX_DIFF_S,
};
use crate::error::EvalError;
use crate::rpe::{rpe_distance, rpe_time, PairsFrom, RpeOptions, RpeReport};
use crate::stats::Stats;

#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct EvalOptions {
    pub max_diff_s: f64,
    pub align: AlignMode,
    /// RPE time delta, seconds (`None`: skip).
    pub delta_t_s: Option<f64>,
    /// RPE distance delta, metres (`None`: skip).
    pub delta_d_m: Option<f64>,
    pub pairs_from: PairsFrom,
}

impl Default for EvalOptions {
    fn default() -> Self {
        EvalOptions {
            max_diff_s: DEFAULT_MAX_DIFF_S,
            align: AlignMode::None,
            delta_t_s: Some(1.0),
            delta_d_m: Some(1.0),
            pairs_from: PairsFrom::Estimate,
        }
    }
}

/// An RPE that could not be computed is reported with its reason instead of failing the
/// whole evaluation (a short trajectory has an ATE but may have no 1 m pair).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RpeOutcome {
    Ok(RpeReport),
    Unavailable { reason: String },
}

#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct EvalReport {
    pub ate: AteReport,
    pub rpe_time: Option<RpeOutcome>,
    pub rpe_distance: Option<RpeOutcome>,
}

/// ATE and RPE of `est` against `gt`; also returns the ATE residuals for plotting.
pub fn evaluate(
    gt: &[StampedPose],
    est: &[StampedPose],
    opts: &EvalOptions,
) -> Result<(EvalReport, AteResiduals), EvalError> {
    let ate_opts = AteOptions {
        max_diff_s: opts.max_diff_s,
        align: opts.align,
    };
    let residuals = ate_residuals(gt, est, &ate_opts)?;
    let ate = summarize(gt.len(), est.len(), &ate_opts, &residuals)?;
    let rpe_opts = RpeOptions {
        max_diff_s: opts.max_diff_s,
        pairs_from: opts.pairs_from,
    };
    let outcome = |r: Result<RpeReport, EvalError>| -> Result<RpeOutcome, EvalError> {
        match r {
            Ok(r) => Ok(RpeOutcome::Ok(r)),
            Err(e @ EvalError::NoPairs { .. }) => Ok(RpeOutcome::Unavailable {
                reason: e.to_string(),
            }),
            Err(e) => Err(e),
        }
    };
    let rpe_time = opts
        .delta_t_s
        .map(|d| outcome(rpe_time(gt, est, d, &rpe_opts)))
        .transpose()?;
    let rpe_distance = opts
        .delta_d_m
        .map(|d| outcome(rpe_distance(gt, est, d, &rpe_opts)))
        .transpose()?;
    Ok((
        EvalReport {
            ate,
            rpe_time,
            rpe_distance,
        },
        residuals,
    ))
}

fn row(f: &mut fmt::Formatter<'_>, name: &str, unit: &str, s: &Stats, scale: f64) -> fmt::Result {
    writeln!(
        f,
        "  {name:<24} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10.4} {:>10.4}  {unit}",
        s.rmse * scale,
        s.mean * scale,
        s.median * scale,
        s.std * scale,
        s.min * scale,
        s.max * scale,
    )
}

impl fmt::Display for EvalReport {
    /// A readable table; JSON (serde) is the machine-readable form.
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let a = &self.ate;
        writeln!(
            f,
            "matched {} of {} estimate / {} ground-truth poses (max time diff {} s)",
            a.matched, a.est_poses, a.gt_poses, a.max_diff_s
        )?;
        match (&a.align, &a.alignment) {
            (AlignMode::None, _) | (_, None) => {
                writeln!(f, "alignment: none (errors in the MAP frame)")?
            }
            (mode, Some(al)) => writeln!(
                f,
                "alignment: {} applied to the estimate: rotation {:.4} deg, translation \
                 ({:.4}, {:.4}, {:.4}) m, scale {:.6}",
                if *mode == AlignMode::Sim3 {
                    "Sim(3)"
                } else {
                    "SE(3)"
                },
                al.rotation_deg(),
                al.translation.x,
                al.translation.y,
                al.translation.z,
                al.scale
            )?,
        }
        writeln!(
            f,
            "  {:<24} {:>10} {:>10} {:>10} {:>10} {:>10} {:>10}",
            "", "rmse", "mean", "median", "std", "min", "max"
        )?;
        row(f, "ATE position", "mm", &a.translation_m, 1e3)?;
        row(f, "ATE rotation", "deg", &a.rotation_deg, 1.0)?;
        for r in [&self.rpe_time, &self.rpe_distance].into_iter().flatten() {
            match r {
                RpeOutcome::Ok(r) => {
                    let tag = format!("RPE/{} {}", r.delta, r.unit.symbol());
                    row(
                        f,
                        &format!("{tag} translation"),
                        "mm",
                        &r.translation_m,
                        1e3,
                    )?;
                    row(f, &format!("{tag} rotation"), "deg", &r.rotation_deg, 1.0)?;
                    writeln!(f, "  {:<24} {} pairs", "", r.pairs)?;
                }
                RpeOutcome::Unavailable { reason } => writeln!(f, "  RPE: {reason}")?,
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::MonoTime;
    use nalgebra::{Isometry3, Translation3, UnitQuaternion};

    fn line(n: i64, y: f64) -> Vec<StampedPose> {
        (0..n)
            .map(|k| StampedPose {
                t: MonoTime(k * 100_000_000),
                pose: Isometry3::from_parts(
                    Translation3::new(0.1 * k as f64, y, 0.0),
                    UnitQuaternion::identity(),
                ),
            })
            .collect()
    }

    #[test]
    fn report_combines_ate_and_rpe_and_prints_a_table() {
        let gt = line(31, 0.0);
        let est = line(31, 0.002);
        let (r, res) = evaluate(&gt, &est, &EvalOptions::default()).unwrap();
        assert_eq!(res.residuals.len(), 31);
        assert!((r.ate.translation_m.rmse - 0.002).abs() < 1e-12);
        let Some(RpeOutcome::Ok(t)) = &r.rpe_time else {
            panic!("time RPE: {:?}", r.rpe_time)
        };
        assert_eq!(t.pairs, 3);
        assert!(t.translation_m.max < 1e-12);
        let Some(RpeOutcome::Ok(d)) = &r.rpe_distance else {
            panic!("distance RPE: {:?}", r.rpe_distance)
        };
        assert_eq!(d.unit.symbol(), "m");
        let text = r.to_string();
        assert!(text.contains("alignment: none"), "{text}");
        assert!(text.contains("ATE position"), "{text}");
        assert!(text.contains("2.0000"), "{text}");
        assert!(text.contains("RPE/1 s translation"), "{text}");
        let json = serde_json::to_string(&r).unwrap();
        let back: EvalReport = serde_json::from_str(&json).unwrap();
        assert_eq!(back, r);
    }

    #[test]
    fn short_trajectory_reports_rpe_as_unavailable() {
        let gt = line(5, 0.0);
        let (r, _) = evaluate(&gt, &gt, &EvalOptions::default()).unwrap();
        let Some(RpeOutcome::Unavailable { reason }) = &r.rpe_time else {
            panic!("{:?}", r.rpe_time)
        };
        assert!(reason.contains("delta 1 s"), "{reason}");
        assert!(r
            .to_string()
            .contains("RPE: RPE with delta 1 s found no pose pair"));
    }
}
