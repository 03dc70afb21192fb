//! The traces in `tests/traces/` (repository root): hand-built reports checked field by field,
//! and longer traces encoded from simulated motion in both firmware layouts, decoded back
//! within quantization; plus a mid-stream re-plug.
//!
//! Regenerate the simulated ones: `cargo test -p maploc-devices --test traces -- --ignored`.

use std::path::PathBuf;
use std::time::Duration;

use maploc_devices::phidget::decode::{decode, Report};
use maploc_devices::phidget::tracegen::{append_session, SimDevice};
use maploc_devices::phidget::{
    HidDeviceInfo, ImuMounting, Layout, PhidgetConfig, PhidgetImu, Trace, TraceEvent,
    TraceTransport,
};
use maploc_devices::reconnect::{Backoff, LinkEvent, Reconnecting, RecordingSleeper};
use maploc_devices::{ImuSource, SourceError};
use maploc_geom::{ImuSample, MonoTime};
use nalgebra::{Rotation3, Vector3};

const G: f64 = 9.80665;

fn trace_path(name: &str) -> PathBuf {
    PathBuf::from(env!("CARGO_MANIFEST_DIR"))
        .join("../../tests/traces")
        .join(name)
}

fn load(name: &str) -> Trace {
    Trace::load(&trace_path(name)).unwrap_or_else(|e| panic!("{e}"))
}

fn ins(t: &Trace) -> Vec<&[u8]> {
    t.lines
        .iter()
        .filter_map(|l| match &l.event {
            TraceEvent::In(b) => Some(b.as_slice()),
            _ => None,
        })
        .collect()
}

fn close(a: f64, b: f64, tol: f64) -> bool {
    (a - b).abs() <= tol
}

fn run_all<S: ImuSource>(s: &mut S) -> (Vec<ImuSample>, Vec<SourceError>) {
    let (mut ok, mut errs) = (Vec::new(), Vec::new());
    for _ in 0..100_000 {
        match s.next_sample(Duration::from_millis(100)) {
            Ok(x) => ok.push(x),
            Err(SourceError::Ended { .. }) => break,
            Err(e) => errs.push(e),
        }
    }
    (ok, errs)
}

#[test]
fn hand_built_int16_reports_field_by_field() {
    let t = load("handshake_1044_0.trace");
    let r = ins(&t);
    assert_eq!(r.len(), 4);
    let Report::Data(a) = decode(Layout::Int16Be, r[0]).unwrap() else {
        panic!("r0")
    };
    assert_eq!((a.n, a.counter_ms), (1, 260));
    let s = a.samples[0];
    assert!(!s.accel_digital && !s.gyro_digital);
    assert!(close(s.accel_g[2], -0.99998, 1e-5) && s.accel_g[0] == 0.0);
    assert!(close(s.gyro_dps[2], 9.99834, 1e-5));
    let m = s.mag_gauss.unwrap();
    assert!(close(m[0], 0.19998, 1e-5) && m[1] == 0.0 && close(m[2], -0.39996, 1e-5));

    let Report::Data(b) = decode(Layout::Int16Be, r[1]).unwrap() else {
        panic!("r1")
    };
    assert_eq!((b.n, b.counter_ms), (2, 268));
    let (s0, s1) = (b.samples[0], b.samples[1]);
    assert!(s0.accel_digital && s0.gyro_digital && s0.mag_gauss.is_none());
    assert_eq!(s0.accel_g, [1.0, 0.0, -1.0]);
    assert!(close(s0.gyro_dps[2], 100.03, 1e-2));
    assert!(!s1.accel_digital && !s1.gyro_digital);
    assert!(close(s1.gyro_dps[0], -10.0104, 1e-4));
    assert!(close(s1.mag_gauss.unwrap()[1], 0.99990, 1e-5));

    assert!(
        matches!(decode(Layout::Int16Be, r[2]), Ok(Report::Gpp(g)) if g.packet_type == 7 && !g.failed)
    );
    let Report::Data(d) = decode(Layout::Int16Be, r[3]).unwrap() else {
        panic!("r3")
    };
    assert_eq!(d.counter_ms, 280);

    // Through the driver (default config: hybrid + gyro zero + 2 s wait, as the trace's OUTs).
    let mut imu = PhidgetImu::open(TraceTransport::new(t), PhidgetConfig::default()).unwrap();
    let (s, errs) = run_all(&mut imu);
    assert!(errs.is_empty(), "{errs:?}");
    assert_eq!(s.len(), 4);
    assert!(
        close(s[0].accel.z, 0.99998 * G, 1e-4),
        "ROS data_raw: +g up at rest"
    );
    assert!(close(s[0].gyro.z, 9.99834_f64.to_radians(), 1e-7));
    assert!(s[1].mag.is_none() && s[2].mag.is_some());
    let st = imu.stats();
    assert_eq!((st.gpp_replies, st.lost_samples, st.gaps), (1, 2, 1));
    // s0 of the 2-sample report is one period before its counter.
    assert_eq!(s[2].t - s[1].t, 4_000_000);
}

