//! The index kept beside a prepared map: what [`MapIndex::build`] derives from the points
//! (normals, the neighbour graph, thin-face orientation, the nearest-point grid) as bytes, so
//! a start loads it instead of computing it. Pure: bytes in, bytes out; the caller owns the
//! file.
//!
//! The points themselves are not stored: [`MapIndex::decode`] takes them from the map it is
//! given and accepts the bytes only if they were derived from exactly those points (count and
//! fingerprint), with the same parameters, by the same [`FORMAT`] of the build; a checksum
//! over the payload catches a damaged file, and every stored index is range-checked, so bad
//! bytes give an error, never a wrong answer or a panic. The k-d tree is rebuilt from the
//! points ([`PointTree`], about a third of a load; a caller can build it on another thread
//! while [`StoredIndex::decode`] runs).
//!
//! Layout (little-endian): magic `MAPLOCIX`, format u32, the parameters (length-prefixed
//! text), finite points u64, points fingerprint u64, dropped non-finite u64, normal stats
//! 4 x u64, then normals 3n f32, normal_ok n u8, oriented n u8, partner n u32, graph
//! [`GRAPH_K`]n u32, grid (flag u8; origin 3 f32, cell f32, dims 3 u64, cells u32 each),
//! and a checksum u64 of everything before it.

use kiddo::ImmutableKdTree;
use maploc_geom::cloud::is_finite;
use maploc_geom::PointCloud;

use super::{facing, MapIndex, MapIndexParams, NormalStats, GRAPH_K};
use crate::grid::NearestGrid;

/// Version of what `build` derives; bump it whenever the build's output changes, so an
/// index written before is reported stale instead of trusted.
pub const FORMAT: u32 = 1;
const MAGIC: &[u8; 8] = b"MAPLOCIX";

/// Why stored bytes were not used.
#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum StoredIndexError {
    #[error("not a maploc map index")]
    NotAnIndex,
    /// Built by another format, with other parameters, or from other points.
    #[error("stale: {0}")]
    Stale(String),
    #[error("damaged: {0}")]
    Damaged(String),
}

/// A 64-bit fingerprint of points as the index uses them (finite points, in order).
pub fn points_fingerprint(points: &[[f32; 3]]) -> u64 {
    let mut h = Hash::new();
    for p in points {
        h.word(u64::from(p[0].to_bits()) | (u64::from(p[1].to_bits()) << 32));
        h.word(u64::from(p[2].to_bits()));
    }
    h.word(points.len() as u64);
    h.finish()
}

/// The finite points of `map`, as `build` indexes them.
pub(super) fn finite_points(map: &PointCloud) -> Vec<[f32; 3]> {
    map.points
        .iter()
        .filter(|p| is_finite(p))
        .map(|p| [p.x, p.y, p.z])
        .collect()
}

/// FxHash-style mixing over 64-bit words: fast (the payload is ~100 MB for 1M points) and
/// enough to notice damage and changed points; not a defence against a crafted file.
struct Hash(u64);

impl Hash {
    fn new() -> Self {
        Hash(0xcbf2_9ce4_8422_2325)
    }
    #[inline]
    fn word(&mut self, w: u64) {
        self.0 = (self.0.rotate_left(5) ^ w).wrapping_mul(0x517c_c1b7_2722_0a95);
    }
    fn bytes(&mut self, b: &[u8]) {
        // Four independent lanes, folded at the end: one chain of multiplies would wait on
        // each multiply's latency.
        let mut lanes = [
            Hash(self.0),
            Hash(!self.0),
            Hash(self.0 ^ 1),
            Hash(self.0 ^ 2),
        ];
        let mut blocks = b.chunks_exact(32);
        for c in &mut blocks {
            for (lane, w) in lanes.iter_mut().zip(c.chunks_exact(8)) {
                let mut x = [0u8; 8];
                x.copy_from_slice(w);
                lane.word(u64::from_le_bytes(x));
            }
        }
        for lane in lanes {
            self.word(lane.0);
        }
        let mut chunks = blocks.remainder().chunks_exact(8);
        for c in &mut chunks {
            let mut w = [0u8; 8];
            w.copy_from_slice(c);
            self.word(u64::from_le_bytes(w));
        }
        let rest = chunks.remainder();
        let mut w = [0u8; 8];
        w[..rest.len()].copy_from_slice(rest);
        self.word(u64::from_le_bytes(w) ^ ((rest.len() as u64) << 56));
    }
    fn finish(&self) -> u64 {
        self.0
    }
}

