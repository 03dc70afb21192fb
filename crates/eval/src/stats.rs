//! Summary statistics of an error series, with evo's definitions.

use serde::{Deserialize, Serialize};

/// Statistics of a non-empty series of errors, named and defined as evo's `get_all_statistics`:
/// `std` is the population standard deviation (numpy `std`, ddof 0), `median` the mean of the
/// two middle values for an even count, `sse` the sum of squares.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Stats {
    pub count: usize,
    pub rmse: f64,
    pub mean: f64,
    pub median: f64,
    pub std: f64,
    pub min: f64,
    pub max: f64,
    pub sse: f64,
}

impl Stats {
    /// `None` for an empty series. `scratch` is reused for the median sort.
    pub fn of(errors: &[f64], scratch: &mut Vec<f64>) -> Option<Stats> {
        let n = errors.len();
        if n == 0 {
            return None;
        }
        let nf = n as f64;
        let sse: f64 = errors.iter().map(|e| e * e).sum();
        let mean = errors.iter().sum::<f64>() / nf;
        let var = errors.iter().map(|e| (e - mean) * (e - mean)).sum::<f64>() / nf;
        scratch.clear();
        scratch.extend_from_slice(errors);
        scratch.sort_by(f64::total_cmp);
        let median = if n % 2 == 1 {
            scratch[n / 2]
        } else {
            0.5 * (scratch[n / 2 - 1] + scratch[n / 2])
        };
        Some(Stats {
            count: n,
            rmse: (sse / nf).sqrt(),
            mean,
            median,
            std: var.sqrt(),
            min: scratch[0],
            max: scratch[n - 1],
            sse,
        })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn hand_computed_statistics() {
        let mut scratch = Vec::new();
        // 3, 4, 0, 5: sse 50, mean 3, rmse sqrt(12.5), median 3.5, var (0+1+9+4)/4 = 3.5.
        let s = Stats::of(&[3.0, 4.0, 0.0, 5.0], &mut scratch).unwrap();
        assert_eq!(s.count, 4);
        assert_eq!(s.sse, 50.0);
        assert_eq!(s.mean, 3.0);
        assert_eq!(s.rmse, 12.5f64.sqrt());
        assert_eq!(s.median, 3.5);
        assert_eq!(s.std, 3.5f64.sqrt());
        assert_eq!((s.min, s.max), (0.0, 5.0));
        let odd = Stats::of(&[2.0, 9.0, 1.0], &mut scratch).unwrap();
        assert_eq!(odd.median, 2.0);
        assert!(Stats::of(&[], &mut scratch).is_none());
    }
}
