//! `[mavlink]`: where the pose goes and how it is framed (config.toml documents every key).

use std::net::SocketAddr;

use serde::{Deserialize, Serialize};

use maploc_geom::Extrinsic;

use crate::messages::DEFAULT_COMPONENT_ID;
use crate::odometry::WhileLost;

/// What to send while LOST.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum WhileLostParam {
    /// Keep sending, quality -1, NaN position and quaternion.
    #[default]
    Nan,
    /// Stop sending ODOMETRY until tracking again.
    Stop,
}

impl From<WhileLostParam> for WhileLost {
    fn from(p: WhileLostParam) -> Self {
        match p {
            WhileLostParam::Nan => WhileLost::SendNan,
            WhileLostParam::Stop => WhileLost::Stop,
        }
    }
}

/// The EKF origin for GPS-less autopilots (SET_GPS_GLOBAL_ORIGIN).
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct GpsOrigin {
    pub latitude_deg: f64,
    pub longitude_deg: f64,
    /// Metres above mean sea level.
    pub altitude_m: f64,
}

#[derive(Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct LinkParams {
    /// Where datagrams go: the router's or the autopilot's UDP endpoint.
    pub target: SocketAddr,
    /// Our socket's address; loopback unless a remote autopilot must be reached.
    pub bind: SocketAddr,
    /// ODOMETRY rate, Hz (a divisor of the IMU rate is taken: every k-th estimate).
    pub rate_hz: f64,
    /// Our MAVLink system id (the autopilot's, usually 1).
    pub system_id: u8,
    /// Take the system id from the first autopilot HEARTBEAT instead.
    pub latch_system_id: bool,
    /// 197: MAV_COMP_ID_VISUAL_INERTIAL_ODOMETRY.
    pub component_id: u8,
    pub while_lost: WhileLostParam,
    /// MAP's north as a direction in MAP axes: the pose then goes out in LOCAL_NED (PX4 only)
    /// instead of LOCAL_FRD.
    pub north_map: Option<[f64; 3]>,
    /// The IMU's mounting on the vehicle body (body axes x forward, y left, z up): maps IMU
    /// coordinates into body coordinates. Identity: the IMU at the body origin, aligned.
    pub t_body_imu: Extrinsic,
    pub gps_origin: Option<GpsOrigin>,
    /// MAVLink 2 signing: a file holding the 32-byte key (64 hex digits, or the raw bytes), as
    /// set on the autopilot with SETUP_SIGNING. PX4 with a key rejects unsigned messages.
    pub signing_key_file: Option<std::path::PathBuf>,
    /// The signing link id of our stream.
    pub signing_link_id: u8,
}

impl Default for LinkParams {
    fn default() -> Self {
        LinkParams {
            target: SocketAddr::from(([127, 0, 0, 1], 14550)),
            bind: SocketAddr::from(([127, 0, 0, 1], 0)),
            rate_hz: 50.0,
            system_id: 1,
            latch_system_id: true,
            component_id: DEFAULT_COMPONENT_ID,
            while_lost: WhileLostParam::Nan,
            north_map: None,
            t_body_imu: Extrinsic {
                rotation: [[1.0, 0.0, 0.0], [0.0, 1.0, 0.0], [0.0, 0.0, 1.0]],
                translation_m: [0.0; 3],
            },
            gps_origin: None,
            signing_key_file: None,
            signing_link_id: 0,
        }
    }
}

impl LinkParams {
    /// Checks what serde cannot; the message names the key.
    pub fn validate(&self) -> Result<(), String> {
        if !(self.rate_hz.is_finite() && self.rate_hz > 0.0 && self.rate_hz <= 1000.0) {
            return Err(format!(
                "[mavlink] rate_hz = {}: must be in (0, 1000] Hz (PX4 wants 30-50)",
                self.rate_hz
            ));
        }
        if self.component_id == 0 {
            return Err(
                "[mavlink] component_id = 0 is not a valid source; 197 is the VIO's".into(),
            );
        }
        if self.system_id == 0 {
            return Err(
                "[mavlink] system_id = 0 is not a valid source; use the autopilot's (1)".into(),
            );
        }
        if let Some(n) = self.north_map {
            if !n.iter().all(|v| v.is_finite()) || n.iter().all(|v| *v == 0.0) {
                return Err(format!(
                    "[mavlink] north_map = {n:?}: must be a finite, non-zero direction"
                ));
            }
        }
        if let Some(o) = self.gps_origin {
            if !(o.latitude_deg.abs() <= 90.0
                && o.longitude_deg.abs() <= 180.0
                && o.altitude_m.is_finite())
            {
                return Err(format!("[mavlink.gps_origin] {o:?}: latitude within +-90, longitude within +-180 degrees, finite altitude"));
            }
        }
        self.t_body_imu
            .pose()
            .map_err(|e| format!("[mavlink.t_body_imu].{e}"))?;
        Ok(())
    }

