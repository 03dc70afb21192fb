//! How much model error to expect, learnt from the innovations.
//!
//! The pose random walks `eskf.model_error_*` stand for what the filter's noise model lacks:
//! the map's error (made on another visit: offset, warped) and the IMU's scale, misalignment
//! and bias drift. How much of it a rig has is a property of the rig and the map, not a
//! constant: a clean simulated map has none, real depth against a fused map about a
//! centimetre and half a degree per second. So the configured rates are the most to expect,
//! scaled by a factor learnt from the fixes' innovations: the mean NIS per degree of freedom
//! is 1 when the innovation covariance is honest; above it the filter expected too little and
//! the factor grows, below it the factor shrinks. Refused fixes count too (their NIS capped
//! at the gate), or a filter that refuses everything would never learn that it should not.

/// The learnt factor (on the variance rates) and the running mean that drives it.
#[derive(Clone, Debug)]
pub struct ModelErrorMatching {
    scale: f64,
    nis_mean: f64,
    rate: f64,
    min: f64,
}

/// Fixes over which the mean NIS is averaged: a third of a second at 30 Hz.
pub const WINDOW: f64 = 10.0;
/// The factor at the start.
pub const START_SCALE: f64 = 1e-3;
/// Smallest factor: the rates never vanish, so the factor can grow again.
pub const MIN_SCALE: f64 = 1e-4;

impl ModelErrorMatching {
    /// Starts low: the first surprises raise it within a few fixes (each at least
    /// quadruples it), while starting high would make the filter under-confident for as long as an
    /// honest filter takes to learn it down.
    pub fn new() -> Self {
        ModelErrorMatching {
            scale: START_SCALE,
            nis_mean: 1.0,
            rate: 1.0 / WINDOW,
            min: MIN_SCALE,
        }
    }

    /// The factor on the configured model-error variance rates, in `[MIN_SCALE, 1]`.
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// A fix's NIS over `dof` directions, capped at `gate` (an outlier says little about the
    /// noise level, and a run of them is what re-anchoring is for).
    pub fn learn(&mut self, nis: f64, dof: usize, gate: f64) {
        if dof == 0 || !nis.is_finite() {
            return;
        }
        // A surprise (NIS past its 99 % quantile, which an honest filter sees once in a
        // hundred fixes) raises the factor at once: a filter that expects too little refuses
        // right fixes within a few frames. Otherwise the factor follows the mean NIS per dof
        // slowly, so an honest, noise-free stretch lowers it.
        let surprise = crate::chi2::chi2_quantile(dof, 0.99).unwrap_or(f64::INFINITY);
        if nis > surprise {
            let excess = (nis.min(gate.max(surprise)) / surprise).max(1.0);
            self.scale = (self.scale * 4.0 * excess * excess).clamp(self.min, 1.0);
        }
        let per_dof = nis.min(gate) / dof as f64;
        self.nis_mean += self.rate * (per_dof - self.nis_mean);
        self.scale = (self.scale * self.nis_mean.powf(self.rate)).clamp(self.min, 1.0);
    }
}

impl Default for ModelErrorMatching {
    fn default() -> Self {
        Self::new()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn honest_small_innovations_shrink_the_factor_and_large_ones_restore_it() {
        let mut m = ModelErrorMatching::new();
        // NIS per dof 0.3: the filter expects more error than there is.
        for _ in 0..300 {
            m.learn(1.8, 6, 22.5);
        }
        assert!(m.scale() < 0.05, "{}", m.scale());
        // NIS per dof 3: too little. The factor grows back within a few dozen fixes.
        let low = m.scale();
        for _ in 0..60 {
            m.learn(18.0, 6, 22.5);
        }
        assert!(m.scale() > 10.0 * low, "{} after {low}", m.scale());
        assert!(m.scale() <= 1.0);
    }

    #[test]
    fn outliers_are_capped_and_nothing_leaves_the_bounds() {
        let mut m = ModelErrorMatching::new();
        assert_eq!(m.scale(), START_SCALE);
        // Surprises raise it to the configured rates within a handful of fixes.
        // One surprise (NIS 30 capped at the gate 22.5; 99 % quantile 16.8) multiplies it by
        // 4 x (22.5 / 16.8)^2, and the mean NIS (1.27 per dof) by a little more.
        m.learn(30.0, 6, 22.5);
        let want = START_SCALE * 4.0 * (22.5f64 / 16.812).powi(2) * 1.275f64.powf(0.1);
        assert!(
            (m.scale() / want - 1.0).abs() < 1e-3,
            "{} vs {want}",
            m.scale()
        );
        for _ in 0..4 {
            m.learn(30.0, 6, 22.5);
        }
        assert_eq!(m.scale(), 1.0);
        for _ in 0..1000 {
            m.learn(1e9, 6, 22.5);
        }
        assert_eq!(m.scale(), 1.0);
        for _ in 0..5000 {
            m.learn(0.0, 6, 22.5);
        }
        assert!((m.scale() - MIN_SCALE).abs() < 1e-12);
        m.learn(f64::NAN, 6, 22.5);
        m.learn(5.0, 0, 22.5);
        assert!((m.scale() - MIN_SCALE).abs() < 1e-12);
    }
}
