//! Least-squares alignment of an estimated trajectory onto ground truth (Umeyama 1991).
//!
//! Finds `s, R, t` minimising `sum |gt_i - (s R est_i + t)|^2` over matched positions, with
//! `s = 1` for SE(3). This is evo's `umeyama_alignment` (`--align`, and `--correct_scale` for
//! Sim(3)); the estimate is mapped into the ground truth's frame.

use maploc_geom::Pose;
use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};
use serde::{Deserialize, Serialize};

use crate::error::EvalError;

/// Which alignment to apply to the estimate before computing absolute errors.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum AlignMode {
    /// None: maploc claims MAP-frame poses, so none is owed (the default).
    #[default]
    None,
    /// Rigid SE(3) (evo `--align`).
    Se3,
    /// Similarity Sim(3): rigid plus scale (evo `--align --correct_scale`).
    Sim3,
}

/// `x_gt = scale * rotation * x_est + translation`.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
pub struct Alignment {
    pub rotation: UnitQuaternion<f64>,
    pub translation: Vector3<f64>,
    pub scale: f64,
}

impl Alignment {
    pub fn identity() -> Self {
        Alignment {
            rotation: UnitQuaternion::identity(),
            translation: Vector3::zeros(),
            scale: 1.0,
        }
    }

    /// The rigid part as a pose (`T_gtframe_estframe`).
    pub fn rigid(&self) -> Pose {
        Isometry3::from_parts(Translation3::from(self.translation), self.rotation)
    }

    pub fn apply_point(&self, p: &Vector3<f64>) -> Vector3<f64> {
        self.scale * (self.rotation * p) + self.translation
    }

    /// Moves an estimated pose into the ground-truth frame: its position is transformed as a
    /// point (scaled), its orientation rotated; evo's `PosePath3D.align` does the same.
    pub fn apply_pose(&self, p: &Pose) -> Pose {
        Isometry3::from_parts(
            Translation3::from(self.apply_point(&p.translation.vector)),
            self.rotation * p.rotation,
        )
    }

    /// Rotation angle of the alignment in degrees (for reports).
    pub fn rotation_deg(&self) -> f64 {
        self.rotation.angle().to_degrees()
    }
}

/// Rigid alignment of `est` onto `gt` (same length, matched pairwise).
pub fn align_se3(est: &[Vector3<f64>], gt: &[Vector3<f64>]) -> Result<Alignment, EvalError> {
    umeyama(est, gt, false)
}

/// Similarity alignment (with scale) of `est` onto `gt`.
pub fn align_sim3(est: &[Vector3<f64>], gt: &[Vector3<f64>]) -> Result<Alignment, EvalError> {
    umeyama(est, gt, true)
}

