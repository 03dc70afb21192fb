//! The pure IN-report decoder, for both firmware layouts (phidgetspatial-usb.md section 3).
//! Total over its input: any byte string gives a report or a [`DecodeError`], never a panic.
//!
//! Values come out in the device's *raw* axes and units (g, deg/s, gauss); [`super::convert`]
//! turns them into ROS `imu/data_raw` SI values and the body frame.

use super::protocol::Layout;

/// Counts per unit of the 1042/1044_0 sensors ("M3 Spatial constants" in libphidget).
pub mod scale {
    /// MMA8451Q, counts per g.
    pub const ACCEL_DIGITAL: f64 = 1024.0;
    /// KXR94-2050 through the 16-bit ADC, counts per g.
    pub const ACCEL_ANALOG: f64 = 13107.2;
    /// L3GD20, counts per deg/s, all axes.
    pub const GYRO_DIGITAL: f64 = 14.2857;
    /// LPR410AL (X, Y), counts per deg/s.
    pub const GYRO_ANALOG_XY: f64 = 49.6485;
    /// LY330ALH (Z), counts per deg/s.
    pub const GYRO_ANALOG_Z: f64 = 74.5124;
    /// HMC5883L, counts per gauss.
    pub const MAG: f64 = 330.033;
}

/// One sample in the device's raw axes and units.
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct RawSample {
    /// Acceleration as the board reports it, g (not yet specific force; see `convert`).
    pub accel_g: [f64; 3],
    pub gyro_dps: [f64; 3],
    /// `None` when this sample carries no magnetometer reading.
    pub mag_gauss: Option<[f64; 3]>,
    /// Which chip produced the accelerometer / gyro value (int16 layout; `false` = analog).
    pub accel_digital: bool,
    pub gyro_digital: bool,
}

/// A data report: one or two samples, and the device's millisecond counter (which belongs
/// to the latest sample).
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct DataReport {
    /// The device time counter, ms. 16 bits on the int16 layout; on the float layout the
    /// full 32-bit value.
    pub counter_ms: u32,
    /// Bits of `counter_ms` (16 or 32), for unwrapping.
    pub counter_bits: u32,
    pub n: usize,
    pub samples: [RawSample; 2],
    /// The 1044_1's on-board quaternion (x, y, z, w), unused by the daemon.
    pub quaternion: Option<[f32; 4]>,
}

impl DataReport {
    pub fn samples(&self) -> &[RawSample] {
        &self.samples[..self.n]
    }
}

/// A reply to a General Packet Protocol command (byte 0 bit 7 set).
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct GppReply {
    /// Bits 0-5 of byte 0: the packet type it answers.
    pub packet_type: u8,
    /// Bit 6: the command failed.
    pub failed: bool,
}

// Data is large (two samples) and the rest tiny; boxing would allocate per report.
#[allow(clippy::large_enum_variant)]
#[derive(Copy, Clone, Debug, PartialEq)]
pub enum Report {
    Data(DataReport),
    Gpp(GppReply),
    /// An int16 report with N = 0: nothing to do.
    Empty,
}

#[derive(Copy, Clone, Debug, PartialEq, Eq, thiserror::Error)]
pub enum DecodeError {
    #[error("empty IN report")]
    NoBytes,
    #[error("{layout:?} report of {got} bytes is too short: {need} needed for {n} sample(s)")]
    TooShort {
        layout: Layout,
        n: usize,
        need: usize,
        got: usize,
    },
    #[error("report claims {0} samples; the flags byte covers at most 2")]
    TooManySamples(u8),
    #[error("non-finite float at byte offset {0}")]
    NonFinite(usize),
}

/// Decodes one IN report payload (no report-ID byte). Longer reports are fine (padding).
pub fn decode(layout: Layout, bytes: &[u8]) -> Result<Report, DecodeError> {
    let first = *bytes.first().ok_or(DecodeError::NoBytes)?;
    if first & 0x80 != 0 {
        return Ok(Report::Gpp(GppReply {
            packet_type: first & 0x3f,
            failed: first & 0x40 != 0,
        }));
    }
    match layout {
        Layout::Int16Be => decode_int16(bytes),
        Layout::Float32Le => decode_float(bytes),
    }
}

fn be16(b: &[u8], at: usize) -> f64 {
    f64::from(i16::from_be_bytes([b[at], b[at + 1]]))
}