fn params_text(p: &MapIndexParams) -> String {
    // Debug prints f32 exactly (shortest round trip), so equal text = equal parameters.
    format!("{p:?}")
}

impl MapIndex {
    /// The derived parts of this index as bytes (see the module docs); `params` must be the
    /// ones it was built with.
    pub fn encode(&self, params: &MapIndexParams) -> Vec<u8> {
        let n = self.points.len();
        let grid_cells = self.grid.as_ref().map_or(0, |g| g.nearest.len());
        let mut w = Vec::with_capacity(128 + n * (12 + 2 + 4 + 4 * GRAPH_K) + 4 * grid_cells);
        w.extend_from_slice(MAGIC);
        w.extend_from_slice(&FORMAT.to_le_bytes());
        let text = params_text(params);
        w.extend_from_slice(&(text.len() as u32).to_le_bytes());
        w.extend_from_slice(text.as_bytes());
        for v in [
            n as u64,
            points_fingerprint(&self.points),
            self.dropped_non_finite as u64,
            self.stats.good as u64,
            self.stats.too_few_neighbours as u64,
            self.stats.collinear as u64,
            self.stats.not_planar as u64,
        ] {
            w.extend_from_slice(&v.to_le_bytes());
        }
        for nrm in &self.normals {
            for c in nrm {
                w.extend_from_slice(&c.to_le_bytes());
            }
        }
        w.extend(self.normal_ok.iter().map(|&b| u8::from(b)));
        w.extend(self.oriented.iter().map(|&b| u8::from(b)));
        for p in &self.partner {
            w.extend_from_slice(&p.to_le_bytes());
        }
        for links in &self.graph {
            for j in links {
                w.extend_from_slice(&j.to_le_bytes());
            }
        }
        match &self.grid {
            None => w.push(0),
            Some(g) => {
                w.push(1);
                for c in g.origin {
                    w.extend_from_slice(&c.to_le_bytes());
                }
                w.extend_from_slice(&g.cell.to_le_bytes());
                for d in g.dims {
                    w.extend_from_slice(&(d as u64).to_le_bytes());
                }
                for c in &g.nearest {
                    w.extend_from_slice(&c.to_le_bytes());
                }
            }
        }
        let mut h = Hash::new();
        h.bytes(&w);
        w.extend_from_slice(&h.finish().to_le_bytes());
        w
    }

    /// The index of `map` from bytes [`MapIndex::encode`] wrote for the same points and
    /// `params`; otherwise why not.
    pub fn decode(
        bytes: &[u8],
        map: &PointCloud,
        params: &MapIndexParams,
    ) -> Result<MapIndex, StoredIndexError> {
        Ok(StoredIndex::decode(bytes, map, params)?.with_tree(PointTree::of(map)))
    }
}

/// The k-d tree over a map's finite points: the part of the index that is rebuilt rather
/// than stored. Built apart from [`StoredIndex::decode`] so a caller may build it on
/// another thread meanwhile.
pub struct PointTree {
    fingerprint: u64,
    tree: ImmutableKdTree<f32, 3>,
}

impl PointTree {
    pub fn of(map: &PointCloud) -> PointTree {
        let points = finite_points(map);
        PointTree {
            fingerprint: points_fingerprint(&points),
            tree: ImmutableKdTree::new_from_slice(&points),
        }
    }
}

/// A decoded and checked index without its k-d tree, and its points' fingerprint.
pub struct StoredIndex(MapIndex, u64);

