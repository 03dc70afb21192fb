//! Driver tests over scripted traces: the open/configure handshake, clock unwrapping, loss
//! counting, decimation, GPP routing, and recovery from a re-plug.

use std::time::Duration;

use maploc_geom::MonoTime;

use super::decode::RawSample;
use super::driver::{CounterUnwrap, PhidgetConfig, PhidgetImu};
use super::encode::{encode_float, encode_int16};
use super::trace::{Trace, TraceEvent, TraceTransport};
use super::transport::HidDeviceInfo;
use crate::error::SourceError;
use crate::reconnect::{Backoff, LinkEvent, Reconnecting, RecordingSleeper};
use crate::source::ImuSource;

const MS: i64 = 1_000_000;
const T: Duration = Duration::from_millis(50);

fn info(release: u16, in_len: usize) -> HidDeviceInfo {
    HidDeviceInfo {
        release,
        serial: Some("301234".into()),
        in_len,
        out_len: 8,
        path: "mock".into(),
    }
}

fn raw(az_g: f64, gz_dps: f64, mag: Option<[f64; 3]>) -> RawSample {
    RawSample {
        accel_g: [0.0, 0.0, az_g],
        gyro_dps: [0.0, 0.0, gz_dps],
        mag_gauss: mag,
        ..RawSample::default()
    }
}

/// attach + the writes the driver must send for `cfg` on firmware `release`.
fn handshake(tr: &mut Trace, t: i64, release: u16, in_len: usize, cfg: &PhidgetConfig) {
    tr.push(MonoTime(t), TraceEvent::Attach(info(release, in_len)));
    if (400..600).contains(&super::FirmwareVersion::from_bcd_device(release).0) {
        tr.push(
            MonoTime(t),
            TraceEvent::Out(vec![2, cfg.precision as u8, 0, 0, 0, 0, 0, 0]),
        );
    }
    if cfg.zero_gyro {
        tr.push(MonoTime(t), TraceEvent::Out(vec![3, 0, 0, 0, 0, 0, 0, 0]));
    }
}

fn no_zero() -> PhidgetConfig {
    PhidgetConfig {
        zero_gyro: false,
        ..PhidgetConfig::default()
    }
}

fn drain<S: ImuSource>(s: &mut S) -> (Vec<maploc_geom::ImuSample>, Vec<SourceError>) {
    let (mut ok, mut errs) = (Vec::new(), Vec::new());
    for _ in 0..10_000 {
        match s.next_sample(T) {
            Ok(x) => ok.push(x),
            Err(SourceError::Ended { .. }) => break,
            Err(e) => errs.push(e),
        }
    }
    (ok, errs)
}

#[test]
fn open_sends_precision_then_gyro_zero_and_discards_data_during_the_still_wait() {
    let cfg = PhidgetConfig::default();
    let mut tr = Trace::default();
    handshake(&mut tr, 0, 0x0402, 40, &cfg);
    // 2 s still wait: the 500 reports inside it are dropped; the first kept one is at 2004 ms.
    for k in 1..=510i64 {
        let b = encode_int16((k * 4) as u16, &[raw(-1.0, 0.0, None)], 40);
        tr.push(MonoTime(k * 4 * MS), TraceEvent::In(b));
    }
    let mut imu = PhidgetImu::open(TraceTransport::new(tr), cfg).unwrap();
    assert!(imu.name().contains("06c2:0033") && imu.name().contains("301234"));
    assert!(imu.name().contains("firmware 402"), "{}", imu.name());
    let (samples, errs) = drain(&mut imu);
    assert!(errs.is_empty(), "{errs:?}");
    let st = imu.stats();
    assert_eq!(st.discarded_while_zeroing, 500);
    assert_eq!(samples.len(), 10);
    assert!(
        (samples[0].accel.z - 9.80665).abs() < 1e-3,
        "specific force up at rest"
    );
    assert_eq!(st.lost_samples, 0);
}