#[test]
fn hand_built_float_reports_field_by_field() {
    let t = load("float_1044_1.trace");
    let r = ins(&t);
    let Report::Data(a) = decode(Layout::Float32Le, r[0]).unwrap() else {
        panic!()
    };
    assert_eq!((a.n, a.counter_ms), (1, 1000));
    let s = a.samples[0];
    assert_eq!(s.accel_g, [0.01f32 as f64, -0.02f32 as f64, -1.0]);
    assert_eq!(s.gyro_dps, [1.5, -2.5, 90.0]);
    assert_eq!(
        s.mag_gauss,
        Some([0.2f32 as f64, -0.1f32 as f64, 0.45f32 as f64])
    );
    assert_eq!(a.quaternion, Some([0.0, 0.0, 0.0, 1.0]));

    let mut imu = PhidgetImu::open(TraceTransport::new(t), PhidgetConfig::default()).unwrap();
    let (s, errs) = run_all(&mut imu);
    assert!(errs.is_empty(), "{errs:?}");
    assert_eq!(s.len(), 2);
    assert!(close(s[0].accel.x, -0.01 * G, 1e-6) && close(s[0].accel.z, G, 1e-6));
    assert!(close(s[1].gyro.z, -45f64.to_radians(), 1e-6));
    assert_eq!(s[1].t - s[0].t, 4_000_000);
}

/// Body-frame motion: yaw 3 sin(2t) (rates to 344 deg/s: past the 300 deg/s analog Z gyro),
/// a 0.5 m circle at 1 rad/s, and a 20 m/s^2 vertical shake at 20 rad/s (past the analog
/// accelerometer's 2.4 g), in a field of (0, 0.22, -0.42) gauss.
fn motion(t: f64) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
    let yaw = 3.0 * (2.0 * t).sin();
    let rate = 6.0 * (2.0 * t).cos();
    let a_world = Vector3::new(-0.5 * t.cos(), -0.5 * t.sin(), -20.0 * (20.0 * t).sin());
    let r = Rotation3::from_axis_angle(&Vector3::z_axis(), yaw);
    let f_body = r.inverse() * (a_world + Vector3::new(0.0, 0.0, G));
    let mag = r.inverse() * Vector3::new(0.0, 0.22, -0.42);
    (f_body, Vector3::new(0.0, 0.0, rate), mag)
}

fn sim_samples(t0_ns: i64, n: usize) -> Vec<ImuSample> {
    (0..n)
        .map(|k| {
            let t = MonoTime(t0_ns + k as i64 * 4_000_000);
            let (a, w, m) = motion(t.as_secs_f64());
            ImuSample {
                t,
                accel: a,
                gyro: w,
                mag: Some(m),
            }
        })
        .collect()
}

const LATENCY_NS: i64 = 1_200_000;

