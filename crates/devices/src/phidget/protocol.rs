//! PhidgetSpatial 3/3/3 (1042/1044) USB identity, firmware generations, OUT commands and the
//! HID report descriptor lengths. Facts from phidgetspatial-usb.md (libphidget21/22).

use std::fmt;

pub const PHIDGETS_VID: u16 = 0x06c2;
/// 1042, 1044_0, 1044_1 (and the legacy 1056).
pub const SPATIAL_PID: u16 = 0x0033;
/// The hardware sample period of the 1042/1044 boards: 250 Hz.
pub const SAMPLE_PERIOD_MS: u32 = 4;
/// Standard gravity, as ROS `phidgets_spatial` converts g to m/s^2.
pub const G: f64 = 9.80665;

/// The firmware version, decoded from the USB `bcdDevice` (hidapi `release_number`).
#[derive(Copy, Clone, Debug, PartialEq, Eq, PartialOrd, Ord)]
pub struct FirmwareVersion(pub u16);

impl FirmwareVersion {
    /// `< 0x0100`: bcd x 100; else high byte x 100 + low byte read as plain binary
    /// (0x0402 -> 402), as libphidget does.
    pub fn from_bcd_device(bcd: u16) -> Self {
        if bcd < 0x0100 {
            FirmwareVersion(bcd * 100)
        } else {
            FirmwareVersion((bcd >> 8) * 100 + (bcd & 0xff))
        }
    }

    /// The IN-report layout of this firmware, or why it is not supported.
    pub fn layout(self) -> Result<Layout, UnsupportedFirmware> {
        match self.0 {
            300..=499 => Ok(Layout::Int16Be),
            500..=599 => Ok(Layout::Float32Le),
            _ => Err(UnsupportedFirmware(self)),
        }
    }

    /// Product name libphidget uses for this version range.
    pub fn product(self) -> &'static str {
        match self.0 {
            0..=299 => "1056 PhidgetSpatial 3/3/3 (legacy)",
            300..=399 => "1042 PhidgetSpatial 3/3/3 Basic",
            400..=499 => "1044_0 PhidgetSpatial Precision 3/3/3",
            500..=599 => "1044_1 PhidgetSpatial Precision 3/3/3",
            _ => "unknown PhidgetSpatial",
        }
    }

    /// The precision-mode command exists on 1044_0 and 1044_1, not on the 1042.
    pub fn supports_precision_mode(self) -> bool {
        (400..600).contains(&self.0)
    }
}

impl fmt::Display for FirmwareVersion {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "{}", self.0)
    }
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, thiserror::Error)]
#[error(
    "firmware version {v} ({p}) is not supported: only 300-499 (1042/1044_0) and 500-599 (1044_1) are",
    v = .0,
    p = .0.product()
)]
pub struct UnsupportedFirmware(pub FirmwareVersion);

/// The two IN-report layouts (phidgetspatial-usb.md section 3).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Layout {
    /// 1042 / 1044_0 (firmware 300-499): up to 2 samples of 9 x int16 big-endian counts.
    Int16Be,
    /// 1044_1 (firmware 500-599): one sample of float32 little-endian g, deg/s, gauss.
    Float32Le,
}

impl Layout {
    /// The smallest IN report that can carry one full sample.
    pub fn min_report_len(self) -> usize {
        match self {
            Layout::Int16Be => 4 + 18,
            Layout::Float32Le => 57,
        }
    }
}

/// Sensor selection of the 0x02 command. The daemon sends `Hybrid` (analog sensors for
/// precision, digital when they saturate).
#[derive(Copy, Clone, Debug, PartialEq, Eq, Default, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum PrecisionMode {
    #[default]
    Hybrid = 0,
    High = 1,
    Low = 2,
}

/// The only commands this driver ever sends. Nothing that writes the compass table, the
/// calibration tables or flash (the GPP 0x8x packets) is representable.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub enum Command {
    /// 0x02 <mode>: SPATIAL_SET_POLLING_TYPE.
    SetPrecision(PrecisionMode),
    /// 0x03: SPATIAL_ZERO_GYRO, runs in firmware; the board must stay still about 2 s.
    ZeroGyro,
}

impl Command {
    /// The OUT report payload (no report-ID byte), zero-padded to `out_len` bytes (libphidget
    /// always sends the full output-report length). `out_len` is at least 2.
    pub fn encode(self, out_len: usize) -> Vec<u8> {
        let mut v = vec![0u8; out_len.max(2)];
        match self {
            Command::SetPrecision(m) => {
                v[0] = 0x02;
                v[1] = m as u8;
            }
            Command::ZeroGyro => v[0] = 0x03,
        }
        v
    }
}