fn decode_int16(b: &[u8]) -> Result<Report, DecodeError> {
    let n = b[0];
    if n == 0 {
        return Ok(Report::Empty);
    }
    if n > 2 {
        return Err(DecodeError::TooManySamples(n));
    }
    let n = n as usize;
    let need = 4 + 18 * n;
    if b.len() < need {
        return Err(DecodeError::TooShort {
            layout: Layout::Int16Be,
            n,
            need,
            got: b.len(),
        });
    }
    let flags = b[1];
    let mut r = DataReport {
        counter_ms: u32::from(u16::from_be_bytes([b[2], b[3]])),
        counter_bits: 16,
        n,
        ..DataReport::default()
    };
    for (i, s) in r.samples.iter_mut().take(n).enumerate() {
        // Sample 0 uses the higher bit of each flag pair, sample 1 the lower.
        let shift = 1 - i as u32;
        let accel_digital = flags & (0x01 << shift) != 0;
        let gyro_digital = flags & (0x04 << shift) != 0;
        let mag_valid = flags & (0x10 << shift) != 0;
        let o = 4 + 18 * i;
        let a = if accel_digital {
            scale::ACCEL_DIGITAL
        } else {
            scale::ACCEL_ANALOG
        };
        let (gxy, gz) = if gyro_digital {
            (scale::GYRO_DIGITAL, scale::GYRO_DIGITAL)
        } else {
            (scale::GYRO_ANALOG_XY, scale::GYRO_ANALOG_Z)
        };
        *s = RawSample {
            accel_g: [be16(b, o) / a, be16(b, o + 2) / a, be16(b, o + 4) / a],
            gyro_dps: [
                be16(b, o + 6) / gxy,
                be16(b, o + 8) / gxy,
                be16(b, o + 10) / gz,
            ],
            mag_gauss: mag_valid.then(|| {
                [
                    be16(b, o + 12) / scale::MAG,
                    be16(b, o + 14) / scale::MAG,
                    be16(b, o + 16) / scale::MAG,
                ]
            }),
            accel_digital,
            gyro_digital,
        };
    }
    Ok(Report::Data(r))
}

fn decode_float(b: &[u8]) -> Result<Report, DecodeError> {
    let need = Layout::Float32Le.min_report_len();
    if b.len() < need {
        return Err(DecodeError::TooShort {
            layout: Layout::Float32Le,
            n: 1,
            need,
            got: b.len(),
        });
    }
    let f = |at: usize| -> Result<f32, DecodeError> {
        let v = f32::from_le_bytes([b[at], b[at + 1], b[at + 2], b[at + 3]]);
        if v.is_finite() {
            Ok(v)
        } else {
            Err(DecodeError::NonFinite(at))
        }
    };
    let v3 = |at: usize| -> Result<[f64; 3], DecodeError> {
        Ok([
            f64::from(f(at)?),
            f64::from(f(at + 4)?),
            f64::from(f(at + 8)?),
        ])
    };
    let mut r = DataReport {
        counter_ms: u32::from_le_bytes([b[1], b[2], b[3], b[4]]),
        counter_bits: 32,
        n: 1,
        ..DataReport::default()
    };
    // No source decodes a "no magnetometer" flag for this generation: every report has one.
    r.samples[0] = RawSample {
        accel_g: v3(5)?,
        gyro_dps: v3(17)?,
        mag_gauss: Some(v3(29)?),
        accel_digital: false,
        gyro_digital: false,
    };
    r.quaternion = Some([f(41)?, f(45)?, f(49)?, f(53)?]);
    Ok(Report::Data(r))
}

