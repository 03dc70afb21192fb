//! What a right registration looks like here: the inlier ratio and residual of recent
//! tracking fits.
//!
//! A right pose keeps 99 % of a frame's points on a simulated room and 45-90 % on real depth
//! against a map fused from other frames; its residual is a few millimetres on one and 1-2 cm
//! on the other. No absolute bound holds on both, but while tracking the localizer sees what
//! right fits score on this map with this sensor, and an acquisition hypothesis that scores
//! clearly worse than they did is not the right pose (a wrong pose that settles in a
//! structured room keeps a good share of points too: 80-94 % on the simulator).

/// Fits kept (fixed storage: no allocation on the cloud path).
pub const CAPACITY: usize = 64;
/// Fewer fits than this say nothing yet.
pub const MIN_FITS: usize = 10;

/// The bounds a hypothesis must meet, from the history.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct FitBounds {
    pub min_inlier_ratio: f64,
    pub max_inlier_rmse: f64,
}

#[derive(Clone, Debug)]
pub struct FitHistory {
    inlier_ratio: [f64; CAPACITY],
    rmse: [f64; CAPACITY],
    next: usize,
    len: usize,
}

impl Default for FitHistory {
    fn default() -> Self {
        FitHistory {
            inlier_ratio: [0.0; CAPACITY],
            rmse: [0.0; CAPACITY],
            next: 0,
            len: 0,
        }
    }
}

impl FitHistory {
    /// A tracking fit that passed the quality gates.
    pub fn push(&mut self, inlier_ratio: f64, rmse: f64) {
        if !(inlier_ratio.is_finite() && rmse.is_finite()) {
            return;
        }
        self.inlier_ratio[self.next] = inlier_ratio;
        self.rmse[self.next] = rmse;
        self.next = (self.next + 1) % CAPACITY;
        self.len = (self.len + 1).min(CAPACITY);
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    /// The bounds once there are [`MIN_FITS`]: at most twice the outlier share of the worst
    /// tenth of recent right fits (plus 2 points for the frames' own spread), and at most
    /// 1.5 times the residual of their worst tenth.
    pub fn bounds(&self) -> Option<FitBounds> {
        if self.len < MIN_FITS {
            return None;
        }
        let low_ratio = quantile(&self.inlier_ratio[..self.len], 0.1);
        let high_rmse = quantile(&self.rmse[..self.len], 0.9);
        Some(FitBounds {
            min_inlier_ratio: 1.0 - (2.0 * (1.0 - low_ratio) + 0.02).min(1.0),
            max_inlier_rmse: 1.5 * high_rmse,
        })
    }
}

/// The `q` quantile (nearest rank) of up to [`CAPACITY`] values, on a stack copy.
pub(crate) fn quantile(values: &[f64], q: f64) -> f64 {
    let mut v = [0.0; CAPACITY];
    let n = values.len().min(CAPACITY);
    v[..n].copy_from_slice(&values[..n]);
    let v = &mut v[..n];
    v.sort_by(f64::total_cmp);
    v[((n as f64 - 1.0) * q).round() as usize]
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bounds_follow_what_right_fits_scored() {
        let mut h = FitHistory::default();
        assert_eq!(h.bounds(), None);
        // Simulator-like: 99-100 % inliers, 5-7 mm.
        for k in 0..20 {
            h.push(0.99 + 0.0005 * k as f64, 0.005 + 0.0001 * k as f64);
        }
        let b = h.bounds().unwrap();
        // Worst tenth 0.991 -> at most 2 x 0.009 + 0.02 = 3.8 % outliers.
        assert!((b.min_inlier_ratio - 0.962).abs() < 1e-3, "{b:?}");
        assert!((b.max_inlier_rmse - 1.5 * 0.0067).abs() < 1e-4, "{b:?}");
        // Real-depth-like: 70 % inliers, 1.3 cm. The bounds move with the data.
        for _ in 0..CAPACITY {
            h.push(0.7, 0.013);
        }
        let b = h.bounds().unwrap();
        assert!((b.min_inlier_ratio - 0.38).abs() < 1e-9, "{b:?}");
        assert!((b.max_inlier_rmse - 0.0195).abs() < 1e-9, "{b:?}");
        assert_eq!(h.len(), CAPACITY);
    }

    #[test]
    fn non_finite_fits_are_ignored() {
        let mut h = FitHistory::default();
        for _ in 0..MIN_FITS {
            h.push(f64::NAN, 0.01);
        }
        assert!(h.is_empty());
    }
}
