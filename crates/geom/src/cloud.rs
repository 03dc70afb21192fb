//! Point clouds: XYZ f32 points, organized (width x height, NaN = no data) or not, with the
//! sensor viewpoint, as PCL's `pcl::PointCloud<pcl::PointXYZ>`.

use nalgebra::{Isometry3, Point3};

/// One XYZ point, metres, f32 as PCL's PointXYZ. A point with no data is all-NaN.
pub type Point = Point3<f32>;

/// The all-NaN point PCL uses for pixels without depth.
pub const NAN_POINT: Point = Point3::new(f32::NAN, f32::NAN, f32::NAN);

/// A point cloud. `height == 1` means unorganized; otherwise `points` is row-major
/// `width * height` and keeps NaN points in place. The buffer is reusable: [`PointCloud::clear`]
/// keeps its capacity.
#[derive(Clone, Debug, PartialEq)]
pub struct PointCloud {
    pub width: u32,
    pub height: u32,
    pub points: Vec<Point>,
    /// Sensor pose in the cloud's frame (PCD `VIEWPOINT`); identity by default.
    pub viewpoint: Isometry3<f32>,
}

impl Default for PointCloud {
    fn default() -> Self {
        PointCloud::new()
    }
}

impl PointCloud {
    /// An empty unorganized cloud.
    pub fn new() -> Self {
        PointCloud {
            width: 0,
            height: 1,
            points: Vec::new(),
            viewpoint: Isometry3::identity(),
        }
    }

    /// An empty unorganized cloud with room for `n` points.
    pub fn with_capacity(n: usize) -> Self {
        PointCloud {
            points: Vec::with_capacity(n),
            ..PointCloud::new()
        }
    }

    /// An unorganized cloud (`width = len`, `height = 1`).
    pub fn from_points(points: Vec<Point>) -> Self {
        PointCloud {
            width: points.len() as u32,
            height: 1,
            points,
            viewpoint: Isometry3::identity(),
        }
    }

    /// An organized cloud; `None` if `points.len() != width * height`.
    pub fn organized(width: u32, height: u32, points: Vec<Point>) -> Option<Self> {
        (points.len() as u64 == width as u64 * height as u64).then(|| PointCloud {
            width,
            height,
            points,
            viewpoint: Isometry3::identity(),
        })
    }

    pub fn len(&self) -> usize {
        self.points.len()
    }

    pub fn is_empty(&self) -> bool {
        self.points.is_empty()
    }

    pub fn is_organized(&self) -> bool {
        self.height > 1
    }

    /// Point at column `u`, row `v` of an organized cloud.
    pub fn at(&self, u: u32, v: u32) -> &Point {
        &self.points[(v * self.width + u) as usize]
    }

    /// Empties the cloud (unorganized) and keeps the allocation.
    pub fn clear(&mut self) {
        self.points.clear();
        self.width = 0;
        self.height = 1;
    }

    /// Marks the current points as an unorganized cloud (`width = len`, `height = 1`);
    /// call after pushing points.
    pub fn set_unorganized(&mut self) {
        self.width = self.points.len() as u32;
        self.height = 1;
    }

    /// Number of points with all three coordinates finite.
    pub fn count_finite(&self) -> usize {
        self.points.iter().filter(|p| is_finite(p)).count()
    }
}

/// True when all three coordinates are finite (PCL's `isFinite` for PointXYZ).
#[inline]
pub fn is_finite(p: &Point) -> bool {
    p.x.is_finite() && p.y.is_finite() && p.z.is_finite()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn organized_checks_size_and_indexes_row_major() {
        assert!(PointCloud::organized(2, 2, vec![Point::origin(); 3]).is_none());
        let pts = (0..6).map(|i| Point::new(i as f32, 0.0, 0.0)).collect();
        let c = PointCloud::organized(3, 2, pts).unwrap();
        assert!(c.is_organized());
        assert_eq!(c.at(1, 1).x, 4.0);
    }

    #[test]
    fn clear_keeps_capacity() {
        let mut c = PointCloud::from_points(vec![NAN_POINT; 100]);
        assert_eq!(c.count_finite(), 0);
        c.clear();
        assert!(c.is_empty() && c.points.capacity() >= 100 && c.height == 1);
    }
}