/// IN/OUT report lengths from a HID report descriptor, as libphidget derives them: the
/// Report Count in effect at the Input (0x81) / Output (0x91) main item (times Report Size
/// in bytes). `has_report_id` says whether the descriptor numbers its reports (tag 0x85).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct ReportLengths {
    pub input: usize,
    pub output: usize,
    pub has_report_id: bool,
}

#[derive(Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DescriptorError {
    #[error("HID report descriptor is truncated at byte offset {0}")]
    Truncated(usize),
    #[error("HID report descriptor has no Input item")]
    NoInput,
}

/// Parses the short items of a HID report descriptor (long items are skipped). Never panics.
pub fn parse_report_lengths(desc: &[u8]) -> Result<ReportLengths, DescriptorError> {
    let (mut count, mut size_bits) = (0u32, 8u32);
    let (mut input, mut output, mut has_id) = (None, None, false);
    let mut i = 0;
    while i < desc.len() {
        let prefix = desc[i];
        if prefix == 0xfe {
            // Long item: 0xfe, bDataSize, bLongItemTag, data.
            let len = *desc.get(i + 1).ok_or(DescriptorError::Truncated(i + 1))? as usize;
            i += 3 + len;
            continue;
        }
        let len = match prefix & 0x03 {
            3 => 4,
            n => n as usize,
        };
        let data = desc
            .get(i + 1..i + 1 + len)
            .ok_or(DescriptorError::Truncated(i + 1))?;
        let value = data
            .iter()
            .rev()
            .fold(0u32, |acc, b| (acc << 8) | u32::from(*b));
        match prefix & 0xfc {
            0x94 => count = value,
            0x74 => size_bits = value,
            0x84 => has_id = true,
            0x80 => input = input.or(Some((count * size_bits / 8) as usize)),
            0x90 => output = output.or(Some((count * size_bits / 8) as usize)),
            _ => {}
        }
        i += 1 + len;
    }
    Ok(ReportLengths {
        input: input.ok_or(DescriptorError::NoInput)?,
        output: output.unwrap_or(0),
        has_report_id: has_id,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn bcd_device_decodes_as_libphidget_does() {
        assert_eq!(
            FirmwareVersion::from_bcd_device(0x0402),
            FirmwareVersion(402)
        );
        assert_eq!(
            FirmwareVersion::from_bcd_device(0x0510),
            FirmwareVersion(516)
        );
        assert_eq!(
            FirmwareVersion::from_bcd_device(0x0001),
            FirmwareVersion(100)
        );
        assert_eq!(FirmwareVersion(402).layout(), Ok(Layout::Int16Be));
        assert_eq!(FirmwareVersion(301).layout(), Ok(Layout::Int16Be));
        assert_eq!(FirmwareVersion(505).layout(), Ok(Layout::Float32Le));
        let e = FirmwareVersion(100).layout().unwrap_err().to_string();
        assert!(e.contains("100") && e.contains("1056"), "{e}");
        assert!(FirmwareVersion(600).layout().is_err());
        assert!(!FirmwareVersion(350).supports_precision_mode());
        assert!(FirmwareVersion(402).supports_precision_mode());
    }

    #[test]
    fn commands_are_zero_padded_to_the_out_length() {
        assert_eq!(
            Command::SetPrecision(PrecisionMode::Hybrid).encode(8),
            [2, 0, 0, 0, 0, 0, 0, 0]
        );
        assert_eq!(Command::ZeroGyro.encode(4), [3, 0, 0, 0]);
        assert_eq!(Command::SetPrecision(PrecisionMode::Low).encode(0), [2, 2]);
    }

    #[test]
    fn report_descriptor_lengths_and_report_ids() {
        // Vendor page, usage, collection, 8-bit fields: 61 x Input, 8 x Output, end.
        let d = [
            0x06, 0xa0, 0xff, 0x09, 0x01, 0xa1, 0x01, 0x75, 0x08, 0x95, 0x3d, 0x09, 0x01, 0x81,
            0x02, 0x95, 0x08, 0x09, 0x01, 0x91, 0x02, 0xc0,
        ];
        assert_eq!(
            parse_report_lengths(&d),
            Ok(ReportLengths {
                input: 61,
                output: 8,
                has_report_id: false
            })
        );
        let mut numbered = vec![0x85, 0x01];
        numbered.extend_from_slice(&d);
        assert!(parse_report_lengths(&numbered).unwrap().has_report_id);
        assert_eq!(
            parse_report_lengths(&d[..10]),
            Err(DescriptorError::Truncated(10))
        );
        assert_eq!(
            parse_report_lengths(&[0x75, 0x08]),
            Err(DescriptorError::NoInput)
        );
    }
}
