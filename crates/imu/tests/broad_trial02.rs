//! Real-data check of our Madgwick against BROAD trial 02 (real 9-axis IMU, OptiTrack truth),
//! scored as the dataset's README describes: q_err = q_est * conj(q_gt) in the earth frame,
//! total / heading / inclination angles, RMSE over the `movement == 1` samples.
//! The dataset authors' Madgwick (beta 0.12) scored 1.50 / 1.26 / 0.80 deg with their own
//! `broad_utils.calculateRMSE`, which applies no heading alignment: their filter starts from the
//! first accelerometer + magnetometer sample in the magnetic ENU frame the truth is expressed
//! in. Ours initialises the same way (ROS stateless orientation, ENU), so its heading is not
//! arbitrary and is scored the same way. The README's alternative (heading aligned over the
//! first rest phase) and an alignment over the scored samples are printed beside it for the
//! record (with beta 0.1: 2.25 and 1.22 deg total; the first rest attitude's magnetometer
//! heading is ~0.8 deg off the truth, more than the average over the movement).

use maploc_geom::{ImuSample, MonoTime};
use maploc_imu::{Madgwick, MadgwickParams};
use nalgebra::{Quaternion, UnitQuaternion, Vector3};

struct Row {
    sample: ImuSample,
    gt: Option<UnitQuaternion<f64>>,
    movement: bool,
}

fn load() -> Vec<Row> {
    let path = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../tests/fixtures/broad_trial02/trial02.csv"
    );
    let text = std::fs::read_to_string(path).expect("fixture readable");
    let mut lines = text.lines();
    let header = lines.next().expect("header");
    assert!(header.starts_with("t_s,acc_x_mps2"), "{header}");
    lines
        .enumerate()
        .map(|(i, l)| {
            let v: Vec<f64> = l
                .split(',')
                .map(|x| x.parse().unwrap_or_else(|_| panic!("line {}: {x}", i + 2)))
                .collect();
            assert_eq!(v.len(), 15, "line {}", i + 2);
            let gt = Quaternion::new(v[10], v[11], v[12], v[13]);
            Row {
                sample: ImuSample {
                    t: MonoTime::from_secs_f64(v[0]),
                    accel: Vector3::new(v[1], v[2], v[3]),
                    gyro: Vector3::new(v[4], v[5], v[6]),
                    // µT -> gauss.
                    mag: Some(Vector3::new(v[7], v[8], v[9]) / 100.0),
                },
                gt: v[10]
                    .is_finite()
                    .then(|| UnitQuaternion::from_quaternion(gt)),
                movement: v[14] == 1.0,
            }
        })
        .collect()
}

/// Heading (about earth z) and inclination (remaining tilt) of an earth-frame error
/// `q = q_z(heading) * q_tilt`.
fn heading_inclination(q: &UnitQuaternion<f64>) -> (f64, f64) {
    let (w, z) = (q.w, q.k);
    let heading = 2.0 * z.atan2(w);
    let c = (w * w + z * z).sqrt().min(1.0);
    (heading, 2.0 * c.acos())
}

fn wrap(a: f64) -> f64 {
    (a + std::f64::consts::PI).rem_euclid(2.0 * std::f64::consts::PI) - std::f64::consts::PI
}

struct Score {
    total: f64,
    heading: f64,
    inclination: f64,
}

#[derive(Copy, Clone, PartialEq)]
enum HeadingAlignment {
    /// As the dataset authors' scoring code.
    None,
    /// Remove the circular mean heading error of the first rest phase.
    FirstRest,
    /// Remove the circular mean heading error of the scored (movement) samples.
    OverMovement,
}

