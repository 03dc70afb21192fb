//! Second-order forward-mode derivatives ("jets") of a scalar function of time.
//!
//! Trajectories are written once as closed-form functions of a [`Jet`] time variable; value,
//! first and second derivative then come out exactly (no finite differences), so the IMU's
//! specific force and angular rate are the true derivatives of the ground-truth poses.

use std::ops::{Add, Mul, Neg, Sub};

/// `f(t)`, `f'(t)`, `f''(t)` of one scalar channel.
#[derive(Copy, Clone, Debug, PartialEq)]
pub struct Jet {
    pub v: f64,
    pub d: f64,
    pub dd: f64,
}

impl Jet {
    /// A constant: both derivatives zero.
    pub const fn constant(v: f64) -> Jet {
        Jet { v, d: 0.0, dd: 0.0 }
    }

    /// The time variable itself at `t` (derivative 1).
    pub const fn time(t: f64) -> Jet {
        Jet {
            v: t,
            d: 1.0,
            dd: 0.0,
        }
    }

    pub fn sin(self) -> Jet {
        let (s, c) = self.v.sin_cos();
        Jet {
            v: s,
            d: c * self.d,
            dd: -s * self.d * self.d + c * self.dd,
        }
    }

    pub fn cos(self) -> Jet {
        let (s, c) = self.v.sin_cos();
        Jet {
            v: c,
            d: -s * self.d,
            dd: -c * self.d * self.d - s * self.dd,
        }
    }

    /// `self * k` for a constant `k`.
    pub fn scale(self, k: f64) -> Jet {
        Jet {
            v: self.v * k,
            d: self.d * k,
            dd: self.dd * k,
        }
    }

    /// Minimum-jerk ramp from 0 to 1 over `[t0, t0 + duration]`: `10 s^3 - 15 s^4 + 6 s^5` with
    /// `s = (t - t0) / duration`, held at 0 before and 1 after. Its first and second derivatives
    /// vanish at both ends, so the ramp joins the constant pieces with continuous acceleration.
    pub fn min_jerk(t: Jet, t0: f64, duration: f64) -> Jet {
        let s = (t.v - t0) / duration;
        if s <= 0.0 {
            return Jet::constant(0.0);
        }
        if s >= 1.0 {
            return Jet::constant(1.0);
        }
        let (s2, s3) = (s * s, s * s * s);
        let v = 10.0 * s3 - 15.0 * s3 * s + 6.0 * s3 * s2;
        let ds = 30.0 * s2 - 60.0 * s3 + 30.0 * s2 * s2;
        let dds = 60.0 * s - 180.0 * s2 + 120.0 * s3;
        let k = t.d / duration;
        Jet {
            v,
            d: ds * k,
            dd: dds * k * k + ds * t.dd / duration,
        }
    }
}

impl Add for Jet {
    type Output = Jet;
    fn add(self, o: Jet) -> Jet {
        Jet {
            v: self.v + o.v,
            d: self.d + o.d,
            dd: self.dd + o.dd,
        }
    }
}

impl Add<f64> for Jet {
    type Output = Jet;
    fn add(self, k: f64) -> Jet {
        Jet {
            v: self.v + k,
            ..self
        }
    }
}

impl Sub for Jet {
    type Output = Jet;
    fn sub(self, o: Jet) -> Jet {
        self + (-o)
    }
}

impl Neg for Jet {
    type Output = Jet;
    fn neg(self) -> Jet {
        self.scale(-1.0)
    }
}

impl Mul for Jet {
    type Output = Jet;
    fn mul(self, o: Jet) -> Jet {
        Jet {
            v: self.v * o.v,
            d: self.d * o.v + self.v * o.d,
            dd: self.dd * o.v + 2.0 * self.d * o.d + self.v * o.dd,
        }
    }
}

impl Mul<f64> for Jet {
    type Output = Jet;
    fn mul(self, k: f64) -> Jet {
        self.scale(k)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Central differences of the value, to check the analytic derivatives.
    fn check(f: impl Fn(Jet) -> Jet, t: f64) {
        let h = 1e-4;
        let j = f(Jet::time(t));
        let (a, b) = (f(Jet::time(t - h)).v, f(Jet::time(t + h)).v);
        let d = (b - a) / (2.0 * h);
        let dd = (b - 2.0 * j.v + a) / (h * h);
        assert!((j.d - d).abs() < 1e-6, "d {} vs {}", j.d, d);
        assert!((j.dd - dd).abs() < 1e-4, "dd {} vs {}", j.dd, dd);
    }

    #[test]
    fn products_and_compositions_match_finite_differences() {
        check(|t| (t * 2.0).sin() * (t * 0.7 + 0.3).cos() + t * t, 0.8);
        check(|t| Jet::min_jerk(t, 0.5, 2.0) * (t * 3.0).sin(), 1.1);
        check(|t| (Jet::min_jerk(t, 0.0, 1.0) * 1.5).cos(), 0.4);
    }

    #[test]
    fn min_jerk_is_flat_at_both_ends() {
        for t in [0.5, 2.5] {
            let j = Jet::min_jerk(Jet::time(t), 0.5, 2.0);
            assert!(j.d.abs() < 1e-12 && j.dd.abs() < 1e-12);
        }
        assert_eq!(Jet::min_jerk(Jet::time(1.5), 0.5, 2.0).v, 0.5);
    }
}
