//! Latency histograms the loops fill without allocating or locking: 10 µs buckets up to
//! 1 s, one relaxed atomic increment per observation. Medians and percentiles for the summary
//! and the benchmarks (measured in the running daemon, never asserted on in tests).

use std::sync::atomic::{AtomicU64, Ordering};

const BUCKET_NS: i64 = 10_000;
const BUCKETS: usize = 100_000;

pub struct Histogram {
    counts: Box<[AtomicU64]>,
    /// Observations beyond the last bucket.
    over: AtomicU64,
}

impl Default for Histogram {
    fn default() -> Self {
        Histogram {
            counts: (0..BUCKETS).map(|_| AtomicU64::new(0)).collect(),
            over: AtomicU64::new(0),
        }
    }
}

impl std::fmt::Debug for Histogram {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(f, "Histogram({} observations)", self.count())
    }
}

impl Histogram {
    pub fn record(&self, ns: i64) {
        let b = (ns.max(0) / BUCKET_NS) as usize;
        match self.counts.get(b) {
            Some(c) => c.fetch_add(1, Ordering::Relaxed),
            None => self.over.fetch_add(1, Ordering::Relaxed),
        };
    }

    pub fn count(&self) -> u64 {
        self.counts
            .iter()
            .map(|c| c.load(Ordering::Relaxed))
            .sum::<u64>()
            + self.over.load(Ordering::Relaxed)
    }

    /// The `q` quantile (0..=1) in seconds, to the bucket's upper edge; `None` when empty or
    /// beyond the range.
    pub fn quantile_s(&self, q: f64) -> Option<f64> {
        let n = self.count();
        if n == 0 {
            return None;
        }
        let rank = ((q.clamp(0.0, 1.0) * n as f64).ceil() as u64).max(1);
        let mut seen = 0;
        for (i, c) in self.counts.iter().enumerate() {
            seen += c.load(Ordering::Relaxed);
            if seen >= rank {
                return Some(((i as i64 + 1) * BUCKET_NS) as f64 * 1e-9);
            }
        }
        None
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn quantiles_by_hand() {
        let h = Histogram::default();
        assert_eq!(h.quantile_s(0.5), None);
        for us in [5, 15, 25, 35, 1_000] {
            h.record(us * 1_000);
        }
        // Upper bucket edges: 10, 20, 30, 40 µs and 1.01 ms.
        assert_eq!(h.quantile_s(0.5), Some(30e-6));
        assert_eq!(h.quantile_s(0.2), Some(10e-6));
        assert!((h.quantile_s(1.0).unwrap() - 1.01e-3).abs() < 1e-12);
        h.record(5_000_000_000);
        assert_eq!(h.count(), 6);
        assert_eq!(h.quantile_s(1.0), None, "beyond the range");
    }
}
