//! Which side of a thin map surface is free space.
//!
//! A map holds both faces of a thin structure (a 2 cm shelf board, a 4 cm table top, a side
//! panel), and a depth frame only ever sees the face turned towards the camera. With
//! unoriented PCA normals, a frame that is a board's thickness off matches its visible face
//! to the hidden one just as well: a neighbouring minimum a few centimetres from the truth.
//! Orienting the normals of such faces towards their free side lets registration drop
//! back-facing matches, the way a renderer culls back faces.
//!
//! The free side is found from the map alone: along the normal, one side reaches another,
//! parallel map surface within a few centimetres across an empty gap (the structure's other
//! face; a noisy surface's own points fill the gap), the other does not. Faces with other
//! surfaces on both sides within the probe range, and faces with nothing on either side
//! (walls, floors, thick furniture), stay unoriented and are matched as before.
//!
//! Limit: from points alone two stacked objects (a book on a thick box) look like one thick
//! structure, so the box top within a couple of centimetres of the book's edge is oriented
//! downwards and culled when seen from above: a thin rim, not the surface.

use super::MapIndex;

/// Probe distances along the normal, m: ratio 2, so that with the hit tolerance of half a
/// probe distance a parallel surface from 5 mm to 6 cm behind is found by one probe. Thin
/// structures only: farther parallel surfaces are separate objects more often than one
/// object's two faces (a monitor in front of a wall, seen from one side), and their faces are
/// not culled.
const PROBES: [f32; 3] = [0.01, 0.02, 0.04];

/// A probe hits a surface when a map point is closer to it than this fraction of the probe
/// distance (the point's own surface is exactly the probe distance away), or than the map's
/// local point spacing if that is larger (the other face's samples need not lie right
/// behind this one), but never closer than [`MAX_HIT_FRACTION`].
const HIT_FRACTION: f32 = 0.5;
const MAX_HIT_FRACTION: f32 = 0.8;

/// Halfway to a hit, the nearest map point must be farther than this fraction of the probe
/// distance (an empty gap between the faces would leave it at 0.5).
const GAP_FRACTION: f32 = 0.35;

/// Normals at least this parallel (|cos|) count as the same structure's other face; corners
/// (a floor meeting a wall) do not.
const PARALLEL_COS: f32 = 0.8;

/// Orients the normals of thin structures' faces towards their free side; returns, per map
/// point, whether its normal is oriented and a point of the structure's other face
/// ([`NO_PARTNER`] if not oriented).
///
/// Two passes: each point's own verdict (which side is blocked), then a vote of its
/// coplanar graph neighbours. A real face gives the same verdict all over; depth noise and a
/// sensor's quantization layers (a real frame 3 m away is terraced in 2.6 cm steps) give
/// scattered ones, and those points stay unoriented (on a real single view with nothing thin
/// in it, such as the TUM frame of tests/real_pairs.rs, the per-point verdicts alone oriented
/// many points and cost inliers; with the vote few remain).
pub(super) fn orient_thin_faces(index: &mut MapIndex) -> (Vec<bool>, Vec<u32>) {
    let len = index.points.len();
    if index.grid.is_none() {
        return (vec![false; len], vec![NO_PARTNER; len]);
    }
    // +1: free along the stored normal, -1: free against it, 0: no verdict; and the point
    // of the other face that blocks the other side.
    let (free_side, mut partner): (Vec<i8>, Vec<u32>) = (0..len)
        .map(|i| {
            if !index.normal_ok[i] {
                return (0, NO_PARTNER);
            }
            let n = index.normals[i];
            match (blocked(index, i, n, 1.0), blocked(index, i, n, -1.0)) {
                (Some(j), None) => (-1, j as u32),
                (None, Some(j)) => (1, j as u32),
                _ => (0, NO_PARTNER),
            }
        })
        .unzip();
    let mut oriented = vec![false; len];
    for i in 0..len {
        if free_side[i] == 0 {
            continue;
        }
        let (p, n) = (index.points[i], index.normals[i]);
        let free = |j: usize| {
            let m = index.normals[j];
            free_side[j] as f32 * (n[0] * m[0] + n[1] * m[1] + n[2] * m[2])
        };
        let (mut same, mut face) = (0, 0);
        for &j in &index.graph[i] {
            let j = j as usize;
            let q = index.points[j];
            let along = (0..3).map(|a| (q[a] - p[a]) * n[a]).sum::<f32>();
            let dist = (0..3).map(|a| (q[a] - p[a]).powi(2)).sum::<f32>().sqrt();
            // Neighbours on this face (not across the structure, not the padding self-links).
            if j == i || along.abs() > 0.3 * dist {
                continue;
            }
            face += 1;
            if free(j) * free_side[i] as f32 > 0.0 {
                same += 1;
            }
        }
        if face >= MIN_FACE_NEIGHBOURS && same * 2 > face {
            oriented[i] = true;
        }
    }
    for i in 0..len {
        if !oriented[i] {
            partner[i] = NO_PARTNER;
        } else if free_side[i] < 0 {
            let n = index.normals[i];
            index.normals[i] = [-n[0], -n[1], -n[2]];
        }
    }
    (oriented, partner)
}