#[test]
fn a_1042_gets_no_precision_command_and_a_wrong_write_names_the_trace_line() {
    // Firmware 302 (1042): only the zero-gyro command.
    let cfg = PhidgetConfig {
        gyro_zero_wait_ms: 0,
        ..PhidgetConfig::default()
    };
    let mut tr = Trace::default();
    handshake(&mut tr, 0, 0x0302, 22, &cfg);
    assert_eq!(tr.lines.len(), 2);
    assert!(PhidgetImu::open(TraceTransport::new(tr), cfg.clone()).is_ok());

    // A script expecting "high precision" while the config says hybrid.
    let text = "0 attach release=0x0402 serial=- in=40 out=8\n0 out 0201000000000000\n";
    let tr = Trace::parse(text, "hs.trace").unwrap();
    let e = PhidgetImu::open(TraceTransport::new(tr), cfg)
        .err()
        .expect("mismatch")
        .to_string();
    assert!(
        e.contains("hs.trace line 2") && e.contains("0200000000000000"),
        "{e}"
    );
}

#[test]
fn unsupported_firmware_and_bad_config_are_clear_errors() {
    let mut tr = Trace::default();
    tr.push(MonoTime(0), TraceEvent::Attach(info(0x0001, 61)));
    let e = PhidgetImu::open(TraceTransport::new(tr), no_zero())
        .err()
        .unwrap()
        .to_string();
    assert!(
        e.contains("06c2:0033") && e.contains("firmware version 100"),
        "{e}"
    );

    let cfg = PhidgetConfig {
        data_interval_ms: 6,
        ..PhidgetConfig::default()
    };
    let e = PhidgetImu::open(TraceTransport::new(Trace::default()), cfg)
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("phidget.data_interval_ms = 6"), "{e}");

    let e = PhidgetImu::open(TraceTransport::new(Trace::default()), no_zero())
        .err()
        .unwrap();
    assert!(
        matches!(&e, SourceError::Disconnected { detail, .. } if detail.contains("06c2:0033")),
        "{e}"
    );

    let mut tr = Trace::default();
    tr.push(MonoTime(0), TraceEvent::Attach(info(0x0402, 12)));
    let e = PhidgetImu::open(TraceTransport::new(tr), no_zero())
        .err()
        .unwrap()
        .to_string();
    assert!(e.contains("IN report length 12"), "{e}");
}

#[test]
fn counter_wraps_are_unwrapped_and_jumps_counted_as_lost() {
    let mut tr = Trace::default();
    let cfg = no_zero();
    handshake(&mut tr, 0, 0x0402, 40, &cfg);
    // counters: 65528, 65532, 0 (wrap), 12 (two samples lost), a two-sample report at 20.
    let reports: [(u16, i64, usize); 5] = [
        (65528, 4, 1),
        (65532, 8, 1),
        (0, 12, 1),
        (12, 24, 1),
        (20, 32, 2),
    ];
    for (c, t_ms, n) in reports {
        let s = [raw(-1.0, 0.0, None), raw(-1.0, 10.0, None)];
        tr.push(
            MonoTime(t_ms * MS),
            TraceEvent::In(encode_int16(c, &s[..n], 40)),
        );
    }
    let mut imu = PhidgetImu::open(TraceTransport::new(tr), cfg).unwrap();
    let (s, errs) = drain(&mut imu);
    assert!(errs.is_empty());
    assert_eq!(s.len(), 6);
    let dt: Vec<i64> = s.windows(2).map(|w| (w[1].t - w[0].t) / MS).collect();
    // Device time: 65528, 65532, 65536, 65548, 65552 and 65556 (the 2-sample report).
    assert_eq!(dt, [4, 4, 12, 4, 4]);
    let st = imu.stats();
    assert_eq!((st.lost_samples, st.gaps, st.samples), (2, 1, 6));
}

