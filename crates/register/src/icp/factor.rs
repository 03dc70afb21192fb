//! The Gauss-Newton factors: how one correspondence (source point `s`, moved `q = T s`, map
//! point `j`) enters the normal equations, robustly weighted. PCL's point-to-point pairs
//! feed the closed-form update of [`crate::svd`] instead.

use nalgebra::{Matrix3, Vector3};

use super::normal_equations::NormalEquations;
use super::rigid::v3;
use crate::map_index::MapIndex;
use crate::params::{IcpParams, RobustKernel};

/// The residual a Gauss-Newton iteration minimises.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub(super) enum Factor {
    /// `n . (T s - m)` against a map point with a good normal.
    PointToPlane,
    /// `T s - m`, as three plane residuals along the MAP axes (same Jacobian rows), weighted
    /// by the kernel of its length: a wider basin than point-to-plane while the nearest map
    /// point may lie on a different surface than the true one (a coarse gate).
    PointToPoint,
}

/// What the factors of one iteration share: the estimate's rotation, the gate and the
/// weights.
pub(super) struct Factors {
    /// The estimate's rotation transposed: MAP directions into source axes.
    r_t: Matrix3<f64>,
    gate2: f64,
    kernel: RobustKernel,
    scale: f64,
    range_weight_m: Option<f64>,
}

impl Factors {
    /// `r`: the estimate's rotation; `scale`: the kernel's scale at this gate.
    pub fn new(p: &IcpParams, r: &Matrix3<f64>, gate: f64, scale: f64) -> Self {
        Factors {
            r_t: r.transpose(),
            gate2: gate * gate,
            kernel: p.kernel,
            scale,
            range_weight_m: p.range_weight_m,
        }
    }

    #[inline]
    pub fn add(
        &self,
        factor: Factor,
        eq: &mut NormalEquations,
        map: &MapIndex,
        s: &[f32; 3],
        q: &Vector3<f64>,
        j: usize,
    ) {
        match factor {
            Factor::PointToPlane => self.point_to_plane(eq, map, s, q, j),
            Factor::PointToPoint => self.point_to_point(eq, map, s, q, j),
        }
    }

    #[inline]
    fn point_to_plane(
        &self,
        eq: &mut NormalEquations,
        map: &MapIndex,
        s: &[f32; 3],
        q: &Vector3<f64>,
        j: usize,
    ) {
        if !map.normal_ok[j] {
            return;
        }
        let diff = q - v3(&map.points[j]);
        if diff.norm_squared() > self.gate2 {
            return;
        }
        let n = v3(&map.normals[j]);
        let r = n.dot(&diff);
        let sv = v3(s);
        let w = self.kernel_weight(r) * self.range_factor(&sv);
        eq.add_row(&sv, &(self.r_t * n), r, w);
        eq.add_pair(r);
    }

    #[inline]
    fn point_to_point(
        &self,
        eq: &mut NormalEquations,
        map: &MapIndex,
        s: &[f32; 3],
        q: &Vector3<f64>,
        j: usize,
    ) {
        let diff = q - v3(&map.points[j]);
        let d2 = diff.norm_squared();
        if d2 > self.gate2 {
            return;
        }
        let d = d2.sqrt();
        let w = self.kernel_weight(d);
        let sv = v3(s);
        for a in 0..3 {
            let k = self.r_t.column(a).into_owned();
            eq.add_row(&sv, &k, diff[a], w);
        }
        eq.add_pair(d);
    }

    /// The robust kernel's weight; 1 under an unbounded gate (no scale).
    #[inline]
    fn kernel_weight(&self, r: f64) -> f64 {
        if self.scale.is_finite() {
            self.kernel.weight(r, self.scale)
        } else {
            1.0
        }
    }

    /// `1 / (1 + (|s| / d0)^4)`: a structured-light camera's depth noise grows as range^2,
    /// so its variance as range^4 (the source origin is taken as the sensor).
    #[inline]
    fn range_factor(&self, s: &Vector3<f64>) -> f64 {
        match self.range_weight_m {
            Some(d0) => 1.0 / (1.0 + (s.norm_squared() / (d0 * d0)).powi(2)),
            None => 1.0,
        }
    }
}