impl StoredIndex {
    /// The index with `tree`, which must be [`PointTree::of`] the same map (it is rebuilt
    /// here if it is not).
    pub fn with_tree(self, tree: PointTree) -> MapIndex {
        let mut index = self.0;
        index.tree = if tree.fingerprint == self.1 {
            tree.tree
        } else {
            ImmutableKdTree::new_from_slice(&index.points)
        };
        index
    }

    /// Checks and decodes what [`MapIndex::encode`] wrote (see the module docs).
    pub fn decode(
        bytes: &[u8],
        map: &PointCloud,
        params: &MapIndexParams,
    ) -> Result<StoredIndex, StoredIndexError> {
        let stale = |m: String| Err(StoredIndexError::Stale(m));
        if bytes.len() < MAGIC.len() + 4 || &bytes[..MAGIC.len()] != MAGIC {
            return Err(StoredIndexError::NotAnIndex);
        }
        let mut r = Reader {
            b: bytes,
            pos: MAGIC.len(),
        };
        let format = r.u32()?;
        if format != FORMAT {
            return stale(format!(
                "index format {format}, this maploc builds {FORMAT}"
            ));
        }
        let (body, sum) = bytes.split_at(bytes.len().saturating_sub(8));
        let mut h = Hash::new();
        h.bytes(body);
        if sum.len() != 8 || h.finish().to_le_bytes() != sum {
            return Err(StoredIndexError::Damaged("checksum mismatch".into()));
        }
        r.b = body;
        let text_len = r.u32()? as usize;
        let text = r.take(text_len)?;
        if text != params_text(params).as_bytes() {
            return stale(format!(
                "built with other parameters ({})",
                String::from_utf8_lossy(text)
            ));
        }
        let points = finite_points(map);
        let n = r.u64()? as usize;
        let fingerprint = r.u64()?;
        if n != points.len() {
            return stale(format!(
                "built on {n} points, the map has {} finite points",
                points.len()
            ));
        }
        if fingerprint != points_fingerprint(&points) {
            return stale("built on other points (the map changed)".into());
        }
        let dropped_non_finite = r.u64()? as usize;
        let mut stat = [0usize; 4];
        for s in &mut stat {
            *s = r.u64()? as usize;
        }
        let stats = NormalStats {
            good: stat[0],
            too_few_neighbours: stat[1],
            collinear: stat[2],
            not_planar: stat[3],
        };
        let flat = r.f32s(3 * n)?;
        let normals = flat.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let normal_ok = r.bools(n)?;
        let oriented = r.bools(n)?;
        let partner = r.u32s(n)?;
        if partner
            .iter()
            .any(|&p| p != facing::NO_PARTNER && p as usize >= n)
        {
            return Err(StoredIndexError::Damaged("a partner out of range".into()));
        }
        let flat = r.u32s(GRAPH_K * n)?;
        if flat.iter().any(|&j| j as usize >= n) {
            return Err(StoredIndexError::Damaged(
                "a graph link out of range".into(),
            ));
        }
        let graph = flat
            .chunks_exact(GRAPH_K)
            .map(|c| {
                let mut l = [0u32; GRAPH_K];
                l.copy_from_slice(c);
                l
            })
            .collect();
        let grid = match r.take(1)?[0] {
            0 => None,
            1 => {
                let o = r.f32s(3)?;
                let cell = r.f32()?;
                let dims = [r.u64()? as usize, r.u64()? as usize, r.u64()? as usize];
                let cells = dims
                    .iter()
                    .try_fold(1usize, |a, &d| a.checked_mul(d))
                    .filter(|&c| c <= r.b.len() / 4 && cell > 0.0 && cell.is_finite())
                    .ok_or_else(|| StoredIndexError::Damaged("grid dimensions".into()))?;
                let nearest = r.u32s(cells)?;
                if nearest
                    .iter()
                    .any(|&j| j != crate::grid::NONE && j as usize >= n)
                {
                    return Err(StoredIndexError::Damaged("a grid cell out of range".into()));
                }
                Some(NearestGrid::from_parts(
                    [o[0], o[1], o[2]],
                    cell,
                    dims,
                    nearest,
                ))
            }
            _ => return Err(StoredIndexError::Damaged("grid flag".into())),
        };
        if r.pos != r.b.len() {
            return Err(StoredIndexError::Damaged("trailing bytes".into()));
        }
        Ok(StoredIndex(
            MapIndex {
                points,
                normals,
                normal_ok,
                oriented,
                partner,
                // Replaced by `with_tree`.
                tree: ImmutableKdTree::new_from_slice(&[]),
                grid,
                graph,
                stats,
                dropped_non_finite,
            },
            fingerprint,
        ))
    }
}

