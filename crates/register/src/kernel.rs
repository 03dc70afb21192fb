//! Robust kernels as IRLS weights `w(r)` for a residual `r` and scale `s`.

use crate::params::RobustKernel;

impl RobustKernel {
    /// Weight of residual `r` (m) at scale `s` (m, > 0).
    #[inline]
    pub fn weight(self, r: f64, s: f64) -> f64 {
        match self {
            RobustKernel::L2 => 1.0,
            RobustKernel::Huber => {
                let a = r.abs();
                if a <= s {
                    1.0
                } else {
                    s / a
                }
            }
            RobustKernel::GemanMcClure => {
                let s2 = s * s;
                let d = s2 + r * r;
                (s2 / d) * (s2 / d)
            }
            RobustKernel::Tukey => {
                let u = r / s;
                if u.abs() >= 1.0 {
                    0.0
                } else {
                    let t = 1.0 - u * u;
                    t * t
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn weights_have_their_known_values() {
        for k in [
            RobustKernel::L2,
            RobustKernel::Huber,
            RobustKernel::GemanMcClure,
            RobustKernel::Tukey,
        ] {
            assert_eq!(k.weight(0.0, 0.1), 1.0, "{k:?} at zero");
        }
        assert_eq!(RobustKernel::Huber.weight(0.05, 0.1), 1.0);
        assert!((RobustKernel::Huber.weight(0.4, 0.1) - 0.25).abs() < 1e-12);
        // Geman-McClure at r = s: (1/2)^2.
        assert!((RobustKernel::GemanMcClure.weight(0.1, 0.1) - 0.25).abs() < 1e-12);
        // Tukey at r = s/2: (3/4)^2; zero beyond the scale.
        assert!((RobustKernel::Tukey.weight(0.05, 0.1) - 0.5625).abs() < 1e-12);
        assert_eq!(RobustKernel::Tukey.weight(-0.2, 0.1), 0.0);
        assert_eq!(RobustKernel::L2.weight(5.0, 0.1), 1.0);
    }
}