/// No other face recorded.
pub(crate) const NO_PARTNER: u32 = u32::MAX;

/// Coplanar graph neighbours needed for the vote, of which a majority must agree.
const MIN_FACE_NEIGHBOURS: usize = 3;

/// A point of a parallel map surface behind point `i` along `sign * n` within the probe
/// range, if there is one.
fn blocked(index: &MapIndex, i: usize, n: [f32; 3], sign: f32) -> Option<usize> {
    let p = index.points[i];
    // The nearest other map point (first graph link) gives the local spacing.
    let nearest = index.points[index.graph[i][0] as usize];
    let spacing = ((0..3).map(|a| (nearest[a] - p[a]).powi(2)).sum::<f32>()).sqrt();
    // Faces closer than the map's own spacing are not resolved by it.
    PROBES
        .iter()
        .filter(|&&s| s >= 0.9 * spacing)
        .find_map(|&s| {
            let hit = (HIT_FRACTION * s).max(spacing).min(MAX_HIT_FRACTION * s);
            let d = sign * s;
            let q = [p[0] + d * n[0], p[1] + d * n[1], p[2] + d * n[2]];
            let (j, d2) = index.nearest_coarse(&q)?;
            let m = index.normals[j];
            let cos = (n[0] * m[0] + n[1] * m[1] + n[2] * m[2]).abs();
            let hit = j != i && d2 < hit * hit && index.normal_ok[j] && cos > PARALLEL_COS;
            // Two faces enclose an empty gap; a noisy surface's points fill it.
            let gap = || {
                let h = 0.5 * d;
                let mid = [p[0] + h * n[0], p[1] + h * n[1], p[2] + h * n[2]];
                index
                    .nearest_fast(&mid)
                    .is_none_or(|(_, m2)| m2 > (GAP_FRACTION * s).powi(2))
            };
            (hit && gap()).then_some(j)
        })
}

#[cfg(test)]
mod tests {
    use crate::map_index::{MapIndex, MapIndexParams};
    use maploc_geom::{Point, PointCloud};

    /// A horizontal square `size` m wide at height `z`, sampled every 2 cm, with a little
    /// deterministic noise along z.
    fn square(z: f32, size: f32, noise: f32, out: &mut Vec<Point>) {
        let n = (size / 0.02) as i32;
        for i in 0..=n {
            for j in 0..=n {
                let wobble = noise * (((i * 7 + j * 13) % 5) as f32 / 2.0 - 1.0);
                out.push(Point::new(i as f32 * 0.02, j as f32 * 0.02, z + wobble));
            }
        }
    }

    fn index(points: Vec<Point>) -> MapIndex {
        MapIndex::build(&PointCloud::from_points(points), &MapIndexParams::default()).unwrap()
    }

    /// Whether the oriented points near the middle of the square at height `z` face `up`.
    fn oriented_near(map: &MapIndex, z: f32) -> (usize, usize, usize) {
        let (mut up, mut down, mut none) = (0, 0, 0);
        for i in 0..map.len() {
            let p = map.point(i);
            if (p[2] - z).abs() > 0.005
                || !(0.2..0.6).contains(&p[0])
                || !(0.2..0.6).contains(&p[1])
            {
                continue;
            }
            match (map.is_oriented(i), map.normal(i).0[2] > 0.0) {
                (true, true) => up += 1,
                (true, false) => down += 1,
                (false, _) => none += 1,
            }
        }
        (up, down, none)
    }

