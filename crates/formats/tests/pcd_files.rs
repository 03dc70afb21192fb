//! PCD reading against real files: PCL's bunny scans (ascii v.5 and v0.7, and the same clouds
//! re-written by PCL 1.13 as binary and binary_compressed) and the fast_gicp LiDAR pair
//! (binary, x y z intensity).

// Expected values are the files' own text, digit for digit.
#![allow(clippy::excessive_precision)]

use maploc_formats::pcd::{read_pcd, read_pcd_into, PcdReader};
use maploc_geom::{Point, PointCloud};

fn fixture(rel: &str) -> String {
    format!("{}/../../tests/fixtures/{rel}", env!("CARGO_MANIFEST_DIR"))
}

fn assert_point(p: &Point, x: f32, y: f32, z: f32) {
    assert_eq!((p.x, p.y, p.z), (x, y, z));
}

#[test]
fn bunny_v07_ascii_with_normals() {
    let c = read_pcd(fixture("pcl_bunny/bun0.pcd")).unwrap();
    assert_eq!((c.len(), c.width, c.height), (397, 397, 1));
    // First and last data lines of the file; the normals and curvature are skipped.
    assert_point(&c.points[0], 0.0054215998, 0.11349, 0.040748999);
    assert_point(&c.points[396], -0.077930003, 0.17516001, -0.044399999);
    assert_eq!(c.viewpoint, nalgebra::Isometry3::identity());
    assert_eq!(c.count_finite(), 397);
    // The README: object about 0.15 x 0.15 x 0.11 m.
    let extent = |f: fn(&Point) -> f32| {
        let (lo, hi) = c
            .points
            .iter()
            .map(f)
            .fold((f32::MAX, f32::MIN), |(lo, hi), v| (lo.min(v), hi.max(v)));
        hi - lo
    };
    for e in [extent(|p| p.x), extent(|p| p.y), extent(|p| p.z)] {
        assert!(e > 0.05 && e < 0.2, "{e}");
    }
}

#[test]
fn bunny_v05_ascii_header() {
    let c = read_pcd(fixture("pcl_bunny/bun4.pcd")).unwrap();
    assert_eq!((c.len(), c.width, c.height), (361, 361, 1));
    assert_point(&c.points[0], 0.053026, 0.11349, 0.077131);
    assert_point(&c.points[4], 0.042443, 0.12161, 0.075045);
    assert_point(&c.points[360], -0.046917, 0.080411, 0.022365);
}

#[test]
fn pcl_written_binary_and_compressed_match_the_ascii_originals() {
    let ascii0 = read_pcd(fixture("pcl_bunny/bun0.pcd")).unwrap();
    let comp0 = read_pcd(fixture("pcl_bunny/bun0_pcl_binary_compressed.pcd")).unwrap();
    assert_eq!(comp0, ascii0);
    let ascii4 = read_pcd(fixture("pcl_bunny/bun4.pcd")).unwrap();
    let bin4 = read_pcd(fixture("pcl_bunny/bun4_pcl_binary.pcd")).unwrap();
    assert_eq!(bin4, ascii4);
}

#[test]
fn lidar_pair_binary_with_intensity() {
    // Counts from the README; values decoded independently from the raw bytes (16-byte
    // records, little-endian float32 x y z intensity).
    let target = read_pcd(fixture("lidar_pair/251370668.pcd")).unwrap();
    assert_eq!(
        (target.len(), target.width, target.height),
        (69_088, 69_088, 1)
    );
    assert_point(&target.points[0], 0.003_139_891_7, 2.570_035, -1.524_156_8);
    assert_point(
        &target.points[69_087],
        -0.004_370_204,
        1.926_106_5,
        0.362_898_1,
    );
    let source = read_pcd(fixture("lidar_pair/251371071.pcd")).unwrap();
    assert_eq!(source.len(), 69_792);
    assert_point(
        &source.points[1],
        0.004_110_641_3,
        2.616_913_3,
        -0.429_943_6,
    );
    assert_eq!(source.count_finite(), 69_792);
    // README: median range 3.8 m (3.814 m computed from the raw bytes; the README's "up to
    // ~15 m" is not right: 1 % of the points are beyond 31 m).
    let mut r: Vec<f32> = source.points.iter().map(|p| p.coords.norm()).collect();
    r.sort_by(f32::total_cmp);
    let median = r[r.len() / 2];
    assert!((median - 3.814).abs() < 1e-3, "median range {median}");
}

#[test]
fn read_into_reuses_the_buffer() {
    let mut reader = PcdReader::new();
    let mut cloud = PointCloud::new();
    reader
        .read_into(fixture("lidar_pair/251371071.pcd"), &mut cloud)
        .unwrap();
    let ptr = cloud.points.as_ptr();
    reader
        .read_into(fixture("lidar_pair/251370668.pcd"), &mut cloud)
        .unwrap();
    assert_eq!(cloud.len(), 69_088);
    assert_eq!(
        cloud.points.as_ptr(),
        ptr,
        "the smaller second cloud reuses the allocation"
    );
    read_pcd_into(fixture("pcl_bunny/bun4.pcd"), &mut cloud).unwrap();
    assert_eq!(cloud.len(), 361);
}

#[test]
fn pcl_written_organized_binary_compressed_with_nan() {
    let c = read_pcd(fixture(
        "pcl_written/organized_64x48_nan_binary_compressed.pcd",
    ))
    .unwrap();
    assert_eq!((c.width, c.height, c.len()), (64, 48, 3072));
    assert_eq!(c.viewpoint.translation.vector.x, 0.25);
    for (i, p) in c.points.iter().enumerate() {
        if i % 5 == 0 {
            assert!(p.x.is_nan() && p.y.is_nan() && p.z.is_nan(), "{i}");
        } else {
            let want = Point::new(
                (i % 64) as f32 * 0.01,
                (i / 64) as f32 * -0.02,
                1.0 + (i % 7) as f32 * 1e-3,
            );
            assert_eq!(*p, want, "point {i}");
        }
    }
}