fn device(release: u16, counter_start_ms: u32) -> SimDevice {
    let float = release >= 0x0500;
    SimDevice {
        info: HidDeviceInfo {
            release,
            serial: Some("301234".into()),
            in_len: if float { 57 } else { 40 },
            out_len: if float { 25 } else { 8 },
            path: "sim".into(),
        },
        counter_start_ms,
        latency_ns: LATENCY_NS,
        mag_every_other: !float,
    }
}

/// 2 s of motion after the 2 s gyro-zero wait; the int16 counter starts near its wrap.
fn sim_trace(release: u16) -> Trace {
    let mut t = Trace {
        name: format!("sim {release:04x}"),
        lines: Vec::new(),
    };
    append_session(
        &mut t,
        MonoTime(0),
        &device(release, 64_000),
        &PhidgetConfig::default(),
        &sim_samples(2_004_000_000, 500),
    )
    .unwrap();
    t
}

fn sim_file(release: u16) -> &'static str {
    if release >= 0x0500 {
        "sim_float_1044_1.trace"
    } else {
        "sim_int16_1044_0.trace"
    }
}

#[test]
#[ignore = "writes tests/traces/sim_*.trace; run with --ignored to regenerate"]
fn write_sim_traces() {
    for rel in [0x0402u16, 0x0505] {
        let header = format!(
            "# Simulated PhidgetSpatial (bcdDevice 0x{rel:04x}): 2 s of analytic motion (see motion() in\n\
             # crates/devices/tests/traces.rs) at 250 Hz after the 2 s gyro-zero wait, encoded by\n\
             # maploc_devices::phidget::tracegen. Regenerate: cargo test -p maploc-devices --test traces -- --ignored\n"
        );
        std::fs::write(
            trace_path(sim_file(rel)),
            header + &sim_trace(rel).to_text(),
        )
        .unwrap();
    }
}

fn check_decoded(got: &[ImuSample], want: &[ImuSample], float: bool) {
    assert_eq!(got.len(), want.len());
    // Quantization: digital accel 1/1024 g, digital gyro 0.07 deg/s, mag 1/330 G (half a count each).
    let (ta, tg, tm) = if float {
        (1e-5, 1e-5, 1e-6)
    } else {
        (0.5 / 1024.0 * G, (0.035f64).to_radians(), 0.5 / 330.033)
    };
    let (mut digital_acc, mut mags) = (0, 0);
    for (k, (g, w)) in got.iter().zip(want).enumerate() {
        assert!(
            (g.t - (w.t + LATENCY_NS)).abs() < 100_000,
            "sample {k}: t {} vs {}",
            g.t.0,
            w.t.0
        );
        for i in 0..3 {
            assert!(
                close(g.accel[i], w.accel[i], ta * w.accel[i].abs().max(1.0)),
                "sample {k} accel {i}: {} vs {}",
                g.accel[i],
                w.accel[i]
            );
            assert!(
                close(g.gyro[i], w.gyro[i], tg * w.gyro[i].abs().max(1.0)),
                "sample {k} gyro {i}"
            );
        }
        if w.accel.iter().any(|a| a.abs() > 2.4 * G) {
            digital_acc += 1;
        }
        if let Some(m) = g.mag {
            mags += 1;
            assert!((m - w.mag.unwrap()).abs().max() <= tm, "sample {k} mag");
        }
    }
    assert!(
        digital_acc > 20,
        "the motion exercises the digital accelerometer ({digital_acc})"
    );
    let want_mags = if float { got.len() } else { got.len() / 2 };
    assert_eq!(mags, want_mags);
}

#[test]
fn simulated_traces_decode_back_within_quantization() {
    for rel in [0x0402u16, 0x0505] {
        let t = load(sim_file(rel));
        let mut imu = PhidgetImu::open(TraceTransport::new(t), PhidgetConfig::default()).unwrap();
        let (got, errs) = run_all(&mut imu);
        assert!(errs.is_empty(), "{errs:?}");
        check_decoded(&got, &sim_samples(2_004_000_000, 500), rel >= 0x0500);
        let st = imu.stats();
        assert_eq!(
            (st.lost_samples, st.bad_reports, st.samples),
            (0, 0, 500),
            "{st:?}"
        );
    }
}

