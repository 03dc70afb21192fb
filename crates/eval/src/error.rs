//! Why an evaluation could not be computed.

/// Which input trajectory an error is about.
#[derive(Debug, Clone, Copy, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Which {
    GroundTruth,
    Estimate,
}

impl std::fmt::Display for Which {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.write_str(match self {
            Which::GroundTruth => "ground truth",
            Which::Estimate => "estimate",
        })
    }
}

#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EvalError {
    #[error("the {which} trajectory is empty")]
    Empty { which: Which },
    #[error(
        "the {which} trajectory is not in strict time order at pose {index} (0-based): \
         stamps must increase"
    )]
    Unsorted { which: Which, index: usize },
    #[error(
        "no estimate stamp lies within {max_diff_s} s of a ground-truth stamp (ground truth \
         spans {gt_start_s:.6}..{gt_end_s:.6} s, estimate {est_start_s:.6}..{est_end_s:.6} s): \
         do both files use the same time zero, or is a larger --max-diff needed?"
    )]
    NoMatches {
        max_diff_s: f64,
        gt_start_s: f64,
        gt_end_s: f64,
        est_start_s: f64,
        est_end_s: f64,
    },
    #[error("there are no matched poses to summarize")]
    NoResiduals,
    #[error("{what} must be a positive finite number, got {value}")]
    InvalidParameter { what: &'static str, value: f64 },
    #[error(
        "alignment needs at least 3 matched positions that are not all on one line; \
         got {matched} (matched pose count)"
    )]
    DegenerateAlignment { matched: usize },
    #[error(
        "RPE with delta {delta} {unit} found no pose pair among {poses} matched poses \
         (the trajectory spans {span} {unit}): use a smaller delta"
    )]
    NoPairs {
        delta: f64,
        unit: &'static str,
        poses: usize,
        span: f64,
    },
}
