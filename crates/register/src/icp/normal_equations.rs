//! The Gauss-Newton normal equations `H delta = -g` of one iteration, accumulated pair by
//! pair (the reduction), and their degeneracy-aware solution.

use maploc_geom::Vector6;
use nalgebra::{Matrix6, SymmetricEigen, Vector3};

use super::residual_spread::ResidualSpread;
use crate::diagnostics::plane_jacobian;

/// `H = J^T W J`, `g = J^T W r` and the pair count, squared-residual sum and residual
/// spread of one iteration.
pub(super) struct NormalEquations {
    h: Matrix6<f64>,
    g: Vector6,
    /// Correspondences added.
    pub count: usize,
    /// Sum of their unweighted squared residuals (for the mean squared error).
    pub r2_sum: f64,
    pub spread: ResidualSpread,
}

impl NormalEquations {
    /// Empty, for pairs inside `gate`.
    pub fn new(gate: f64) -> Self {
        NormalEquations {
            h: Matrix6::zeros(),
            g: Vector6::zeros(),
            count: 0,
            r2_sum: 0.0,
            spread: ResidualSpread::new(gate),
        }
    }

    /// Drops everything accumulated.
    pub fn reset(&mut self) {
        self.h = Matrix6::zeros();
        self.g = Vector6::zeros();
        self.count = 0;
        self.r2_sum = 0.0;
        self.spread.clear();
    }

    /// One residual row `r` with the point-to-plane Jacobian of source point `s` and the
    /// direction `k` in source axes ([`plane_jacobian`]), weight `w`.
    #[inline]
    pub fn add_row(&mut self, s: &Vector3<f64>, k: &Vector3<f64>, r: f64, w: f64) {
        let jac = plane_jacobian(s, k);
        // Lower triangle only (`information` fills the upper one): 21 of the 36 products.
        self.h.syger(w, &jac, &jac, 1.0);
        self.g += (w * r) * jac;
    }

    /// Counts one correspondence, whose rows are added, with its residual (plane distance
    /// or point distance).
    #[inline]
    pub fn add_pair(&mut self, residual: f64) {
        self.count += 1;
        self.r2_sum += residual * residual;
        self.spread.add(residual.abs());
    }

    pub fn mse(&self) -> f64 {
        self.r2_sum / self.count as f64
    }

    /// The accumulated `J^T W J`, both triangles.
    pub fn information(&self) -> Matrix6<f64> {
        let mut h = self.h;
        h.fill_upper_triangle_with_lower_triangle();
        h
    }

    /// Solves `H delta = -g` over the eigen-directions of `H` whose eigenvalue is at least
    /// `lmax / condition_max`; the others (a corridor's axis) get no update, so an
    /// unconstrained direction stays at the initial guess instead of following noise.
    pub fn solve(&self, condition_max: f64) -> Vector6 {
        let eig = SymmetricEigen::new(self.information());
        let lmax = eig.eigenvalues.iter().copied().fold(0.0f64, f64::max);
        let mut d = Vector6::zeros();
        for i in 0..6 {
            let l = eig.eigenvalues[i];
            if l > 0.0 && l * condition_max >= lmax {
                let v = eig.eigenvectors.column(i);
                d -= v * (v.dot(&self.g) / l);
            }
        }
        d
    }
}
