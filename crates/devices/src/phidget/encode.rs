//! The inverse of the decoder: raw samples -> IN report bytes, for both layouts. Used to build
//! test traces from simulated motion and by the scripted handshake mock.

use super::decode::{scale, RawSample};

/// Beyond these the analog chips saturate (ADC span about +-2.5 g; gyro +-400 / +-300 deg/s):
/// a hybrid-mode board hands over to the digital chips.
const ANALOG_ACCEL_MAX_G: f64 = 2.4;
const ANALOG_GYRO_XY_MAX_DPS: f64 = 400.0;
const ANALOG_GYRO_Z_MAX_DPS: f64 = 300.0;

/// Picks the chips a hybrid-mode board would use for this sample (sets the `*_digital` flags).
pub fn hybrid_paths(mut s: RawSample) -> RawSample {
    s.accel_digital = s.accel_g.iter().any(|a| a.abs() > ANALOG_ACCEL_MAX_G);
    s.gyro_digital = s.gyro_dps[0].abs() > ANALOG_GYRO_XY_MAX_DPS
        || s.gyro_dps[1].abs() > ANALOG_GYRO_XY_MAX_DPS
        || s.gyro_dps[2].abs() > ANALOG_GYRO_Z_MAX_DPS;
    s
}

fn count(v: f64, per_unit: f64) -> [u8; 2] {
    // `as` saturates, which is what a clipping sensor does.
    ((v * per_unit).round() as i16).to_be_bytes()
}

/// An int16 big-endian report (firmware 300-499) with `samples` (1 or 2; more are ignored),
/// the 16-bit ms counter of the latest sample, zero-padded to `report_len` (at least the
/// bytes the samples need).
pub fn encode_int16(counter_ms: u16, samples: &[RawSample], report_len: usize) -> Vec<u8> {
    let samples = &samples[..samples.len().min(2)];
    let mut b = vec![0u8; report_len.max(4 + 18 * samples.len())];
    b[0] = samples.len() as u8;
    b[2..4].copy_from_slice(&counter_ms.to_be_bytes());
    let mut flags = 0u8;
    for (i, s) in samples.iter().enumerate() {
        let shift = 1 - i as u32;
        let a = if s.accel_digital {
            flags |= 0x01 << shift;
            scale::ACCEL_DIGITAL
        } else {
            scale::ACCEL_ANALOG
        };
        let (gxy, gz) = if s.gyro_digital {
            flags |= 0x04 << shift;
            (scale::GYRO_DIGITAL, scale::GYRO_DIGITAL)
        } else {
            (scale::GYRO_ANALOG_XY, scale::GYRO_ANALOG_Z)
        };
        let o = 4 + 18 * i;
        let mut put = |k: usize, v: [u8; 2]| b[o + 2 * k..o + 2 * k + 2].copy_from_slice(&v);
        for (k, v) in s.accel_g.iter().enumerate() {
            put(k, count(*v, a));
        }
        put(3, count(s.gyro_dps[0], gxy));
        put(4, count(s.gyro_dps[1], gxy));
        put(5, count(s.gyro_dps[2], gz));
        if let Some(m) = s.mag_gauss {
            flags |= 0x10 << shift;
            for (k, v) in m.iter().enumerate() {
                put(6 + k, count(*v, scale::MAG));
            }
        }
    }
    b[1] = flags;
    b
}

/// A float32 little-endian report (firmware 500-599): one sample, the 32-bit ms counter,
/// the identity quaternion, zero-padded to `report_len` (at least 57). A missing
/// magnetometer is sent as zeros (this generation always carries a value).
pub fn encode_float(counter_ms: u32, s: &RawSample, report_len: usize) -> Vec<u8> {
    let mut b = vec![0u8; report_len.max(57)];
    b[1..5].copy_from_slice(&counter_ms.to_le_bytes());
    let mag = s.mag_gauss.unwrap_or([0.0; 3]);
    let vals = s
        .accel_g
        .iter()
        .chain(s.gyro_dps.iter())
        .chain(mag.iter())
        .map(|v| *v as f32)
        .chain([0.0, 0.0, 0.0, 1.0]);
    for (k, v) in vals.enumerate() {
        b[5 + 4 * k..9 + 4 * k].copy_from_slice(&v.to_le_bytes());
    }
    b
}

#[cfg(test)]
mod tests {
    use super::super::decode::{decode, Report};
    use super::super::protocol::Layout;
    use super::*;
    use proptest::prelude::*;

    fn raw() -> impl Strategy<Value = RawSample> {
        (
            proptest::array::uniform3(-7.9f64..7.9),
            proptest::array::uniform3(-1900.0f64..1900.0),
            proptest::option::of(proptest::array::uniform3(-5.5f64..5.5)),
        )
            .prop_map(|(a, w, m)| {
                hybrid_paths(RawSample {
                    accel_g: a,
                    gyro_dps: w,
                    mag_gauss: m,
                    ..RawSample::default()
                })
            })
    }

    proptest! {
        #[test]
        fn int16_round_trip_within_quantization(a in raw(), b in raw(), counter in any::<u16>()) {
            let bytes = encode_int16(counter, &[a, b], 40);
            let Ok(Report::Data(r)) = decode(Layout::Int16Be, &bytes) else { panic!("decode") };
            prop_assert_eq!(r.counter_ms, u32::from(counter));
            for (got, want) in r.samples().iter().zip([a, b]) {
                prop_assert_eq!(got.accel_digital, want.accel_digital);
                prop_assert_eq!(got.gyro_digital, want.gyro_digital);
                let qa = if want.accel_digital { 0.5 / 1024.0 } else { 0.5 / 13107.2 };
                let qg = if want.gyro_digital { 0.5 / 14.2857 } else { 0.5 / 49.6485 };
                for k in 0..3 {
                    prop_assert!((got.accel_g[k] - want.accel_g[k]).abs() <= qa + 1e-12);
                    prop_assert!((got.gyro_dps[k] - want.gyro_dps[k]).abs() <= qg + 1e-12);
                }
                prop_assert_eq!(got.mag_gauss.is_some(), want.mag_gauss.is_some());
                if let (Some(g), Some(w)) = (got.mag_gauss, want.mag_gauss) {
                    for k in 0..3 {
                        prop_assert!((g[k] - w[k]).abs() <= 0.5 / 330.033 + 1e-12);
                    }
                }
            }
        }

        #[test]
        fn float_round_trip_within_f32(a in raw(), counter in any::<u32>()) {
            let bytes = encode_float(counter, &a, 64);
            let Ok(Report::Data(r)) = decode(Layout::Float32Le, &bytes) else { panic!("decode") };
            prop_assert_eq!(r.counter_ms, counter);
            let s = r.samples[0];
            for k in 0..3 {
                prop_assert!((s.accel_g[k] - a.accel_g[k]).abs() <= 1e-6 * a.accel_g[k].abs().max(1.0));
                prop_assert!((s.gyro_dps[k] - a.gyro_dps[k]).abs() <= 1e-6 * a.gyro_dps[k].abs().max(1.0));
            }
        }
    }

    #[test]
    fn hybrid_hands_over_to_digital_beyond_the_analog_range() {
        let s = hybrid_paths(RawSample {
            accel_g: [0.0, 3.0, 0.0],
            gyro_dps: [0.0, 0.0, 350.0],
            ..RawSample::default()
        });
        assert!(s.accel_digital && s.gyro_digital);
        let s = hybrid_paths(RawSample {
            gyro_dps: [350.0, 0.0, 0.0],
            ..RawSample::default()
        });
        assert!(!s.accel_digital && !s.gyro_digital);
    }
}
