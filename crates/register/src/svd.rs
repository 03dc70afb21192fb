//! The closed-form rigid update of point-to-point ICP (Kabsch / Umeyama without scale), as
//! PCL's `TransformationEstimationSVD`, from running sums so no per-frame buffer is needed.

use nalgebra::{Isometry3, Matrix3, Rotation3, Translation3, UnitQuaternion, Vector3};

/// Running sums of correspondences `p -> q` (source point, already moved by the current
/// estimate, and its target point).
#[derive(Copy, Clone, Debug, Default)]
pub struct CorrelationSums {
    pub n: usize,
    sum_p: Vector3<f64>,
    sum_q: Vector3<f64>,
    sum_pq: Matrix3<f64>,
}

impl CorrelationSums {
    #[inline]
    pub fn add(&mut self, p: &Vector3<f64>, q: &Vector3<f64>) {
        self.n += 1;
        self.sum_p += p;
        self.sum_q += q;
        self.sum_pq += p * q.transpose();
    }

    /// The rigid `T` minimising `sum |T p - q|^2`, or the sorted singular values of the
    /// cross-covariance when they do not fix a unique rotation (collinear or coincident points).
    pub fn solve(&self) -> Result<Isometry3<f64>, [f64; 3]> {
        if self.n == 0 {
            return Err([0.0; 3]);
        }
        let n = self.n as f64;
        let mp = self.sum_p / n;
        let mq = self.sum_q / n;
        // H = sum (p - mp)(q - mq)^T / n
        let h = self.sum_pq / n - mp * mq.transpose();
        let svd = h.svd(true, true);
        let (Some(u), Some(v_t)) = (svd.u, svd.v_t) else {
            return Err([0.0; 3]);
        };
        let s = svd.singular_values;
        let mut sorted = [s[0], s[1], s[2]];
        sorted.sort_by(|a, b| b.total_cmp(a));
        // Rank < 2 leaves a rotation about the points' line (or everything) free.
        if !(sorted[0] > 1e-18)
            || !(sorted[1] > 1e-9 * sorted[0])
            || !sorted.iter().all(|x| x.is_finite())
        {
            return Err(sorted);
        }
        let v = v_t.transpose();
        let mut d = Matrix3::identity();
        if (v * u.transpose()).determinant() < 0.0 {
            // Reflection: flip the axis of the smallest singular value.
            let imin = (0..3).min_by(|&a, &b| s[a].total_cmp(&s[b])).unwrap_or(2);
            d[(imin, imin)] = -1.0;
        }
        let r = v * d * u.transpose();
        let t = mq - r * mp;
        let rot = UnitQuaternion::from_rotation_matrix(&Rotation3::from_matrix_unchecked(r));
        Ok(Isometry3::from_parts(Translation3::from(t), rot))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn recovers_a_known_transform() {
        let truth = Isometry3::from_parts(
            Translation3::new(0.3, -0.2, 0.1),
            UnitQuaternion::from_euler_angles(0.2, -0.1, 0.4),
        );
        let mut sums = CorrelationSums::default();
        for i in 0..20 {
            let t = i as f64;
            let p = Vector3::new(t.sin(), (1.7 * t).cos(), 0.3 * t);
            sums.add(&p, &(truth * nalgebra::Point3::from(p)).coords);
        }
        let est = sums.solve().unwrap();
        assert!((est.to_homogeneous() - truth.to_homogeneous()).abs().max() < 1e-12);
    }

    #[test]
    fn reflection_is_not_returned() {
        // A planar set and its mirror image: the best proper rotation, never a reflection.
        let mut sums = CorrelationSums::default();
        for (x, y) in [(1.0, 0.0), (0.0, 1.0), (-1.0, 0.0), (0.0, -1.0), (0.5, 0.5)] {
            sums.add(&Vector3::new(x, y, 0.0), &Vector3::new(x, y, 0.0));
        }
        let est = sums.solve().unwrap();
        assert!(est.rotation.angle() < 1e-12);
        assert!(est.rotation.to_rotation_matrix().matrix().determinant() > 0.0);
    }

    #[test]
    fn collinear_and_coincident_points_are_degenerate() {
        let mut line = CorrelationSums::default();
        for i in 0..5 {
            let p = Vector3::new(i as f64, 0.0, 0.0);
            line.add(&p, &(p + Vector3::new(0.0, 1.0, 0.0)));
        }
        let sv = line.solve().unwrap_err();
        assert!(sv[0] > 0.0 && sv[1] < 1e-9 * sv[0]);
        let mut same = CorrelationSums::default();
        for _ in 0..4 {
            same.add(&Vector3::new(1.0, 2.0, 3.0), &Vector3::new(1.0, 2.0, 3.0));
        }
        assert!(same.solve().is_err());
        assert!(CorrelationSums::default().solve().is_err());
    }
}
