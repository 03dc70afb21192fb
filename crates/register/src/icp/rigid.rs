//! The estimate as a rotation matrix and a translation, and the f32 <-> f64 conversions
//! every piece needs: map and source points are f32, the arithmetic is f64.

use maploc_geom::Pose;
use nalgebra::{Matrix3, Vector3};

/// The estimate as a matrix and vector, for fast point transforms.
#[derive(Copy, Clone)]
pub(super) struct Rt {
    pub r: Matrix3<f64>,
    pub t: Vector3<f64>,
}

impl Rt {
    pub fn of(p: &Pose) -> Rt {
        Rt {
            r: *p.rotation.to_rotation_matrix().matrix(),
            t: p.translation.vector,
        }
    }

    #[inline]
    pub fn apply(&self, p: &[f32; 3]) -> Vector3<f64> {
        self.r * Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64) + self.t
    }
}

#[inline]
pub(super) fn v3(p: &[f32; 3]) -> Vector3<f64> {
    Vector3::new(p[0] as f64, p[1] as f64, p[2] as f64)
}

#[inline]
pub(super) fn f32s(v: &Vector3<f64>) -> [f32; 3] {
    [v.x as f32, v.y as f32, v.z as f32]
}
