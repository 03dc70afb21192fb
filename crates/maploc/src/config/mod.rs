//! The configuration file (`config.toml` at the repository root is the default, every key
//! documented in place). One section per file here; each section embeds the owning crate's
//! parameter struct. Every struct denies unknown keys, so a typo is an error naming the key,
//! the file, and the line and column.
//!
//! Adding a section: a file `<section>.rs` with a `Default` + serde struct, a `pub mod` line
//! and one `#[serde(default)]` field below.

pub mod camera;
pub mod devices;
pub mod frame;
pub mod localizer;
pub mod map;
pub mod mavlink;
pub mod run;

use std::path::Path;

use anyhow::Context;
use serde::{Deserialize, Serialize};

/// The whole configuration. A missing section takes its defaults.
#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct Config {
    /// `[camera]`: depth camera intrinsics, depth scale and range, timing, extrinsic.
    #[serde(default)]
    pub camera: camera::CameraConfig,
    /// `[map]`: the filter chain applied to the prior map (by `map prepare`, or at load).
    #[serde(default)]
    pub map: map::MapConfig,
    /// `[frame]`: the filter chain applied to every camera frame.
    #[serde(default)]
    pub frame: frame::FrameConfig,
    /// `[localizer]`: estimator mode, noise densities, gates, re-acquisition.
    #[serde(default)]
    pub localizer: localizer::LocalizerConfig,
    /// `[devices]`: how to open the Xtion and the PhidgetSpatial (URI, mode, data interval, mounting).
    #[serde(default)]
    pub devices: devices::DevicesConfig,
    /// `[mavlink]`: where the pose goes (UDP target, rate, ids) and in which frames.
    #[serde(default)]
    pub mavlink: mavlink::MavlinkConfig,
    /// `[run]`: the daemon's threads (cores, SCHED_FIFO, status interval).
    #[serde(default)]
    pub run: run::RunConfig,
}

impl Config {
    /// Reads and validates a configuration file.
    pub fn load(path: impl AsRef<Path>) -> anyhow::Result<Config> {
        let path = path.as_ref();
        let text = std::fs::read_to_string(path)
            .with_context(|| format!("cannot read the configuration file {}", path.display()))?;
        Config::from_toml_str(&text, &path.display().to_string())
    }

    /// Parses and validates configuration text; `source` names it in errors.
    pub fn from_toml_str(text: &str, source: &str) -> anyhow::Result<Config> {
        let config: Config = toml::from_str(text).map_err(|e| {
            let place = match e.span() {
                Some(span) => {
                    let (line, column) = line_column(text, span.start);
                    format!("{source}:{line}:{column}")
                }
                None => source.to_owned(),
            };
            match moved_key(text) {
                Some((old, new)) => anyhow::anyhow!("{place}: `{old}` is no longer a key: {new}"),
                None => anyhow::anyhow!("{place}: {}", e.message().trim_end()),
            }
        })?;
        config
            .validate()
            .with_context(|| format!("{source}: invalid configuration"))?;
        Ok(config)
    }

    /// Checks values serde cannot (ranges, rotations); errors name `section.key`.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.camera.validate()?;
        self.devices.validate()?;
        self.mavlink.validate().map_err(anyhow::Error::msg)?;
        self.map
            .chain
            .validate()
            .map_err(|e| anyhow::anyhow!("[map] {e}"))?;
        self.frame
            .chain
            .validate()
            .map_err(|e| anyhow::anyhow!("[frame] {e}"))?;
        Ok(())
    }
}

/// Keys of earlier versions and where their value lives now, so that an old configuration
/// names the new key instead of only "unknown field".
const MOVED_KEYS: &[(&str, &str)] = &[
    (
        "localizer.rig",
        "the rig is set once, in [camera]: `[camera.t_imu_cam]` (rotation, translation_m) and \
         `[camera] time_offset`",
    ),
    (
        "camera.t_imu_cam.translation",
        "renamed `[camera.t_imu_cam] translation_m` (metres)",
    ),
    (
        "camera.camera_time_offset_s",
        "renamed `[camera] time_offset` (seconds)",
    ),
    (
        "camera.time_offset_s",
        "renamed `[camera] time_offset` (seconds)",
    ),
];

/// The first moved key present in `text` (parsed as plain TOML), with its new home.
fn moved_key(text: &str) -> Option<(&'static str, &'static str)> {
    let table: toml::Table = toml::from_str(text).ok()?;
    MOVED_KEYS.iter().copied().find(|(old, _)| {
        let mut here = Some(&table);
        let mut parts = old.split('.').peekable();
        while let Some(part) = parts.next() {
            let value = here.and_then(|t| t.get(part));
            if parts.peek().is_none() {
                return value.is_some();
            }
            here = value.and_then(toml::Value::as_table);
        }
        false
    })
}

