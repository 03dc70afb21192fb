//! Covariance matching: a scale on every fix covariance, learnt from the innovations of the
//! accepted fixes (`measurement.adaptive`; see [`MeasurementParams`] for why it is off by
//! default).

use crate::params::MeasurementParams;

/// The learnt scale, and the running mean of NIS per degree of freedom that drives it.
#[derive(Clone, Debug)]
pub struct CovarianceMatching {
    params: MeasurementParams,
    scale: f64,
    nis_mean: f64,
}

impl CovarianceMatching {
    pub fn new(params: &MeasurementParams) -> Self {
        CovarianceMatching {
            params: *params,
            scale: 1.0,
            nis_mean: 1.0,
        }
    }

    /// The factor on the next fix's covariance (1 while matching is off).
    pub fn scale(&self) -> f64 {
        self.scale
    }

    /// An accepted fix's NIS over `dof` directions. The mean NIS per dof should be 1; the
    /// scale is nudged towards it by a square root: the NIS responds to the scale only partly,
    /// through the measurement's share of the innovation covariance.
    pub fn learn(&mut self, nis: f64, dof: usize) {
        let m = &self.params;
        if !m.adaptive || dof == 0 {
            return;
        }
        let a = 1.0 / m.adaptive_window.max(1.0);
        self.nis_mean += a * (nis / dof as f64 - self.nis_mean);
        let target = (self.scale * self.nis_mean.sqrt()).clamp(m.adaptive_min, m.adaptive_max);
        self.scale += a * (target - self.scale);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_scale_follows_the_nis_only_when_adaptive() {
        let mut off = CovarianceMatching::new(&MeasurementParams::default());
        off.learn(60.0, 6);
        assert_eq!(off.scale(), 1.0);
        let p = MeasurementParams {
            adaptive: true,
            ..MeasurementParams::default()
        };
        let mut on = CovarianceMatching::new(&p);
        for _ in 0..200 {
            on.learn(24.0, 6); // NIS per dof 4: the fixes are twice as noisy as claimed
        }
        assert!(
            on.scale() > 1.5 && on.scale() <= p.adaptive_max,
            "{}",
            on.scale()
        );
    }
}
