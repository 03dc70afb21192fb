//! `[map]`: the filter chain for the prior map, and the sidecar that marks a map as prepared.
//!
//! `maploc map prepare IN.pcd OUT.pcd` writes `OUT.pcd` and, beside it,
//! `OUT.pcd.prepared.toml` ([`sidecar_path`]): the chain it applied, the input, the counts and
//! the size of `OUT.pcd`. `replay` and `run` call [`prepared_sidecar`] and skip the `[map]`
//! chain for a map that has a valid one.

use std::path::{Path, PathBuf};

use anyhow::Context;
use maploc_cloud::filters::FilterChainParams;
use serde::{Deserialize, Serialize};

/// `[map]`: a `FilterChainParams` whose default keeps the scene (voxel 0.05 m, SOR 50 / 3, no
/// ROR; the edge filter never applies to an unorganized map).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(transparent)]
pub struct MapConfig {
    pub chain: FilterChainParams,
}

impl Default for MapConfig {
    fn default() -> Self {
        MapConfig {
            chain: FilterChainParams::map_default(),
        }
    }
}

/// The sidecar file name: the map's name with `.prepared.toml` appended.
pub fn sidecar_path(map: &Path) -> PathBuf {
    let mut name = map.file_name().unwrap_or_default().to_os_string();
    name.push(".prepared.toml");
    map.with_file_name(name)
}

/// Sidecar format version, bumped on incompatible change.
pub const SIDECAR_FORMAT: u32 = 1;

/// One filter step as applied.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreparedStep {
    pub step: String,
    pub points_in: usize,
    pub points_out: usize,
}

/// The content of `<map>.prepared.toml`.
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct PreparedMap {
    pub format: u32,
    /// maploc version that wrote it.
    pub maploc_version: String,
    /// The raw map it was made from, as given on the command line.
    pub input: String,
    pub input_points: usize,
    /// Points in the prepared map.
    pub points: usize,
    /// Size of the prepared map file in bytes: a map rewritten since is no longer "prepared".
    pub map_bytes: u64,
    /// PCD encoding of the prepared map.
    pub encoding: String,
    /// Per step, in order.
    pub steps: Vec<PreparedStep>,
    /// The chain applied (same keys as `[map]`).
    pub chain: FilterChainParams,
}

impl PreparedMap {
    /// Writes the sidecar of `map` (call after the map file itself is complete).
    pub fn write(&self, map: &Path) -> anyhow::Result<PathBuf> {
        let path = sidecar_path(map);
        let body = toml::to_string(self).context("cannot encode the prepared-map sidecar")?;
        let text = format!(
            "# Written by `maploc map prepare`: {} is a prepared map (the chain below was applied\n\
             # to {}); replay and run load it as is. Delete this file to have [map] applied again.\n\n{body}",
            map.display(),
            self.input
        );
        std::fs::write(&path, text)
            .with_context(|| format!("cannot write the sidecar {}", path.display()))?;
        Ok(path)
    }
}

/// The sidecar of `map`, if it has one that still describes it: `Ok(None)` when there is no
/// sidecar; an error naming the file when it is unreadable, of another format, or stale (the
/// map's size changed since `map prepare` wrote it).
pub fn prepared_sidecar(map: &Path) -> anyhow::Result<Option<PreparedMap>> {
    let path = sidecar_path(map);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Ok(None),
        Err(e) => {
            return Err(e).with_context(|| format!("cannot read the sidecar {}", path.display()))
        }
    };
    let sidecar: PreparedMap = toml::from_str(&text).map_err(|e| {
        anyhow::anyhow!(
            "{}: not a prepared-map sidecar: {} (delete it and run `maploc map prepare` again)",
            path.display(),
            e.message().trim_end()
        )
    })?;
    if sidecar.format != SIDECAR_FORMAT {
        anyhow::bail!(
            "{}: sidecar format {} is not {SIDECAR_FORMAT}: run `maploc map prepare` again",
            path.display(),
            sidecar.format
        );
    }
    let bytes = std::fs::metadata(map)
        .with_context(|| format!("cannot read the map {}", map.display()))?
        .len();
    if bytes != sidecar.map_bytes {
        anyhow::bail!(
            "{}: stale: it describes a {}-byte map, {} has {bytes} bytes; run `maploc map prepare` again or delete the sidecar",
            path.display(),
            sidecar.map_bytes,
            map.display()
        );
    }
    Ok(Some(sidecar))
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample(map_bytes: u64) -> PreparedMap {
        PreparedMap {
            format: SIDECAR_FORMAT,
            maploc_version: "0.1.0".into(),
            input: "raw.pcd".into(),
            input_points: 10,
            points: 4,
            map_bytes,
            encoding: "binary".into(),
            steps: vec![PreparedStep {
                step: "voxel".into(),
                points_in: 10,
                points_out: 4,
            }],
            chain: FilterChainParams::map_default(),
        }
    }

    #[test]
    fn sidecar_name_is_beside_the_map() {
        assert_eq!(
            sidecar_path(Path::new("/maps/room.pcd")),
            Path::new("/maps/room.pcd.prepared.toml")
        );
    }

    #[test]
    fn sidecar_round_trip_absent_and_stale() {
        let dir = tempfile::tempdir().unwrap();
        let map = dir.path().join("m.pcd");
        std::fs::write(&map, [0u8; 100]).unwrap();
        assert_eq!(prepared_sidecar(&map).unwrap(), None);
        sample(100).write(&map).unwrap();
        assert_eq!(prepared_sidecar(&map).unwrap(), Some(sample(100)));
        std::fs::write(&map, [0u8; 50]).unwrap();
        let e = prepared_sidecar(&map).unwrap_err().to_string();
        assert!(
            e.contains("m.pcd.prepared.toml") && e.contains("stale"),
            "{e}"
        );
        std::fs::write(sidecar_path(&map), "format = 1\nbogus = 2\n").unwrap();
        let e = prepared_sidecar(&map).unwrap_err().to_string();
        assert!(
            e.contains("m.pcd.prepared.toml") && e.contains("not a prepared-map sidecar"),
            "{e}"
        );
    }
}