/// 1-based line and column (in characters) of byte `offset` in `text`.
fn line_column(text: &str, offset: usize) -> (usize, usize) {
    let before = &text[..offset.min(text.len())];
    let line = before.matches('\n').count() + 1;
    let column = before.rsplit('\n').next().map_or(0, |l| l.chars().count()) + 1;
    (line, column)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn shipped() -> String {
        let path = concat!(env!("CARGO_MANIFEST_DIR"), "/../../config.toml");
        std::fs::read_to_string(path).expect("the repository ships config.toml")
    }

    #[test]
    fn shipped_config_toml_is_the_default() {
        let c = Config::from_toml_str(&shipped(), "config.toml").unwrap();
        assert_eq!(c, Config::default());
    }

    #[test]
    fn empty_file_is_the_default() {
        assert_eq!(
            Config::from_toml_str("", "empty").unwrap(),
            Config::default()
        );
    }

    #[test]
    fn unknown_keys_are_errors_naming_key_file_and_place() {
        let e = Config::from_toml_str("[map]\nvoxel_leaf_m = 0.05\nvoxel = 1\n", "my.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("my.toml:3:1: "), "{e}");
        assert!(e.contains("unknown field `voxel`"), "{e}");
        let e = Config::from_toml_str("[camera]\nfx = 500.0\nfocal = 2\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.toml:3:1") && e.contains("`focal`"), "{e}");
        let e = Config::from_toml_str("[cmaera]\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.toml:1:") && e.contains("`cmaera`"), "{e}");
        let e = Config::from_toml_str("[map.sor]\nmean_k = 50\nstd_mul = 3.0\nk = 1\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("c.toml:4:1") && e.contains("`k`"), "{e}");
    }

    #[test]
    fn keys_of_earlier_versions_name_their_new_home() {
        let old_rig = "[localizer.rig]\ncamera_time_offset_s = 0.01\n";
        let e = Config::from_toml_str(old_rig, "old.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("old.toml:"), "{e}");
        assert!(e.contains("`localizer.rig` is no longer a key"), "{e}");
        assert!(
            e.contains("[camera.t_imu_cam]") && e.contains("`[camera] time_offset`"),
            "{e}"
        );
        let e = Config::from_toml_str(
            "[camera.t_imu_cam]\ntranslation = [0.0, 0.0, 0.0]\n",
            "old.toml",
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("old.toml:2:1"), "{e}");
        assert!(e.contains("translation_m"), "{e}");
        let e = Config::from_toml_str("[camera]\ntime_offset_s = 0.01\n", "old.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("renamed `[camera] time_offset`"), "{e}");
    }

    #[test]
    fn the_rig_comes_from_camera_only() {
        let c = Config::from_toml_str(
            "[camera]\ntime_offset = -0.02\n[camera.t_imu_cam]\ntranslation_m = [0.1, 0.0, 0.0]\n",
            "c.toml",
        )
        .unwrap();
        let rig = c.camera.rig();
        assert_eq!(rig.time_offset, -0.02);
        assert_eq!(rig.t_imu_cam.translation_m, [0.1, 0.0, 0.0]);
        assert_eq!(
            rig.t_imu_cam.rotation,
            maploc_geom::Extrinsic::default().rotation
        );
        assert_eq!(c.localizer.rig, maploc_geom::Rig::default());
    }

    #[test]
    fn wrong_types_and_invalid_values_are_errors() {
        let e = Config::from_toml_str("[map]\nvoxel_leaf_m = \"big\"\n", "c.toml")
            .unwrap_err()
            .to_string();
        assert!(e.starts_with("c.toml:2:16: "), "{e}");
        let e = format!(
            "{:#}",
            Config::from_toml_str("[map]\nvoxel_leaf_m = -1.0\n", "c.toml").unwrap_err()
        );
        assert!(
            e.contains("c.toml") && e.contains("[map]") && e.contains("voxel_leaf_m"),
            "{e}"
        );
    }

    #[test]
    fn missing_file_is_named() {
        let e = format!(
            "{:#}",
            Config::load("/nonexistent/maploc.toml").unwrap_err()
        );
        assert!(e.contains("/nonexistent/maploc.toml"), "{e}");
    }

    #[test]
    fn line_column_counts_from_one() {
        assert_eq!(line_column("ab\ncd", 0), (1, 1));
        assert_eq!(line_column("ab\ncd", 4), (2, 2));
    }
}
