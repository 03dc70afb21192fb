//! The map index kept beside a map: `<map>.index`, written by `map prepare`, `map build` and
//! `map index`, loaded by `run`, `replay` and `register` instead of indexing at every start
//! (1.5 s on a 1M-point map; a restart in flight has no pose meanwhile).
//!
//! It is trusted only when it was built from exactly the points loaded now (their count and
//! fingerprint, checked at every load), with the same index parameters and by this build's
//! format of the index (maploc_register::map_index::stored). A stale, damaged or unreadable
//! file is ignored with one warning and the index is built as without it; nothing is
//! written back (the map's folder may be read-only on the drone).

use std::io::Read;
use std::path::{Path, PathBuf};
use std::time::Instant;

use anyhow::Context;
use maploc_geom::PointCloud;
use maploc_register::map_index::stored::{PointTree, StoredIndex, StoredIndexError};
use maploc_register::{MapIndex, MapIndexParams};

/// `<map>.index` beside `map`.
pub fn index_path(map: &Path) -> PathBuf {
    let mut name = map.file_name().unwrap_or_default().to_os_string();
    name.push(".index");
    map.with_file_name(name)
}

/// Indexes the map file `map` as it reads back (so the stored index matches what a later
/// load sees, whatever the encoding rounded) and writes `<map>.index` atomically.
pub fn write_index(map: &Path, params: &MapIndexParams) -> anyhow::Result<(PathBuf, f64)> {
    let cloud = maploc_formats::pcd::read_pcd(map)
        .with_context(|| format!("reading back the map {}", map.display()))?;
    let t = Instant::now();
    let index = MapIndex::build(&cloud, params)
        .with_context(|| format!("indexing the map {}", map.display()))?;
    let secs = t.elapsed().as_secs_f64();
    let path = index_path(map);
    let tmp = path.with_extension("index.tmp");
    std::fs::write(&tmp, index.encode(params))
        .and_then(|()| std::fs::rename(&tmp, &path))
        .with_context(|| format!("writing the map index {}", path.display()))?;
    Ok((path, secs))
}

/// The stored index of `map` when there is one built from `cloud` with `params`. `None`
/// without a file; a file that cannot be used gives one warning saying why.
pub fn stored_index(map: &Path, cloud: &PointCloud, params: &MapIndexParams) -> Option<MapIndex> {
    let path = index_path(map);
    let mut file = match std::fs::File::open(&path) {
        Ok(f) => f,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return None,
        Err(e) => {
            warn(&path, &format!("unreadable ({e})"));
            return None;
        }
    };
    // The k-d tree is not stored: build it on another core while this one reads and checks
    // the file (a third of the load time each, on a 1M-point map).
    let (tree, decoded) = std::thread::scope(|s| {
        let tree = s.spawn(|| PointTree::of(cloud));
        let mut bytes = Vec::new();
        let decoded = match file.read_to_end(&mut bytes) {
            Ok(_) => StoredIndex::decode(&bytes, cloud, params).map_err(|e| match e {
                StoredIndexError::NotAnIndex => "not a maploc map index".to_owned(),
                other => other.to_string(),
            }),
            Err(e) => Err(format!("unreadable ({e})")),
        };
        (tree.join(), decoded)
    });
    match (tree, decoded) {
        (Ok(tree), Ok(stored)) => Some(stored.with_tree(tree)),
        (Err(_), Ok(_)) => {
            warn(&path, "not used (building its k-d tree failed)");
            None
        }
        (_, Err(why)) => {
            warn(&path, &why);
            None
        }
    }
}

fn warn(path: &Path, why: &str) {
    let map = path.with_extension("");
    tracing::warn!("map index {}: {why}", path.display());
    eprintln!(
        "warning: the map index {} is {why}; indexing the map instead (`maploc map index {}` \
         writes a fresh one)",
        path.display(),
        map.display()
    );
}

/// The index of `cloud` (read from `map`): the stored one when it matches, else built now.
/// Says which and how long it took on stderr.
pub fn index_map(
    map: Option<&Path>,
    cloud: &PointCloud,
    params: &MapIndexParams,
    who: &str,
) -> anyhow::Result<MapIndex> {
    let t = Instant::now();
    if let Some(index) = map.and_then(|m| stored_index(m, cloud, params)) {
        eprintln!(
            "{who}: map of {} points, index loaded from {} in {:.2} s",
            cloud.len(),
            index_path(map.unwrap_or(Path::new(""))).display(),
            t.elapsed().as_secs_f64()
        );
        return Ok(index);
    }
    let index = MapIndex::build(cloud, params).context("indexing the map")?;
    eprintln!(
        "{who}: map of {} points indexed in {:.2} s",
        cloud.len(),
        t.elapsed().as_secs_f64()
    );
    Ok(index)
}

#[cfg(test)]
mod tests {
    use super::*;
    use maploc_geom::Point;

    fn plane_map(dir: &Path) -> PathBuf {
        let pts = (0..40)
            .flat_map(|i| {
                (0..40).flat_map(move |j| {
                    let (u, v) = (i as f32 * 0.02, j as f32 * 0.02);
                    [Point::new(u, v, 0.0), Point::new(u, 0.0, v)]
                })
            })
            .collect();
        let path = dir.join("map.pcd");
        maploc_formats::pcd::write_pcd(
            &path,
            &PointCloud::from_points(pts),
            maploc_formats::pcd::Encoding::Ascii,
        )
        .unwrap();
        path
    }

    #[test]
    fn the_written_index_is_used_and_a_stale_or_damaged_one_is_not() {
        let dir = tempfile::tempdir().unwrap();
        let map = plane_map(dir.path());
        let params = MapIndexParams::default();
        assert!(
            stored_index(&map, &PointCloud::new(), &params).is_none(),
            "none yet"
        );
        let (path, _) = write_index(&map, &params).unwrap();
        assert_eq!(path, dir.path().join("map.pcd.index"));
        // Built on the ascii file as it reads back, so it matches that.
        let cloud = maploc_formats::pcd::read_pcd(&map).unwrap();
        let loaded = stored_index(&map, &cloud, &params).expect("matches");
        assert_eq!(loaded.len(), cloud.len());
        // The map rewritten with a point moved: stale.
        let mut moved = cloud.clone();
        moved.points[7].z += 0.01;
        assert!(stored_index(&map, &moved, &params).is_none());
        // Other parameters: stale.
        let other = MapIndexParams {
            normal_neighbours: 12,
            ..params
        };
        assert!(stored_index(&map, &cloud, &other).is_none());
        // Damaged: ignored.
        let mut bytes = std::fs::read(&path).unwrap();
        let mid = bytes.len() / 2;
        bytes[mid] ^= 1;
        std::fs::write(&path, &bytes).unwrap();
        assert!(stored_index(&map, &cloud, &params).is_none());
        // And the fallback builds the same index the stored one held.
        let built = index_map(Some(&map), &cloud, &params, "t").unwrap();
        assert_eq!(built.len(), loaded.len());
    }
}