struct Reader<'a> {
    b: &'a [u8],
    pos: usize,
}

impl<'a> Reader<'a> {
    fn take(&mut self, len: usize) -> Result<&'a [u8], StoredIndexError> {
        let end = self
            .pos
            .checked_add(len)
            .filter(|&e| e <= self.b.len())
            .ok_or_else(|| StoredIndexError::Damaged("truncated".into()))?;
        let s = &self.b[self.pos..end];
        self.pos = end;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, StoredIndexError> {
        Ok(self.u32s(1)?[0])
    }
    fn u64(&mut self) -> Result<u64, StoredIndexError> {
        let mut w = [0u8; 8];
        w.copy_from_slice(self.take(8)?);
        Ok(u64::from_le_bytes(w))
    }
    fn f32(&mut self) -> Result<f32, StoredIndexError> {
        Ok(self.f32s(1)?[0])
    }
    fn u32s(&mut self, n: usize) -> Result<Vec<u32>, StoredIndexError> {
        let len = n
            .checked_mul(4)
            .ok_or_else(|| StoredIndexError::Damaged("length".into()))?;
        Ok(self
            .take(len)?
            .chunks_exact(4)
            .map(|c| u32::from_le_bytes([c[0], c[1], c[2], c[3]]))
            .collect())
    }
    fn f32s(&mut self, n: usize) -> Result<Vec<f32>, StoredIndexError> {
        Ok(self.u32s(n)?.into_iter().map(f32::from_bits).collect())
    }
    fn bools(&mut self, n: usize) -> Result<Vec<bool>, StoredIndexError> {
        let b = self.take(n)?;
        if b.iter().any(|&x| x > 1) {
            return Err(StoredIndexError::Damaged(
                "a flag that is not 0 or 1".into(),
            ));
        }
        Ok(b.iter().map(|&x| x == 1).collect())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::cloud::Point;

    /// A floor and a wall, a 4 cm table top (its faces get oriented), a NaN and a stray
    /// point, sampled every 2 cm.
    fn map() -> PointCloud {
        let mut pts = Vec::new();
        for i in 0..60 {
            for j in 0..50 {
                let (u, v) = (i as f32 * 0.02, j as f32 * 0.02);
                pts.push(Point::new(u, v, 0.0));
                pts.push(Point::new(u, 0.0, v));
            }
        }
        for i in 0..=40 {
            for j in 0..=40 {
                let (u, v) = (0.2 + i as f32 * 0.02, 0.1 + j as f32 * 0.02);
                pts.push(Point::new(u, v, 0.74));
                pts.push(Point::new(u, v, 0.7));
            }
        }
        pts.push(Point::new(f32::NAN, 0.0, 0.0));
        pts.push(Point::new(3.0, 3.0, 3.0));
        PointCloud::from_points(pts)
    }

    fn same(a: &MapIndex, b: &MapIndex) {
        assert_eq!(a.points, b.points);
        assert_eq!(a.normals, b.normals);
        assert_eq!(a.normal_ok, b.normal_ok);
        assert_eq!(a.oriented, b.oriented);
        assert_eq!(a.partner, b.partner);
        assert_eq!(a.graph, b.graph);
        assert_eq!(a.stats, b.stats);
        assert_eq!(a.dropped_non_finite, b.dropped_non_finite);
        assert_eq!(a.grid.is_some(), b.grid.is_some());
    }

    #[test]
    fn a_decoded_index_answers_every_query_as_the_built_one() {
        let m = map();
        for params in [
            MapIndexParams::default(),
            MapIndexParams {
                grid: None,
                ..MapIndexParams::default()
            },
        ] {
            let built = MapIndex::build(&m, &params).unwrap();
            let bytes = built.encode(&params);
            let loaded = MapIndex::decode(&bytes, &m, &params).unwrap();
            same(&built, &loaded);
            // (Orientation needs the grid.)
            assert_eq!(
                built.oriented_count() > 0,
                params.grid.is_some(),
                "the table top's faces are oriented"
            );
            // Queries on and around the map, each kind of search.
            let sensor = [0.5, 1.5, 0.6];
            for k in 0..2000 {
                let f = k as f32;
                let q = [
                    (f * 0.37).sin() * 1.4 + 0.6,
                    (f * 0.11).cos() * 0.9 + 0.4,
                    (f * 0.23).sin() * 0.5 + 0.5,
                ];
                let (ja, da) = built.nearest_exact(&q);
                assert_eq!((ja, da), loaded.nearest_exact(&q), "query {q:?}");
                assert_eq!(built.nearest_fast(&q), loaded.nearest_fast(&q));
                assert_eq!(built.nearest_coarse(&q), loaded.nearest_coarse(&q));
                assert_eq!(
                    built.visible(ja, &q, &sensor),
                    loaded.visible(ja, &q, &sensor)
                );
                assert_eq!(built.normal(ja), loaded.normal(ja));
            }
        }
    }

    #[test]
    fn a_tree_of_another_map_is_not_used() {
        let m = map();
        let params = MapIndexParams::default();
        let built = MapIndex::build(&m, &params).unwrap();
        let bytes = built.encode(&params);
        let mut other = m.clone();
        other.points.truncate(100);
        let stored = StoredIndex::decode(&bytes, &m, &params).unwrap();
        let index = stored.with_tree(PointTree::of(&other));
        for q in [[0.3f32, 0.2, 0.01], [1.0, 0.9, 0.75], [2.0, 2.0, 2.0]] {
            assert_eq!(index.nearest_exact(&q), built.nearest_exact(&q));
        }
    }

    #[test]
    fn other_points_parameters_or_format_are_stale_and_damage_is_caught() {
        let m = map();
        let params = MapIndexParams::default();
        let bytes = MapIndex::build(&m, &params).unwrap().encode(&params);
        let stale = |r: Result<MapIndex, StoredIndexError>, says: &str| match r {
            Err(StoredIndexError::Stale(s)) => assert!(s.contains(says), "{s}"),
            Err(e) => panic!("{e}"),
            Ok(_) => panic!("accepted"),
        };
        // One point moved by a micrometre: same count, other fingerprint.
        let mut moved = m.clone();
        moved.points[100].x += 1e-6;
        stale(MapIndex::decode(&bytes, &moved, &params), "other points");
        let mut fewer = m.clone();
        fewer.points.pop();
        stale(MapIndex::decode(&bytes, &fewer, &params), "finite points");
        let other = MapIndexParams {
            normal_radius_m: 0.2,
            ..params
        };
        stale(MapIndex::decode(&bytes, &m, &other), "other parameters");
        let mut old = bytes.clone();
        old[8..12].copy_from_slice(&(FORMAT + 1).to_le_bytes());
        stale(MapIndex::decode(&old, &m, &params), "index format");
        // A flipped bit anywhere in the payload, a cut file, not an index at all.
        for at in [20, bytes.len() / 2, bytes.len() - 9] {
            let mut bad = bytes.clone();
            bad[at] ^= 0x10;
            assert!(matches!(
                MapIndex::decode(&bad, &m, &params),
                Err(StoredIndexError::Damaged(_))
            ));
        }
        assert!(matches!(
            MapIndex::decode(&bytes[..bytes.len() / 3], &m, &params),
            Err(StoredIndexError::Damaged(_))
        ));
        assert_eq!(
            MapIndex::decode(b"# PCD v0.7", &m, &params).err(),
            Some(StoredIndexError::NotAnIndex)
        );
    }
}