#[cfg(test)]
mod tests {
    use super::*;
    use proptest::prelude::*;

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() < 1e-9
    }

    /// A hand-built int16 report: two samples, sample 0 analog accel + digital gyro + mag,
    /// sample 1 digital accel + analog gyro, no mag; counter 0x1234.
    #[test]
    fn int16_report_fields_by_hand() {
        let mut b = vec![0u8; 40];
        b[0] = 2;
        // s0: accel analog (0x02 clear), gyro digital (0x08), mag valid (0x20);
        // s1: accel digital (0x01), gyro analog (0x04 clear), no mag (0x10 clear).
        b[1] = 0x01 | 0x08 | 0x20;
        b[2..4].copy_from_slice(&0x1234u16.to_be_bytes());
        let s0: [i16; 9] = [13107, -13107, 0, 143, -286, 1429, 330, -660, 0];
        let s1: [i16; 9] = [0, 0, -1024, 4965, -4965, 7451, 1, 1, 1];
        for (k, v) in s0.iter().chain(s1.iter()).enumerate() {
            b[4 + 2 * k..6 + 2 * k].copy_from_slice(&v.to_be_bytes());
        }
        let Report::Data(r) = decode(Layout::Int16Be, &b).unwrap() else {
            panic!("not data")
        };
        assert_eq!((r.counter_ms, r.counter_bits, r.n), (0x1234, 16, 2));
        let [a, c] = r.samples;
        assert!(!a.accel_digital && a.gyro_digital);
        assert!(close(a.accel_g[0], 13107.0 / 13107.2) && close(a.accel_g[1], -13107.0 / 13107.2));
        assert!(close(a.gyro_dps[0], 143.0 / 14.2857) && close(a.gyro_dps[2], 1429.0 / 14.2857));
        let m = a.mag_gauss.unwrap();
        assert!(close(m[0], 1.0 / 330.033 * 330.0) && close(m[1], -660.0 / 330.033));
        assert!(c.accel_digital && !c.gyro_digital && c.mag_gauss.is_none());
        assert!(close(c.accel_g[2], -1.0));
        assert!(close(c.gyro_dps[0], 4965.0 / 49.6485) && close(c.gyro_dps[1], -4965.0 / 49.6485));
        assert!(
            close(c.gyro_dps[2], 7451.0 / 74.5124),
            "Z analog gyro has its own scale"
        );
    }

    #[test]
    fn int16_single_sample_uses_the_high_flag_bits() {
        let mut b = vec![0u8; 22];
        b[0] = 1;
        b[1] = 0x01 | 0x04 | 0x10; // the *sample 1* bits: sample 0 stays analog, no mag
        b[8..10].copy_from_slice(&(-13107i16).to_be_bytes()); // accel z
        let Report::Data(r) = decode(Layout::Int16Be, &b).unwrap() else {
            panic!()
        };
        assert_eq!(r.samples().len(), 1);
        let s = r.samples[0];
        assert!(!s.accel_digital && !s.gyro_digital && s.mag_gauss.is_none());
        assert!(close(s.accel_g[2], -13107.0 / 13107.2));
    }

    #[test]
    fn int16_errors_name_the_problem() {
        assert_eq!(decode(Layout::Int16Be, &[]), Err(DecodeError::NoBytes));
        assert_eq!(decode(Layout::Int16Be, &[0, 0, 0, 0]), Ok(Report::Empty));
        assert_eq!(
            decode(Layout::Int16Be, &[3; 60]),
            Err(DecodeError::TooManySamples(3))
        );
        let e = decode(Layout::Int16Be, &[2; 30]).unwrap_err();
        assert_eq!(
            e,
            DecodeError::TooShort {
                layout: Layout::Int16Be,
                n: 2,
                need: 40,
                got: 30
            }
        );
        assert!(e.to_string().contains("30 bytes") && e.to_string().contains("40 needed"));
    }

    #[test]
    fn gpp_replies_are_told_apart_from_data() {
        for layout in [Layout::Int16Be, Layout::Float32Le] {
            assert_eq!(
                decode(layout, &[0x87, 0, 0]),
                Ok(Report::Gpp(GppReply {
                    packet_type: 7,
                    failed: false
                }))
            );
            assert_eq!(
                decode(layout, &[0xc5]),
                Ok(Report::Gpp(GppReply {
                    packet_type: 5,
                    failed: true
                }))
            );
        }
    }

    #[test]
    fn float_report_fields_by_hand() {
        let mut b = vec![0u8; 64];
        b[0] = 0x01;
        b[1..5].copy_from_slice(&70_000u32.to_le_bytes());
        let vals: [f32; 13] = [
            0.01, -0.02, -1.0, 1.5, -2.5, 90.0, 0.2, -0.1, 0.45, 0.0, 0.0, 0.0, 1.0,
        ];
        for (k, v) in vals.iter().enumerate() {
            b[5 + 4 * k..9 + 4 * k].copy_from_slice(&v.to_le_bytes());
        }
        let Report::Data(r) = decode(Layout::Float32Le, &b).unwrap() else {
            panic!()
        };
        assert_eq!((r.counter_ms, r.counter_bits, r.n), (70_000, 32, 1));
        let s = r.samples[0];
        assert_eq!(s.accel_g, [0.01f32 as f64, -0.02f32 as f64, -1.0]);
        assert_eq!(s.gyro_dps, [1.5, -2.5, 90.0]);
        assert_eq!(
            s.mag_gauss,
            Some([0.2f32 as f64, -0.1f32 as f64, 0.45f32 as f64])
        );
        assert_eq!(r.quaternion, Some([0.0, 0.0, 0.0, 1.0]));
        // A NaN in gyro y (byte offset 21) is reported with its offset.
        b[21..25].copy_from_slice(&f32::NAN.to_le_bytes());
        assert_eq!(
            decode(Layout::Float32Le, &b),
            Err(DecodeError::NonFinite(21))
        );
        assert!(matches!(
            decode(Layout::Float32Le, &b[..56]),
            Err(DecodeError::TooShort {
                need: 57,
                got: 56,
                ..
            })
        ));
    }

    proptest! {
        #[test]
        fn arbitrary_bytes_never_panic(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
            for layout in [Layout::Int16Be, Layout::Float32Le] {
                if let Ok(Report::Data(r)) = decode(layout, &bytes) {
                    prop_assert!(r.n >= 1 && r.n <= 2);
                    for s in r.samples() {
                        prop_assert!(s.accel_g.iter().chain(s.gyro_dps.iter()).all(|v| v.is_finite()));
                    }
                }
            }
        }
    }
}
