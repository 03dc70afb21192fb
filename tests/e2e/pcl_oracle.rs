//! maploc-cloud's filters against PCL 1.13 itself: outputs of `pcl_voxel_grid` and
//! `pcl_outlier_removal` generated once and committed in `tests/fixtures/pcl_oracle/` (see its
//! README for the exact commands). Same point count as PCL, and every point within 1e-5 m of
//! PCL's, in PCL's order.

use std::collections::HashSet;

use maploc_cloud::filters::{RadiusOutlierRemoval, StatisticalOutlierRemoval, VoxelGrid};
use maploc_e2e::fixture;
use maploc_formats::pcd::read_pcd;
use maploc_geom::PointCloud;

const TOL_M: f32 = 1e-5;

fn load(name: &str) -> PointCloud {
    let path = fixture(&format!("pcl_oracle/{name}"));
    read_pcd(&path).unwrap_or_else(|e| panic!("{}: {e}", path.display()))
}

/// Same count, and point i of ours within TOL_M of point i of PCL's.
fn assert_matches_pcl(ours: &PointCloud, pcl: &PointCloud, what: &str) {
    assert_eq!(
        ours.len(),
        pcl.len(),
        "{what}: point count differs from PCL"
    );
    let mut worst = 0.0f32;
    for (i, (a, b)) in ours.points.iter().zip(&pcl.points).enumerate() {
        let d = (a - b).norm();
        assert!(
            d <= TOL_M,
            "{what}: point {i} is {a:?}, PCL has {b:?} ({d} m apart)"
        );
        worst = worst.max(d);
    }
    eprintln!(
        "{what}: {} points, worst difference {worst:e} m",
        ours.len()
    );
}

fn voxel(input: &str, leaf: f32, expected: &str) {
    let mut out = PointCloud::new();
    VoxelGrid::new(leaf).apply(&load(input), &mut out);
    assert_matches_pcl(&out, &load(expected), expected);
}

#[test]
fn voxel_grid_matches_pcl_on_the_tum_frame() {
    for leaf in ["0.05", "0.025", "0.01"] {
        voxel(
            "tum_stride2.pcd",
            leaf.parse().unwrap(),
            &format!("tum_voxel_{leaf}.pcd"),
        );
    }
}

#[test]
fn voxel_grid_matches_pcl_on_the_millimetre_redwood_frame() {
    for leaf in ["0.05", "0.025", "0.01"] {
        voxel(
            "redwood0_stride2.pcd",
            leaf.parse().unwrap(),
            &format!("redwood0_voxel_{leaf}.pcd"),
        );
    }
}

#[test]
fn voxel_grid_matches_pcl_on_the_bunny() {
    voxel("bun0.pcd", 0.01, "bun0_voxel_0.01.pcd");
}

/// Occupied voxels when the index is computed in exact-ish f64 arithmetic (`floor(c / leaf)`),
/// which is what PCL does *not* do.
fn f64_voxel_count(cloud: &PointCloud, leaf: f64) -> usize {
    let idx = |c: f32| (c as f64 / leaf).floor() as i64;
    cloud
        .points
        .iter()
        .map(|p| (idx(p.x), idx(p.y), idx(p.z)))
        .collect::<HashSet<_>>()
        .len()
}

#[test]
fn float32_voxel_indices_are_what_makes_the_count_match() {
    // On the millimetre-quantized Redwood frame at 1 cm, f64 indices give a different count
    // from PCL's; our f32 indices give PCL's count (checked exactly above).
    let input = load("redwood0_stride2.pcd");
    let pcl = load("redwood0_voxel_0.01.pcd");
    let exact = f64_voxel_count(&input, 0.01);
    assert_ne!(
        exact,
        pcl.len(),
        "f64 indexing unexpectedly agrees with PCL"
    );
    let mut out = PointCloud::new();
    VoxelGrid::new(0.01).apply(&input, &mut out);
    assert_eq!(out.len(), pcl.len());
}

fn sor(input: &str, k: usize, mul: f64, expected: &str) {
    let mut out = PointCloud::new();
    StatisticalOutlierRemoval::new(k, mul).apply(&load(input), &mut out);
    assert_matches_pcl(&out, &load(expected), expected);
}

fn ror(input: &str, r: f32, n: usize, expected: &str) {
    let mut out = PointCloud::new();
    RadiusOutlierRemoval::new(r, n).apply(&load(input), &mut out);
    assert_matches_pcl(&out, &load(expected), expected);
}

#[test]
fn statistical_outlier_removal_matches_pcl() {
    sor("tum_voxel_0.025.pcd", 50, 3.0, "tum_v0.025_sor_50_3.pcd");
    sor("tum_voxel_0.025.pcd", 8, 1.0, "tum_v0.025_sor_8_1.pcd");
    sor("bun0.pcd", 8, 1.0, "bun0_sor_8_1.pcd");
}

#[test]
fn radius_outlier_removal_matches_pcl() {
    ror("tum_voxel_0.025.pcd", 0.06, 4, "tum_v0.025_ror_0.06_4.pcd");
    ror("tum_voxel_0.025.pcd", 0.03, 4, "tum_v0.025_ror_0.03_4.pcd");
    ror("tum_voxel_0.05.pcd", 0.06, 4, "tum_v0.05_ror_0.06_4.pcd");
    ror("bun0.pcd", 0.01, 3, "bun0_ror_0.01_3.pcd");
}