#[test]
fn unwrap_uses_host_time_for_gaps_longer_than_a_wrap() {
    let mut u = CounterUnwrap::default();
    u.step(100, 16, 1, MonoTime(0));
    // 70 s later the 16-bit counter reads 100 + 70000 - 65536.
    let s = u.step(100 + 70_000 - 65_536, 16, 1, MonoTime(70_000 * MS));
    assert_eq!(s.total_ms, 100 + 70_000);
    assert_eq!(s.lost, 70_000 / 4 - 1);
    // A counter far ahead of host time: the device restarted.
    let s = u.step(40_000, 16, 1, MonoTime(70_004 * MS));
    assert!(s.restarted);
}

#[test]
fn gpp_replies_empty_short_and_bad_reports_are_counted_not_emitted() {
    let mut tr = Trace::default();
    let cfg = no_zero();
    handshake(&mut tr, 0, 0x0402, 40, &cfg);
    let ok = |c: u16| encode_int16(c, &[raw(-1.0, 0.0, Some([0.1, 0.2, 0.3]))], 40);
    tr.push(MonoTime(4 * MS), TraceEvent::In(ok(4)));
    let mut gpp = vec![0u8; 40];
    gpp[0] = 0xc7; // failed reply to packet type 7
    tr.push(MonoTime(5 * MS), TraceEvent::In(gpp));
    tr.push(MonoTime(6 * MS), TraceEvent::In(vec![0u8; 40])); // N = 0
    tr.push(MonoTime(7 * MS), TraceEvent::In(vec![1u8; 20])); // short read
    tr.push(MonoTime(7 * MS), TraceEvent::In(vec![9u8; 40])); // N = 9
    tr.push(MonoTime(8 * MS), TraceEvent::In(ok(8)));
    let mut imu = PhidgetImu::open(TraceTransport::new(tr), cfg).unwrap();
    let (s, _) = drain(&mut imu);
    assert_eq!(s.len(), 2);
    let m = s[0].mag.unwrap();
    assert!((m.y - 66.0 / 330.033).abs() < 1e-9, "mag in gauss: {m:?}");
    let st = imu.stats();
    assert_eq!(
        (
            st.gpp_replies,
            st.gpp_failures,
            st.empty_reports,
            st.short_reports,
            st.bad_reports
        ),
        (1, 1, 1, 1, 1)
    );
}

#[test]
fn host_side_decimation_averages_to_the_data_interval() {
    let cfg = PhidgetConfig {
        data_interval_ms: 8,
        ..no_zero()
    };
    let mut tr = Trace::default();
    handshake(&mut tr, 0, 0x0505, 64, &cfg);
    for k in 1..=4u32 {
        let mag = (k % 2 == 1).then_some([0.2 * k as f64, 0.0, 0.0]);
        let b = encode_float(k * 4, &raw(-1.0, 10.0 * k as f64, mag), 64);
        tr.push(MonoTime(i64::from(k) * 4 * MS), TraceEvent::In(b));
    }
    let mut imu = PhidgetImu::open(TraceTransport::new(tr), cfg).unwrap();
    let (s, _) = drain(&mut imu);
    assert_eq!(s.len(), 2);
    // gyro z mean of 10 and 20 deg/s = 15 deg/s.
    assert!((s[0].gyro.z - 15f64.to_radians()).abs() < 1e-6);
    assert!((s[1].gyro.z - 35f64.to_radians()).abs() < 1e-6);
    // The float layout always carries a mag value: the encoder sent 0 for "none".
    assert!((s[0].mag.unwrap().x - 0.1).abs() < 1e-6);
    assert_eq!(s[1].t - s[0].t, 8 * MS);
}

