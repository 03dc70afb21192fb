//! Where tracking's coarse-to-fine correspondence gate starts.
//!
//! The registration's schedule starts wide (1 m) to pull in large errors. From a good
//! prediction that only does harm: points the map lacks (clutter, people, a moved chair) pair
//! with surfaces far away through the wide gate and drag the fit into another minimum (on the
//! simulator with 15 % clutter, 31 cm / 19 deg off a prediction good to 1 cm). How far the
//! truth may be from the prediction is known twice over: the prediction's covariance, and how
//! far recent tracking fits actually moved from their predictions. The covariance alone is not
//! enough where the model is overconfident (on 7-Scenes the fits move 2-3 deg while the filter
//! claims less), so the gate starts at [`MARGIN`] times the larger of the two.

use crate::fit_history::{quantile, CAPACITY, MIN_FITS};

/// Distances are "the displacement of a point 3 m away": translation and 3 m times rotation
/// (rad) in quadrature, the reach of the frame's far points.
pub const LEVER_M: f64 = 3.0;

/// Displacement of a point [`LEVER_M`] away under a translation `t_m` and rotation `r_rad`.
pub fn displacement(t_m: f64, r_rad: f64) -> f64 {
    t_m.hypot(LEVER_M * r_rad)
}

/// The start gate over the expected error. ICP pairs a point only within the gate, so the
/// gate must exceed the error with room to spare; on 7-Scenes 3x still cut good pairs
/// (reverse split 14.5 mm against the map-registered reference, 10.9 mm at 5x, 9.9 mm with
/// the 1 m start), while on the cluttered simulator 3x to 8x all hold (0.8 cm).
pub const MARGIN: f64 = 5.0;

/// Recent tracking fits' moves from their predictions (fixed storage: no allocation).
#[derive(Clone, Debug)]
pub struct TrackGate {
    moves: [f64; CAPACITY],
    next: usize,
    len: usize,
}

impl Default for TrackGate {
    fn default() -> Self {
        TrackGate {
            moves: [0.0; CAPACITY],
            next: 0,
            len: 0,
        }
    }
}

impl TrackGate {
    /// A tracking fit that passed the quality gates moved this far from its prediction.
    pub fn push(&mut self, moved_m: f64) {
        if !moved_m.is_finite() {
            return;
        }
        self.moves[self.next] = moved_m;
        self.next = (self.next + 1) % CAPACITY;
        self.len = (self.len + 1).min(CAPACITY);
    }

    /// The gate to start from, for a prediction whose 1-sigma displacement is
    /// `sigma_displacement_m`: [`MARGIN`] times the larger of that and the 90th percentile of
    /// recent moves; infinite (the configured schedule) until there are [`MIN_FITS`] moves.
    pub fn start_gate(&self, sigma_displacement_m: f64) -> f64 {
        if self.len < MIN_FITS {
            return f64::INFINITY;
        }
        let typical = quantile(&self.moves[..self.len], 0.9);
        MARGIN * sigma_displacement_m.max(typical)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_gate_starts_at_a_margin_over_the_larger_of_sigma_and_recent_moves() {
        let mut g = TrackGate::default();
        assert_eq!(
            g.start_gate(0.01),
            f64::INFINITY,
            "no history: the configured schedule"
        );
        for k in 0..20 {
            g.push(0.001 * k as f64); // 0 .. 19 mm
        }
        g.push(f64::NAN);
        // 90th percentile of 0..19 mm (nearest rank): 17 mm.
        assert!((g.start_gate(0.005) - 5.0 * 0.017).abs() < 1e-12);
        // An uncertain prediction widens it.
        assert!((g.start_gate(0.1) - 0.5).abs() < 1e-12);
        // 1 cm and 1 deg: sqrt(0.01^2 + (3 * 0.01745)^2) = 5.33 cm.
        assert!((displacement(0.01, 1f64.to_radians()) - 0.05330).abs() < 1e-4);
    }
}
