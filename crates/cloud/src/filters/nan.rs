//! NaN removal, as PCL 1.13 `pcl::removeNaNFromPointCloud`.
//!
//! PCL behaviour matched: points with any non-finite coordinate (NaN or +-inf; PCL's
//! `isFinite` tests x, y and z) are dropped, the others keep their order, the result is
//! unorganized (`height = 1`, `width = len`) and the sensor viewpoint is copied.
//! (PCL keeps an organized layout only when the input is already dense; we always return an
//! unorganized cloud, which for a dense organized input has the same points in the same order.)

use maploc_geom::cloud::is_finite;
use maploc_geom::PointCloud;

/// Copies the finite points of `input` into `out` (cleared first, capacity kept) and returns
/// how many points were removed.
pub fn remove_nan(input: &PointCloud, out: &mut PointCloud) -> usize {
    out.points.clear();
    out.points
        .extend(input.points.iter().copied().filter(is_finite));
    out.set_unorganized();
    out.viewpoint = input.viewpoint;
    input.len() - out.len()
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::{Point, NAN_POINT};

    #[test]
    fn drops_nan_and_inf_keeps_order_and_viewpoint() {
        let mut input = PointCloud::organized(
            3,
            2,
            vec![
                Point::new(1.0, 2.0, 3.0),
                NAN_POINT,
                Point::new(f32::INFINITY, 0.0, 1.0),
                Point::new(4.0, 5.0, 6.0),
                Point::new(0.0, f32::NAN, 1.0),
                Point::new(7.0, 8.0, 9.0),
            ],
        )
        .unwrap();
        input.viewpoint.translation.vector.x = 0.5;
        let mut out = PointCloud::new();
        assert_eq!(remove_nan(&input, &mut out), 3);
        assert_eq!(
            out.points,
            [
                Point::new(1.0, 2.0, 3.0),
                Point::new(4.0, 5.0, 6.0),
                Point::new(7.0, 8.0, 9.0)
            ]
        );
        assert_eq!((out.width, out.height), (3, 1));
        assert_eq!(out.viewpoint, input.viewpoint);
    }

    #[test]
    fn reuses_the_output_buffer() {
        let input = PointCloud::from_points(vec![Point::new(1.0, 1.0, 1.0); 1000]);
        let mut out = PointCloud::new();
        remove_nan(&input, &mut out);
        let (cap, ptr) = (out.points.capacity(), out.points.as_ptr());
        assert_eq!(remove_nan(&input, &mut out), 0);
        assert_eq!((out.points.capacity(), out.points.as_ptr()), (cap, ptr));
    }
}