#[test]
fn a_replug_after_set_zero_gyro_false_sends_no_gyro_zeroing() {
    let first = PhidgetConfig {
        gyro_zero_wait_ms: 0,
        ..PhidgetConfig::default()
    };
    let mut tr = Trace::default();
    handshake(&mut tr, 0, 0x0402, 40, &first);
    for k in 1..=5i64 {
        let b = encode_int16((k * 4) as u16, &[raw(-1.0, 0.0, None)], 40);
        tr.push(MonoTime(k * 4 * MS), TraceEvent::In(b));
    }
    tr.push(MonoTime(50 * MS), TraceEvent::Detach);
    // The re-plug's handshake has the precision command only: a zeroing write would not match.
    handshake(&mut tr, 500 * MS, 0x0402, 40, &no_zero());
    for k in 1..=5i64 {
        let b = encode_int16((k * 4) as u16, &[raw(-1.0, 0.0, None)], 40);
        tr.push(MonoTime(500 * MS + k * 4 * MS), TraceEvent::In(b));
    }
    let mut imu = PhidgetImu::open(TraceTransport::new(tr), first).unwrap();
    imu.set_zero_gyro(false);
    let mut src = Reconnecting::new(imu, Backoff::default(), RecordingSleeper::default(), 5);
    let (s, errs) = drain(&mut src);
    assert_eq!(s.len(), 10, "both stretches delivered: {errs:?}");
    assert_eq!(src.inner().stats().reconnects, 1);
}

#[test]
fn replug_mid_stream_resends_the_config_and_counts_the_gap() {
    let cfg = PhidgetConfig {
        gyro_zero_wait_ms: 0,
        ..PhidgetConfig::default()
    };
    let mut tr = Trace::default();
    handshake(&mut tr, 0, 0x0402, 40, &cfg);
    for k in 1..=25i64 {
        let b = encode_int16((k * 4) as u16, &[raw(-1.0, 0.0, None)], 40);
        tr.push(MonoTime(k * 4 * MS), TraceEvent::In(b));
    }
    tr.push(MonoTime(150 * MS), TraceEvent::Detach);
    // Back 1 s after the last report; the device clock restarted at 0.
    handshake(&mut tr, 1000 * MS, 0x0402, 40, &cfg);
    for k in 1..=25i64 {
        let b = encode_int16((k * 4) as u16, &[raw(-1.0, 0.0, None)], 40);
        tr.push(MonoTime(1000 * MS + k * 4 * MS), TraceEvent::In(b));
    }
    let imu = PhidgetImu::open(TraceTransport::new(tr), cfg).unwrap();
    let mut src = Reconnecting::new(imu, Backoff::default(), RecordingSleeper::default(), 5);
    let (s, errs) = drain(&mut src);
    assert_eq!(s.len(), 50);
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(
        matches!(&errs[0], SourceError::Disconnected { detail, .. } if detail.contains("detached"))
    );
    assert!(
        s.windows(2).all(|w| w[1].t > w[0].t),
        "stamps stay monotonic"
    );
    let st = src.inner().stats();
    assert_eq!(st.reconnects, 1);
    // 100 ms .. 1004 ms: 226 slots of 4 ms, one of which is the first new sample.
    assert_eq!(st.outage_samples, 225);
    assert_eq!(st.lost_samples, 0);
    let ev = src.take_events();
    assert!(matches!(ev[0], LinkEvent::Lost { .. }));
    assert_eq!(ev.last(), Some(&LinkEvent::Recovered { attempts: 1 }));
    assert_eq!(src.sleeper().slept, [Duration::from_millis(100)]);
}

#[test]
fn a_source_started_before_its_device_opens_it_when_it_appears() {
    let cfg = no_zero();
    let mut tr = Trace::default();
    // The board is plugged in 3 s after the daemon started.
    handshake(&mut tr, 3000 * MS, 0x0402, 40, &cfg);
    for k in 1..=3i64 {
        let b = encode_int16((k * 4) as u16, &[raw(-1.0, 0.0, None)], 40);
        tr.push(MonoTime(3000 * MS + k * 4 * MS), TraceEvent::In(b));
    }
    let imu = PhidgetImu::closed(TraceTransport::new(tr), cfg).unwrap();
    let mut src = Reconnecting::new(imu, Backoff::default(), RecordingSleeper::default(), 5);
    let (s, errs) = drain(&mut src);
    assert_eq!(s.len(), 3);
    assert!(
        matches!(&errs[..], [SourceError::Disconnected { detail, .. }] if detail.contains("not open")),
        "{errs:?}"
    );
    assert_eq!(src.inner().stats().reconnects, 1);
    assert_eq!(
        src.inner().stats().outage_samples,
        0,
        "no stream before the first open"
    );
}