/// Umeyama's closed form; `x` is mapped onto `y`. Errors when fewer than 3 pairs or the points
/// are collinear (the rotation about that line is then undetermined).
pub fn umeyama(
    x: &[Vector3<f64>],
    y: &[Vector3<f64>],
    with_scale: bool,
) -> Result<Alignment, EvalError> {
    let n = x.len().min(y.len());
    let degenerate = EvalError::DegenerateAlignment { matched: n };
    if x.len() != y.len() || n < 3 {
        return Err(degenerate);
    }
    let nf = n as f64;
    let mean_x = x.iter().sum::<Vector3<f64>>() / nf;
    let mean_y = y.iter().sum::<Vector3<f64>>() / nf;
    let mut cov = Matrix3::zeros();
    let mut var_x = 0.0;
    for (xi, yi) in x.iter().zip(y) {
        let dx = xi - mean_x;
        cov += (yi - mean_y) * dx.transpose();
        var_x += dx.norm_squared();
    }
    cov /= nf;
    var_x /= nf;
    let svd = cov.svd(true, true);
    let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
        return Err(degenerate);
    };
    let d = svd.singular_values;
    let d_max = d.max();
    // Rank below 2 (all points on a line or one point): evo refuses too.
    let rank = d
        .iter()
        .filter(|&&s| s > 1e-12 * d_max.max(f64::MIN_POSITIVE))
        .count();
    if d_max <= 0.0 || rank < 2 {
        return Err(degenerate);
    }
    // Kabsch sign: flip the axis of the smallest singular value to keep a proper rotation.
    let mut s = Vector3::new(1.0, 1.0, 1.0);
    if u.determinant() * v_t.determinant() < 0.0 {
        s[d.imin()] = -1.0;
    }
    let r = u * Matrix3::from_diagonal(&s) * v_t;
    let scale = if with_scale {
        d.component_mul(&s).sum() / var_x
    } else {
        1.0
    };
    let rotation = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
    let translation = mean_y - scale * (rotation * mean_x);
    Ok(Alignment {
        rotation,
        translation,
        scale,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn cloud() -> Vec<Vector3<f64>> {
        (0..20)
            .map(|k| {
                let a = k as f64 * 0.7;
                Vector3::new(a.cos() * 2.0, (2.0 * a).sin(), 0.1 * a)
            })
            .collect()
    }

    #[test]
    fn identical_points_give_identity() {
        let p = cloud();
        let a = align_sim3(&p, &p).unwrap();
        assert!(a.rotation.angle() < 1e-12);
        assert!(a.translation.norm() < 1e-12);
        assert!((a.scale - 1.0).abs() < 1e-12);
    }

    #[test]
    fn pure_offset_is_recovered_exactly() {
        let est = cloud();
        let off = Vector3::new(0.3, -0.2, 0.05);
        let gt: Vec<_> = est.iter().map(|p| p + off).collect();
        let a = align_se3(&est, &gt).unwrap();
        assert!((a.translation - off).norm() < 1e-12);
        assert!(a.rotation.angle() < 1e-12);
    }

    #[test]
    fn reflection_is_not_returned() {
        // gt is est mirrored in z: the best *rotation* is not the mirror.
        let est = cloud();
        let gt: Vec<_> = est.iter().map(|p| Vector3::new(p.x, p.y, -p.z)).collect();
        let a = align_se3(&est, &gt).unwrap();
        let r = a.rotation.to_rotation_matrix();
        assert!((r.matrix().determinant() - 1.0).abs() < 1e-12);
    }

    #[test]
    fn degenerate_inputs_are_refused() {
        let line: Vec<_> = (0..10)
            .map(|k| Vector3::new(k as f64, 2.0 * k as f64, 0.0))
            .collect();
        assert_eq!(
            align_se3(&line, &line).unwrap_err(),
            EvalError::DegenerateAlignment { matched: 10 }
        );
        let two = &cloud()[..2];
        assert!(align_se3(two, two).is_err());
        let same = vec![Vector3::new(1.0, 1.0, 1.0); 5];
        assert!(align_sim3(&same, &same).is_err());
    }

    proptest! {
        #[test]
        fn recovers_a_random_similarity(
            rx in -3.0f64..3.0, ry in -3.0f64..3.0, rz in -3.0f64..3.0,
            tx in -10.0f64..10.0, ty in -10.0f64..10.0, tz in -10.0f64..10.0,
            scale in 0.2f64..5.0,
            seed in proptest::collection::vec(-5.0f64..5.0, 30),
        ) {
            let est: Vec<_> = seed.chunks(3).map(|c| Vector3::new(c[0], c[1], c[2])).collect();
            let truth = Alignment {
                rotation: UnitQuaternion::from_scaled_axis(Vector3::new(rx, ry, rz)),
                translation: Vector3::new(tx, ty, tz),
                scale,
            };
            let gt: Vec<_> = est.iter().map(|p| truth.apply_point(p)).collect();
            // Ten random points in a cube are never (numerically) collinear.
            let a = align_sim3(&est, &gt).unwrap();
            prop_assert!(a.rotation.angle_to(&truth.rotation) < 1e-7);
            prop_assert!((a.translation - truth.translation).norm() < 1e-6);
            prop_assert!((a.scale - scale).abs() < 1e-8 * scale);
            let rigid: Vec<_> = est.iter().map(|p| truth.rotation * p + truth.translation).collect();
            let a = align_se3(&est, &rigid).unwrap();
            prop_assert!(a.rotation.angle_to(&truth.rotation) < 1e-7);
            prop_assert!((a.translation - truth.translation).norm() < 1e-6);
            prop_assert_eq!(a.scale, 1.0);
        }
    }
}
