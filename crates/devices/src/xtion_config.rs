//! Xtion depth-stream settings (always built, so the configuration can embed them without
//! the `openni2` feature).

use std::fmt;

use maploc_geom::Intrinsics;
use serde::{Deserialize, Serialize};

pub const XTION_VID: u16 = 0x1d27;
pub const XTION_PIDS: [u16; 2] = [0x0600, 0x0601];

/// The common PS1080 field of view (ZPD 120 mm, ZPPS 0.1042 mm), radians: the fallback when
/// neither the device nor the configuration gives intrinsics.
pub const PS1080_FOV_RAD: (f64, f64) = (1.0145, 0.7898);

/// Depth units of the stream.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default, Serialize, Deserialize)]
pub enum DepthUnits {
    #[default]
    #[serde(rename = "1mm")]
    Mm1,
    #[serde(rename = "100um")]
    Um100,
}

impl DepthUnits {
    pub fn scale_m(self) -> f32 {
        match self {
            DepthUnits::Mm1 => 0.001,
            DepthUnits::Um100 => 0.0001,
        }
    }
}

/// A depth video mode.
#[derive(Copy, Clone, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct VideoMode {
    pub width: u32,
    pub height: u32,
    pub fps: u32,
    pub units: DepthUnits,
}

impl fmt::Display for VideoMode {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let u = match self.units {
            DepthUnits::Mm1 => "1mm",
            DepthUnits::Um100 => "100um",
        };
        write!(f, "{}x{}@{} {u}", self.width, self.height, self.fps)
    }
}

/// The Xtion device settings (`[devices.xtion]` in the configuration).
#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct XtionConfig {
    /// OpenNI2 device URI (`Dummy` for the fake device); the first Xtion when absent.
    pub uri: Option<String>,
    /// 640x480@30 (default) or 320x240@60; must be in the device's list.
    pub mode: VideoMode,
    /// Used when the device cannot report its field of view; the common PS1080 values
    /// for the mode's resolution when absent.
    pub intrinsics: Option<Intrinsics>,
}

impl Default for XtionConfig {
    fn default() -> Self {
        XtionConfig {
            uri: None,
            mode: VideoMode {
                width: 640,
                height: 480,
                fps: 30,
                units: DepthUnits::Mm1,
            },
            intrinsics: None,
        }
    }
}

impl XtionConfig {
    /// Checks what the device cannot (it checks the mode itself at open); errors name the key.
    pub fn validate(&self) -> Result<(), String> {
        let m = self.mode;
        if m.width == 0 || m.height == 0 || m.fps == 0 {
            return Err(format!(
                "devices.xtion.mode = {m}: width, height and fps must be positive (640x480@30 or 320x240@60)"
            ));
        }
        if let Some(k) = self.intrinsics {
            if !(k.fx > 0.0 && k.fy > 0.0 && k.cx.is_finite() && k.cy.is_finite()) {
                return Err(format!(
                    "devices.xtion.intrinsics: fx and fy must be positive and cx, cy finite (got {k:?})"
                ));
            }
        }
        Ok(())
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn validation_names_the_key() {
        assert!(XtionConfig::default().validate().is_ok());
        let mut c = XtionConfig::default();
        c.mode.fps = 0;
        assert!(c
            .validate()
            .unwrap_err()
            .contains("devices.xtion.mode = 640x480@0 1mm"));
        let c = XtionConfig {
            intrinsics: Some(Intrinsics {
                fx: -1.0,
                fy: 1.0,
                cx: 0.0,
                cy: 0.0,
            }),
            ..XtionConfig::default()
        };
        assert!(c
            .validate()
            .unwrap_err()
            .contains("devices.xtion.intrinsics"));
    }
}
