//! A robust spread of one iteration's residuals without storing them: a fixed histogram of
//! |r| over the gate, whose median gives sigma = 1.4826 x median |r| (exact for Gaussian
//! residuals; pairs on surfaces the map lacks move it only once they are half of all).

/// Bins over [0, gate): at the default 0.1 m final gate, 0.4 mm each.
const BINS: usize = 256;

#[derive(Clone)]
pub(super) struct ResidualSpread {
    counts: [u32; BINS],
    bin_width: f64,
    total: u32,
}

impl ResidualSpread {
    /// Empty, for residuals up to `gate` (larger ones land in the last bin).
    pub fn new(gate: f64) -> Self {
        ResidualSpread {
            counts: [0; BINS],
            bin_width: if gate.is_finite() && gate > 0.0 {
                gate / BINS as f64
            } else {
                0.0
            },
            total: 0,
        }
    }

    /// Drops every residual, keeping the gate.
    pub fn clear(&mut self) {
        self.counts = [0; BINS];
        self.total = 0;
    }

    #[inline]
    pub fn add(&mut self, abs_residual: f64) {
        if self.bin_width == 0.0 {
            return;
        }
        let k = ((abs_residual / self.bin_width) as usize).min(BINS - 1);
        self.counts[k] += 1;
        self.total += 1;
    }

    /// 1.4826 x the median |r| (linear within its bin); `None` without residuals.
    pub fn sigma(&self) -> Option<f64> {
        if self.total == 0 {
            return None;
        }
        let half = self.total as f64 / 2.0;
        let mut below = 0.0;
        for (k, &c) in self.counts.iter().enumerate() {
            let c = c as f64;
            if below + c >= half {
                let within = if c > 0.0 { (half - below) / c } else { 0.0 };
                return Some(1.4826 * (k as f64 + within) * self.bin_width);
            }
            below += c;
        }
        Some(1.4826 * BINS as f64 * self.bin_width)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn sigma_of_known_residuals() {
        let mut s = ResidualSpread::new(0.1);
        assert_eq!(s.sigma(), None);
        // |r| uniform on [0, 0.02): median 0.01.
        for i in 0..1000 {
            s.add(i as f64 * 0.02 / 1000.0);
        }
        let sigma = s.sigma().unwrap();
        assert!((sigma - 1.4826 * 0.01).abs() < 1.4826 * 0.0005, "{sigma}");
    }

    #[test]
    fn a_minority_of_far_residuals_barely_moves_it() {
        let mut clean = ResidualSpread::new(0.1);
        let mut mixed = ResidualSpread::new(0.1);
        for i in 0..700 {
            let r = (i % 100) as f64 * 1e-4;
            clean.add(r);
            mixed.add(r);
        }
        for _ in 0..300 {
            mixed.add(0.08);
        }
        let (a, b) = (clean.sigma().unwrap(), mixed.sigma().unwrap());
        // Median of the 700 is ~5 mm; with 300 far ones added, the 50 % point of 1000 is
        // the 500th of the near ones: ~7 mm, not the mean's 2.7 cm.
        assert!(a > 0.006 && a < 0.009, "{a}");
        assert!(b < 0.012, "{b}");
    }

    #[test]
    fn an_unbounded_gate_gives_no_spread() {
        let mut s = ResidualSpread::new(f64::INFINITY);
        s.add(0.01);
        assert_eq!(s.sigma(), None);
    }
}