    /// Every k-th IMU estimate goes out: the divisor of `imu_rate_hz` nearest `rate_hz`.
    pub fn decimation(&self, imu_rate_hz: f64) -> u32 {
        (imu_rate_hz / self.rate_hz).round().max(1.0) as u32
    }
}

/// Reads a signing key: 64 hex digits (whitespace around them ignored) or exactly 32 bytes.
/// The error names the file but never shows its content.
pub fn read_signing_key(path: &std::path::Path) -> Result<[u8; 32], String> {
    let bytes = std::fs::read(path)
        .map_err(|e| format!("[mavlink] signing_key_file {}: {e}", path.display()))?;
    let text = String::from_utf8_lossy(&bytes);
    let hex = text.trim();
    let mut key = [0u8; 32];
    if hex.len() == 64 && hex.bytes().all(|b| b.is_ascii_hexdigit()) {
        for (i, k) in key.iter_mut().enumerate() {
            *k = u8::from_str_radix(&hex[2 * i..2 * i + 2], 16).expect("checked hex digits");
        }
        return Ok(key);
    }
    if bytes.len() == 32 {
        key.copy_from_slice(&bytes);
        return Ok(key);
    }
    Err(format!(
        "[mavlink] signing_key_file {}: expected 64 hex digits or 32 raw bytes ({} bytes found)",
        path.display(),
        bytes.len()
    ))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_are_loopback_50_hz_component_197() {
        let p = LinkParams::default();
        assert!(p.validate().is_ok());
        assert!(p.target.ip().is_loopback() && p.bind.ip().is_loopback());
        assert_eq!(p.target.port(), 14550);
        assert_eq!((p.system_id, p.component_id), (1, 197));
        assert_eq!(p.decimation(250.0), 5);
        assert_eq!(p.decimation(10.0), 1);
    }

    #[test]
    fn invalid_values_name_the_key() {
        type Breaker = fn(&mut LinkParams);
        let cases: [(Breaker, &str); 6] = [
            (|p| p.rate_hz = 0.0, "rate_hz"),
            (|p| p.component_id = 0, "component_id"),
            (|p| p.system_id = 0, "system_id"),
            (|p| p.north_map = Some([0.0; 3]), "north_map"),
            (
                |p| p.t_body_imu.rotation[0][0] = 3.0,
                "[mavlink.t_body_imu].rotation",
            ),
            (
                |p| {
                    p.gps_origin = Some(GpsOrigin {
                        latitude_deg: 91.0,
                        longitude_deg: 0.0,
                        altitude_m: 0.0,
                    })
                },
                "gps_origin",
            ),
        ];
        for (break_it, key) in cases {
            let mut p = LinkParams::default();
            break_it(&mut p);
            let e = p.validate().unwrap_err();
            assert!(e.contains(key), "{e} lacks {key}");
        }
    }

    #[test]
    fn signing_keys_read_as_hex_or_raw_and_a_bad_file_is_named_without_its_content() {
        let dir = std::env::temp_dir().join(format!("maploc-key-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let hex = dir.join("hex");
        std::fs::write(&hex, format!("{}\n", "0a".repeat(32))).unwrap();
        assert_eq!(read_signing_key(&hex), Ok([10u8; 32]));
        let raw = dir.join("raw");
        std::fs::write(&raw, [7u8; 32]).unwrap();
        assert_eq!(read_signing_key(&raw), Ok([7u8; 32]));
        let bad = dir.join("bad");
        std::fs::write(&bad, "secret-passphrase").unwrap();
        let e = read_signing_key(&bad).unwrap_err();
        assert!(e.contains("bad") && e.contains("64 hex digits"), "{e}");
        assert!(
            !e.contains("secret"),
            "the key never appears in messages: {e}"
        );
        assert!(read_signing_key(&dir.join("missing"))
            .unwrap_err()
            .contains("missing"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