    #[test]
    fn a_thin_boards_faces_point_away_from_each_other() {
        // A 4 cm table top (top at 1.04 m, bottom at 1.0 m), 0.8 m square, sampled every 2 cm:
        // each point's nearest neighbours include one of the other face.
        let mut pts = Vec::new();
        square(1.04, 0.8, 0.0, &mut pts);
        square(1.0, 0.8, 0.0, &mut pts);
        let map = index(pts);
        let (up, down, none) = oriented_near(&map, 1.04);
        assert!(
            up > 0 && down == 0 && none == 0,
            "top: {up} up, {down} down, {none} unoriented"
        );
        let (up, down, none) = oriented_near(&map, 1.0);
        assert!(
            down > 0 && up == 0 && none == 0,
            "bottom: {up} up, {down} down, {none} unoriented"
        );
        // A frame point slid 3 cm into the table top, seen from above: its nearest map point
        // is on the hidden bottom face; the visible match is the top face right above it.
        let above = [0.4, 0.4, 2.0];
        let q = [0.41, 0.39, 1.01];
        let (j, _) = map.nearest_exact(&q);
        assert!(map.point(j)[2] < 1.02, "nearest {:?}", map.point(j));
        let v = map.visible(j, &q, &above).expect("the top face is visible");
        let top = map.point(v);
        assert!(
            (top[2] - 1.04).abs() < 1e-6
                && (top[0] - 0.41).abs() < 0.011
                && (top[1] - 0.39).abs() < 0.011,
            "visible match {top:?}"
        );
        // From below the bottom face is the visible one.
        assert_eq!(map.visible(j, &q, &[0.4, 0.4, 0.0]), Some(j));
        // Seen from above, the top faces the sensor and the bottom does not.
        for i in 0..map.len() {
            let p = map.point(i);
            if (0.2..0.6).contains(&p[0]) && (0.2..0.6).contains(&p[1]) {
                assert_eq!(map.faces(i, &above), p[2] > 1.02, "point {p:?}");
            }
        }
    }

    #[test]
    fn a_2_cm_board_sampled_every_2_cm_has_planar_normals_on_both_faces() {
        // Each point's 2 cm neighbours include the one across the board: the first plane
        // fit fails, the refit on its own face does not.
        let mut pts = Vec::new();
        square(1.02, 0.8, 0.0, &mut pts);
        square(1.0, 0.8, 0.0, &mut pts);
        let map = index(pts);
        let interior = (0..map.len()).filter(|&i| {
            let p = map.point(i);
            (0.1..0.7).contains(&p[0]) && (0.1..0.7).contains(&p[1])
        });
        for i in interior {
            let (n, ok) = map.normal(i);
            assert!(
                ok && n[2].abs() > 0.999,
                "point {:?}: {n:?} {ok}",
                map.point(i)
            );
        }
    }

    #[test]
    fn separate_or_noisy_surfaces_stay_unoriented() {
        // A board 12 cm above another surface (a monitor in front of a wall): separate objects.
        let mut pts = Vec::new();
        square(1.12, 0.8, 0.0, &mut pts);
        square(1.0, 0.8, 0.0, &mut pts);
        let map = index(pts);
        assert_eq!(map.oriented_count(), 0);
        // One surface with +-4 mm of noise: its own points never make it two faces.
        let mut pts = Vec::new();
        square(1.0, 0.8, 0.004, &mut pts);
        let map = index(pts);
        assert_eq!(map.oriented_count(), 0);
        // Without a grid there is no orientation: everything is matched as before.
        let mut pts = Vec::new();
        square(1.02, 0.8, 0.0, &mut pts);
        square(1.0, 0.8, 0.0, &mut pts);
        let map = MapIndex::build(
            &PointCloud::from_points(pts),
            &MapIndexParams {
                grid: None,
                ..MapIndexParams::default()
            },
        )
        .unwrap();
        assert_eq!(map.oriented_count(), 0);
        assert!((0..map.len()).all(|i| map.faces(i, &[0.0, 0.0, -5.0])));
    }
}
