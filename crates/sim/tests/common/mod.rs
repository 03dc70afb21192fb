//! Shared by the simulator's integration tests.
#![allow(dead_code)]

use std::collections::HashMap;

use maploc_geom::PointCloud;
use nalgebra::Vector3;

/// Brute-force-free nearest neighbour: a uniform hash grid over the map.
pub struct Grid {
    cell: f64,
    cells: HashMap<(i64, i64, i64), Vec<Vector3<f64>>>,
}

impl Grid {
    pub fn new(map: &PointCloud, cell: f64) -> Grid {
        let mut cells: HashMap<_, Vec<_>> = HashMap::new();
        for p in &map.points {
            let v = Vector3::new(p.x as f64, p.y as f64, p.z as f64);
            cells.entry(Self::key(cell, &v)).or_default().push(v);
        }
        Grid { cell, cells }
    }

    fn key(cell: f64, v: &Vector3<f64>) -> (i64, i64, i64) {
        (
            (v.x / cell).floor() as i64,
            (v.y / cell).floor() as i64,
            (v.z / cell).floor() as i64,
        )
    }

    /// Distance to the nearest map point, capped at one cell.
    pub fn nearest(&self, v: &Vector3<f64>) -> f64 {
        let (i, j, k) = Self::key(self.cell, v);
        let mut best = self.cell;
        for di in -1..=1 {
            for dj in -1..=1 {
                for dk in -1..=1 {
                    if let Some(ps) = self.cells.get(&(i + di, j + dj, k + dk)) {
                        for p in ps {
                            best = best.min((p - v).norm());
                        }
                    }
                }
            }
        }
        best
    }
}
