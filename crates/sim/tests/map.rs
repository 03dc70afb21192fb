//! The map side: ghosting, the tilted frame, and the corridor's degeneracy.

use std::collections::HashMap;

use maploc_geom::{cloud::is_finite, PointCloud, Pose};
use maploc_sim::{simulate, DepthNoise, Ghosting, SceneKind, SimConfig, SimOutput, TrajectoryKind};
use nalgebra::{Point3, Translation3, Vector3};

/// Nearest map point within one cell, by a uniform hash grid.
struct Grid {
    cell: f64,
    cells: HashMap<(i64, i64, i64), Vec<Vector3<f64>>>,
}

impl Grid {
    fn new(points: &[maploc_geom::Point], cell: f64) -> Grid {
        let mut cells: HashMap<_, Vec<_>> = HashMap::new();
        for p in points {
            let v = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
            cells.entry(key(cell, &v)).or_default().push(v);
        }
        Grid { cell, cells }
    }

    fn nearest(&self, v: &Vector3<f64>) -> f64 {
        let (i, j, k) = key(self.cell, v);
        let mut best = self.cell;
        for di in -1..=1 {
            for dj in -1..=1 {
                for dk in -1..=1 {
                    for p in self
                        .cells
                        .get(&(i + di, j + dj, k + dk))
                        .into_iter()
                        .flatten()
                    {
                        best = best.min((p - v).norm());
                    }
                }
            }
        }
        best
    }
}

fn key(cell: f64, v: &Vector3<f64>) -> (i64, i64, i64) {
    (
        (v.x / cell).floor() as i64,
        (v.y / cell).floor() as i64,
        (v.z / cell).floor() as i64,
    )
}

fn median(mut v: Vec<f64>) -> f64 {
    v.sort_by(|a, b| a.total_cmp(b));
    v[v.len() / 2]
}

fn quick(scene: SceneKind, trajectory: TrajectoryKind) -> SimConfig {
    let mut c = SimConfig {
        scene,
        ..SimConfig::small(trajectory, 1.0)
    };
    c.camera.rate_hz = 2.0;
    c.camera.noise = DepthNoise::off();
    c.map.noise_m = 0.0;
    c.map.spacing_m = 0.01;
    c
}

#[test]
fn ghosting_duplicates_surfaces_slightly_offset() {
    let mut cfg = quick(SceneKind::Room, TrajectoryKind::Hover);
    cfg.map.spacing_m = 0.03;
    let plain = simulate(&cfg).unwrap().map;
    cfg.map.ghosting = Some(Ghosting {
        fraction: 1.0,
        ..Ghosting::default()
    });
    let ghosted = simulate(&cfg).unwrap().map;
    let n = plain.len();
    assert_eq!(ghosted.len(), 2 * n);
    assert_eq!(&ghosted.points[..n], &plain.points[..]);
    let grid = Grid::new(&plain.points, 0.2);
    let d: Vec<f64> = ghosted.points[n..]
        .iter()
        .map(|p| grid.nearest(&Vector3::new(p.x as f64, p.y as f64, p.z as f64)))
        .collect();
    let m = median(d);
    // Offsets of 3 cm in a random direction plus 1 deg about each face's centre: the part
    // along the face normal is what separates the copies.
    assert!(m > 0.005 && m < 0.05, "ghost median distance {m}");
}

/// Median point-to-map distance of frame `f` placed with `t_map_imu * t_imu_cam`, and the
/// fraction of its points more than 2 cm off the map.
fn fit(out: &SimOutput, grid: &Grid, f: usize, t_map_imu: &Pose) -> (f64, f64) {
    let t = t_map_imu * out.config.t_imu_cam;
    let cloud: &PointCloud = &out.sequence.frames[f].cloud;
    let d: Vec<f64> = cloud
        .points
        .iter()
        .filter(|p| is_finite(p))
        .map(|p| grid.nearest(&(t * Point3::new(p.x as f64, p.y as f64, p.z as f64)).coords))
        .collect();
    let off = d.iter().filter(|&&x| x > 0.02).count() as f64 / d.len() as f64;
    (median(d), off)
}

fn true_pose(out: &SimOutput, f: usize) -> Pose {
    let tau = (out.frame_render_times[f].nanos() - out.clock_shift) as f64 * 1e-9;
    out.t_map_world * out.trajectory.pose(tau)
}

#[test]
fn the_corridor_cannot_tell_positions_along_its_axis() {
    let out = simulate(&quick(SceneKind::Corridor, TrajectoryKind::Thesis)).unwrap();
    let grid = Grid::new(&out.map.points, 0.2);
    let t = true_pose(&out, 0);
    let along = Translation3::new(0.3, 0.0, 0.0) * t;
    let across = Translation3::new(0.0, 0.15, 0.0) * t;
    let (m0, ma, mc) = (
        fit(&out, &grid, 0, &t),
        fit(&out, &grid, 0, &along),
        fit(&out, &grid, 0, &across),
    );
    // Every visible surface is parallel to the axis: a shift along it moves nothing off.
    assert!(
        m0.0 < 0.005 && ma.0 < 0.005 && ma.1 < 0.001,
        "true {m0:?}, along the axis {ma:?}"
    );
    assert!(mc.0 > 0.05, "shifted across {mc:?}");
}

#[test]
fn the_room_pins_every_direction() {
    let out = simulate(&quick(SceneKind::Room, TrajectoryKind::Thesis)).unwrap();
    let grid = Grid::new(&out.map.points, 0.2);
    let t = true_pose(&out, 0);
    for d in [Vector3::x(), Vector3::y(), Vector3::z()] {
        let shifted = Translation3::from(d * 0.1) * t;
        // Furniture edges and faces across the shift move off the map.
        let (m, off) = fit(&out, &grid, 0, &shifted);
        assert!(
            off > 0.05,
            "a 10 cm shift along {d:?} still fits: median {m}, {off} off"
        );
    }
}

#[test]
fn the_tilted_map_is_the_level_one_moved_by_t_map_world() {
    let mut cfg = quick(SceneKind::Room, TrajectoryKind::Hover);
    cfg.map.spacing_m = 0.1;
    let level = simulate(&cfg).unwrap();
    cfg.map_tilt = Some(maploc_sim::MapTilt::default());
    let tilted = simulate(&cfg).unwrap();
    let t = tilted.t_map_world;
    for (a, b) in level.map.points.iter().zip(&tilted.map.points) {
        let moved = t * Point3::new(a.x as f64, a.y as f64, a.z as f64);
        assert!((moved.coords - Vector3::new(b.x as f64, b.y as f64, b.z as f64)).norm() < 1e-5);
    }
    // The frames are the same: only the MAP frame changed.
    assert_eq!(
        level.sequence.frames[0].cloud.points.len(),
        tilted.sequence.frames[0].cloud.points.len()
    );
    let g = &tilted.sequence.ground_truth[0].pose;
    let expect = t * level.sequence.ground_truth[0].pose;
    assert!(maploc_geom::pose::pose_distance(g, &expect).0 < 1e-12);
}