#[test]
fn a_mounting_rotation_round_trips_through_the_raw_axes() {
    // Board mounted chips down, rotated 90 deg about z: raw -> body is a proper rotation.
    let cfg = PhidgetConfig {
        mounting: ImuMounting {
            r_body_raw: [[0.0, 1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, -1.0]],
        },
        ..PhidgetConfig::default()
    };
    let want = sim_samples(2_004_000_000, 200);
    let mut t = Trace::default();
    append_session(&mut t, MonoTime(0), &device(0x0505, 0), &cfg, &want).unwrap();
    let mut imu = PhidgetImu::open(TraceTransport::new(t), cfg).unwrap();
    let (got, _) = run_all(&mut imu);
    assert_eq!(got.len(), 200);
    for (g, w) in got.iter().zip(&want) {
        assert!((g.accel - w.accel).abs().max() < 1e-4 && (g.gyro - w.gyro).abs().max() < 1e-5);
    }
}

fn replug_trace() -> Trace {
    let cfg = PhidgetConfig::default();
    let mut t = Trace {
        name: "replug".into(),
        lines: Vec::new(),
    };
    append_session(
        &mut t,
        MonoTime(0),
        &device(0x0402, 0),
        &cfg,
        &sim_samples(2_004_000_000, 250),
    )
    .unwrap();
    // Unplugged 1 ms after the last report; back 0.5 s later; the device clock restarts at 0.
    t.push(MonoTime(3_001_200_000 + 1_000_000), TraceEvent::Detach);
    append_session(
        &mut t,
        MonoTime(3_500_000_000),
        &device(0x0402, 0),
        &cfg,
        &sim_samples(5_504_000_000, 250),
    )
    .unwrap();
    t
}

#[test]
#[ignore = "writes tests/traces/replug_1044_0.trace; run with --ignored to regenerate"]
fn write_replug_trace() {
    let header = "# Simulated PhidgetSpatial 1044_0: 1 s of motion, unplugged, re-plugged 0.5 s later (the driver must\n\
                  # re-send precision + gyro zero), 1 s more. Regenerate: cargo test -p maploc-devices --test traces -- --ignored\n";
    std::fs::write(
        trace_path("replug_1044_0.trace"),
        header.to_string() + &replug_trace().to_text(),
    )
    .unwrap();
}

#[test]
fn mid_stream_replug_recovers_and_counts_the_gap() {
    let t = load("replug_1044_0.trace");
    let imu = PhidgetImu::open(TraceTransport::new(t), PhidgetConfig::default()).unwrap();
    let mut src = Reconnecting::new(imu, Backoff::default(), RecordingSleeper::default(), 20);
    let (got, errs) = run_all(&mut src);
    assert_eq!(got.len(), 500);
    assert_eq!(errs.len(), 1, "{errs:?}");
    assert!(
        matches!(&errs[0], SourceError::Disconnected { device, .. } if device.contains("06c2:0033"))
    );
    assert!(got.windows(2).all(|w| w[1].t > w[0].t));
    let st = src.inner().stats();
    assert_eq!(st.reconnects, 1);
    // Last report at 3.0012 s, first after at 5.5052 s: 626 slots of 4 ms, one is the new sample.
    assert_eq!(st.outage_samples, 625);
    assert_eq!(st.lost_samples, 0);
    let ev = src.take_events();
    assert!(matches!(ev.first(), Some(LinkEvent::Lost { .. })));
    assert_eq!(ev.last(), Some(&LinkEvent::Recovered { attempts: 1 }));
    // After the re-plug the first sample is 2.004 s after the attach (gyro-zero wait again).
    let second: Vec<_> = got.iter().filter(|s| s.t.0 > 4_000_000_000).collect();
    assert_eq!(second.len(), 250);
    assert!((second[0].t.0 - (5_504_000_000 + LATENCY_NS)).abs() < 100_000);
}