fn score(rows: &[Row], params: MadgwickParams, alignment: HeadingAlignment) -> Score {
    let mut f = Madgwick::new(params);
    let est: Vec<UnitQuaternion<f64>> = rows.iter().map(|r| f.update(&r.sample)).collect();
    assert!(f.is_initialized());
    let first_move = rows.iter().position(|r| r.movement).expect("movement");
    let (mut s, mut c) = (0.0, 0.0);
    for (i, (r, q)) in rows.iter().zip(&est).enumerate() {
        let used = match alignment {
            HeadingAlignment::None => false,
            HeadingAlignment::FirstRest => i < first_move,
            HeadingAlignment::OverMovement => r.movement,
        };
        if let (Some(gt), true) = (r.gt, used) {
            let (h, _) = heading_inclination(&(q * gt.inverse()));
            s += h.sin();
            c += h.cos();
        }
    }
    assert!(
        alignment == HeadingAlignment::None || c != 0.0 || s != 0.0,
        "no ground truth to align over"
    );
    let offset = match alignment {
        HeadingAlignment::None => 0.0,
        HeadingAlignment::FirstRest | HeadingAlignment::OverMovement => s.atan2(c),
    };
    let align = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), -offset);
    let (mut tot, mut hea, mut inc, mut n) = (0.0, 0.0, 0.0, 0usize);
    for (r, q) in rows.iter().zip(&est) {
        let (Some(gt), true) = (r.gt, r.movement) else {
            continue;
        };
        let err = align * q * gt.inverse();
        let (h, i) = heading_inclination(&err);
        tot += err.angle().powi(2);
        hea += wrap(h).powi(2);
        inc += i.powi(2);
        n += 1;
    }
    assert!(n > 30_000, "scored {n} samples");
    let rmse = |x: f64| (x / n as f64).sqrt().to_degrees();
    Score {
        total: rmse(tot),
        heading: rmse(hea),
        inclination: rmse(inc),
    }
}

#[test]
fn error_decomposition_known_answers() {
    let yaw = UnitQuaternion::from_axis_angle(&Vector3::z_axis(), 0.3);
    let tilt = UnitQuaternion::from_axis_angle(&Vector3::x_axis(), 0.2);
    let (h, i) = heading_inclination(&(yaw * tilt));
    assert!((h - 0.3).abs() < 1e-12 && (i - 0.2).abs() < 1e-12);
}

#[test]
fn broad_trial02_default_gains_meet_the_target() {
    let rows = load();
    let s = score(&rows, MadgwickParams::default(), HeadingAlignment::None);
    eprintln!(
        "BROAD trial 02, beta 0.1, authors' scoring: total {:.3} deg, heading {:.3} deg, \
         inclination {:.3} deg",
        s.total, s.heading, s.inclination
    );
    let r = score(
        &rows,
        MadgwickParams::default(),
        HeadingAlignment::FirstRest,
    );
    eprintln!(
        "BROAD trial 02, beta 0.1, heading aligned over the first rest phase: total {:.3} deg, \
         heading {:.3} deg, inclination {:.3} deg",
        r.total, r.heading, r.inclination
    );
    let m = score(
        &rows,
        MadgwickParams::default(),
        HeadingAlignment::OverMovement,
    );
    eprintln!(
        "BROAD trial 02, beta 0.1, heading aligned over the movement: total {:.3} deg, \
         heading {:.3} deg, inclination {:.3} deg",
        m.total, m.heading, m.inclination
    );
    assert!(s.total <= 2.0, "total RMSE {:.3} deg", s.total);
    assert!(
        s.inclination <= 1.2,
        "inclination RMSE {:.3} deg",
        s.inclination
    );
    // Alignment only rotates about the vertical: inclination is unchanged.
    assert!((r.inclination - s.inclination).abs() < 1e-6);
}

#[test]
fn broad_trial02_without_magnetometer_keeps_inclination() {
    let rows = load();
    let params = MadgwickParams {
        use_mag: false,
        ..Default::default()
    };
    // IMU-only: heading drifts from an arbitrary start, so only inclination is meaningful.
    let s = score(&rows, params, HeadingAlignment::FirstRest);
    eprintln!(
        "BROAD trial 02, beta 0.1, no mag: inclination {:.3} deg",
        s.inclination
    );
    assert!(
        s.inclination <= 1.2,
        "inclination RMSE {:.3} deg",
        s.inclination
    );
}
