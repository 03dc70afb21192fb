//! `[devices]`: how to open the sensors — `[devices.xtion]` (OpenNI2 URI, depth mode,
//! fallback intrinsics) and `[devices.phidget]` (serial, data interval, precision mode, gyro
//! zeroing, the IMU mounting rotation). The structs are maploc-devices' own.

use maploc_devices::phidget::PhidgetConfig;
use maploc_devices::xtion_config::XtionConfig;
use serde::{Deserialize, Serialize};

#[derive(Clone, Debug, Default, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct DevicesConfig {
    #[serde(default)]
    pub xtion: XtionConfig,
    #[serde(default)]
    pub phidget: PhidgetConfig,
}

impl DevicesConfig {
    /// Range and rotation checks; messages name `devices.<device>.<key>`.
    pub fn validate(&self) -> anyhow::Result<()> {
        self.xtion.validate().map_err(anyhow::Error::msg)?;
        self.phidget.validate().map_err(anyhow::Error::msg)?;
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::super::Config;

    #[test]
    fn device_keys_parse_and_bad_values_name_the_key() {
        let c = Config::from_toml_str(
            "[devices.xtion]\nuri = \"Dummy\"\nmode = { width = 320, height = 240, fps = 60, units = \"100um\" }\n\
             [devices.phidget]\ndata_interval_ms = 8\nzero_gyro = false\n",
            "d.toml",
        )
        .unwrap();
        assert_eq!(c.devices.xtion.uri.as_deref(), Some("Dummy"));
        assert_eq!(c.devices.xtion.mode.fps, 60);
        assert_eq!(c.devices.phidget.data_interval_ms, 8);
        let e = format!(
            "{:#}",
            Config::from_toml_str("[devices.phidget]\ndata_interval_ms = 6\n", "d.toml")
                .unwrap_err()
        );
        assert!(e.contains("devices.phidget.data_interval_ms = 6"), "{e}");
        let e = format!(
            "{:#}",
            Config::from_toml_str(
                "[devices.phidget.mounting]\nr_body_raw = [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, -1.0]]\n",
                "d.toml"
            )
            .unwrap_err()
        );
        assert!(
            e.contains("devices.phidget.mounting.r_body_raw") && e.contains("reflection"),
            "{e}"
        );
        let e = Config::from_toml_str("[devices.phidget]\nrate = 4\n", "d.toml")
            .unwrap_err()
            .to_string();
        assert!(e.contains("d.toml:2:1") && e.contains("`rate`"), "{e}");
    }
}
