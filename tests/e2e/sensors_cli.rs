//! `maploc ahrs` and `maploc calibrate`, run as a user would, on files with known answers.

use std::path::Path;

use maploc_e2e::{maploc, stderr_failed as failed, stdout_ok as ok};
use maploc_formats::sequence::{read_imu_file, write_imu_file};
use maploc_geom::{ImuRecord, ImuSample, MonoTime};
use maploc_imu::ImuCalibration;
use nalgebra::{UnitQuaternion, Vector3};

fn s(p: &Path) -> &str {
    p.to_str().expect("utf-8 temp path")
}

/// A static recording at attitude `r` (FIX_R_IMU): gravity and a 0.5 G field with 60 deg
/// inclination, plus accelerometer and gyro biases; the orientation column is `column`.
fn static_records(
    r: &UnitQuaternion<f64>,
    n: i64,
    accel_bias: Vector3<f64>,
    gyro_bias: Vector3<f64>,
    mag: bool,
    column: UnitQuaternion<f64>,
) -> Vec<ImuRecord> {
    let inc = 60f64.to_radians();
    let field = Vector3::new(0.0, inc.cos(), -inc.sin()) * 0.5;
    (0..n)
        .map(|k| ImuRecord {
            sample: ImuSample {
                t: MonoTime::from_micros(4_000 * k),
                accel: r.inverse() * Vector3::new(0.0, 0.0, 9.81) + accel_bias,
                gyro: gyro_bias,
                mag: mag.then(|| r.inverse() * field),
            },
            orientation: column,
        })
        .collect()
}

#[test]
fn ahrs_recomputes_the_orientation_of_a_thesis_file() {
    let tmp = tempfile::tempdir().unwrap();
    let (input, output) = (tmp.path().join("in.txt"), tmp.path().join("out.txt"));
    let r = UnitQuaternion::from_euler_angles(0.3, -0.2, 2.0);
    let zero = Vector3::zeros();
    let recs = static_records(&r, 500, zero, zero, true, UnitQuaternion::identity());
    write_imu_file(&input, &recs).unwrap();
    let text = ok(&maploc(&["ahrs", s(&input), s(&output), "--beta", "0.05"]));
    assert!(
        text.contains("500 samples, 500 with magnetometer"),
        "{text}"
    );
    let back = read_imu_file(&output).unwrap();
    assert_eq!(back.len(), 500);
    for (b, a) in back.iter().zip(&recs) {
        assert_eq!(b.sample, a.sample);
        let e = b.orientation.angle_to(&r);
        assert!(e < 1e-6, "{e} {:?} {:?}", b.orientation, r);
    }

    // Without the magnetometer: same gravity direction, heading the filter's own.
    let text = ok(&maploc(&["ahrs", s(&input), s(&output), "--no-mag"]));
    assert!(text.contains("mag ignored"), "{text}");
    let back = read_imu_file(&output).unwrap();
    let up = |q: &UnitQuaternion<f64>| q.inverse() * Vector3::z();
    assert!((up(&back[499].orientation) - up(&r)).norm() < 1e-6);
}

#[test]
fn ahrs_reads_the_broad_layout() {
    let tmp = tempfile::tempdir().unwrap();
    let fixture = concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/fixtures/broad_trial02/trial02.csv"
    );
    let text = std::fs::read_to_string(fixture).unwrap();
    // Header, the first rest phase and the start of the movement (~17 s).
    let head: Vec<&str> = text.lines().take(5001).collect();
    let input = tmp.path().join("broad.csv");
    std::fs::write(&input, head.join("\n") + "\n").unwrap();
    let output = tmp.path().join("imus_data.txt");
    let out = ok(&maploc(&["ahrs", s(&input), s(&output)]));
    assert!(out.contains("(Broad): 5000 samples"), "{out}");
    let back = read_imu_file(&output).unwrap();
    assert_eq!(back.len(), 5000);
    assert_eq!(back[2].sample.t, MonoTime::from_micros(7_000));
    // Against the motion-capture truth (ENU, as our FIX): a few degrees at most.
    let mut worst = 0.0f64;
    for (line, rec) in head[1..].iter().zip(&back) {
        let v: Vec<f64> = line.split(',').map(|x| x.parse().unwrap()).collect();
        if v[10].is_finite() {
            let gt = UnitQuaternion::from_quaternion(nalgebra::Quaternion::new(
                v[10], v[11], v[12], v[13],
            ));
            worst = worst.max(rec.orientation.angle_to(&gt).to_degrees());
        }
    }
    assert!(worst > 0.0 && worst < 6.0, "worst error {worst} deg");
}

#[test]
fn ahrs_errors_name_file_and_line() {
    let tmp = tempfile::tempdir().unwrap();
    let input = tmp.path().join("in.txt");
    std::fs::write(
        &input,
        "imu_1 0 0 0 0 1 0 0 0 0 0 9.8\nimu_2 4 0 0 0 1 0 0 0 0 0 9.8\nimu_3 8 0 0 0 1 0 0\n",
    )
    .unwrap();
    let out = tmp.path().join("out.txt");
    let err = failed(&maploc(&["ahrs", s(&input), s(&out), "--no-mag"]));
    assert!(err.contains("in.txt:3: expected 12 columns"), "{err}");
    // The same torn line without its newline is the thesis recorder's last entry: dropped.
    std::fs::write(
        &input,
        "imu_1 0 0 0 0 1 0 0 0 0 0 9.8\nimu_2 4 0 0 0 1 0 0 0 0 0 9.8\nimu_3 8 0 0 0 1 0 0",
    )
    .unwrap();
    let run = maploc(&["ahrs", s(&input), s(&out), "--no-mag"]);
    assert!(ok(&run).contains("wrote 2 records"));
    let warn = String::from_utf8_lossy(&run.stderr);
    assert!(
        warn.contains("in.txt:3: unterminated last line dropped"),
        "{warn}"
    );
    // A thesis file without magnetometer columns cannot initialise a MARG filter.
    std::fs::write(&input, "imu_1 0 0 0 0 1 0 0 0 0 0 9.8\n").unwrap();
    let err = failed(&maploc(&["ahrs", s(&input), s(&out)]));
    assert!(
        err.contains("never initialised") && err.contains("--no-mag"),
        "{err}"
    );
    let err = failed(&maploc(&["ahrs", s(&input), s(&out), "--beta=-1"]));
    assert!(err.contains("--beta -1"), "{err}");
    let missing = tmp.path().join("nope.txt");
    let err = failed(&maploc(&["ahrs", s(&missing), s(&out)]));
    assert!(err.contains("nope.txt"), "{err}");
}

#[test]
fn calibrate_finds_the_biases_of_a_rest_and_six_position_recording() {
    let tmp = tempfile::tempdir().unwrap();
    let ab = Vector3::new(-0.06, -0.09, -0.075);
    let gb = Vector3::new(0.002, -0.001, 0.0005);
    let r = UnitQuaternion::from_euler_angles(0.1, -0.05, 0.7);
    // The rest recording, in a sequence directory, its orientation column the true attitude.
    let seq = tmp.path().join("sequence_1");
    std::fs::create_dir(&seq).unwrap();
    write_imu_file(
        seq.join("imu_calibration.txt"),
        &static_records(&r, 400, ab, gb, true, r),
    )
    .unwrap();
    std::fs::write(
        seq.join("imu_calibration_params.txt"),
        "Imu_instances: 300\n",
    )
    .unwrap();
    // Six positions: body axis +-i up.
    let mut six = Vec::new();
    for (name, axis, sign) in [
        ("xp", Vector3::x(), 1.0),
        ("xn", Vector3::x(), -1.0),
        ("yp", Vector3::y(), 1.0),
        ("yn", Vector3::y(), -1.0),
        ("zp", Vector3::z(), 1.0),
        ("zn", Vector3::z(), -1.0),
    ] {
        let up = axis * sign;
        let att = UnitQuaternion::rotation_between(&up, &Vector3::z()).unwrap_or_else(|| {
            UnitQuaternion::from_axis_angle(&Vector3::x_axis(), std::f64::consts::PI)
        });
        let path = tmp.path().join(format!("six_{name}.txt"));
        write_imu_file(&path, &static_records(&att, 50, ab, gb, false, att)).unwrap();
        six.push((format!("--six-{name}"), path));
    }
    let cal_path = tmp.path().join("cal.toml");
    let mut args = vec![
        "calibrate".to_owned(),
        s(&seq).to_owned(),
        "-o".into(),
        s(&cal_path).into(),
    ];
    args.extend(six.iter().flat_map(|(f, p)| [f.clone(), s(p).to_owned()]));
    args.extend(["--gravity".into(), "9.81".into()]);
    let argv: Vec<&str> = args.iter().map(String::as_str).collect();
    let text = ok(&maploc(&argv));
    assert!(text.contains("300 samples"), "{text}");
    assert!(
        text.contains("gyro bias            (+0.00200, -0.00100, +0.00050) rad/s"),
        "{text}"
    );
    assert!(
        text.contains("offsets xp + xn      (-0.1200, -0.1800, -0.1500)"),
        "{text}"
    );

    let toml = std::fs::read_to_string(&cal_path).unwrap();
    let cal = ImuCalibration::from_toml(&toml, "cal.toml").unwrap();
    assert_eq!(cal.rest.samples, 300);
    assert!((cal.rest.gyro_bias - gb).norm() < 1e-12);
    assert!((cal.rest.mean_accel_body - (r.inverse() * Vector3::z() * 9.81 + ab)).norm() < 1e-9);
    // The thesis' offset: gravity plus the bias seen in FIX.
    let fix = Vector3::z() * 9.81 + r * ab;
    assert!((cal.rest.mean_specific_force_fix - fix).norm() < 1e-9);
    assert!(cal.rest.accel_std.norm() < 1e-9);
    let sp = cal.six_position.expect("six-position part");
    assert!((sp.accel_bias - ab).norm() < 1e-9);
    assert!((sp.scale - Vector3::repeat(1.0)).norm() < 1e-9);
    assert!(cal.source.contains("imu_calibration.txt") && cal.source.contains("six_zn.txt"));

    // Rest recording only, from the file itself.
    let text = ok(&maploc(&[
        "calibrate",
        s(&seq.join("imu_calibration.txt")),
        "-o",
        s(&cal_path),
    ]));
    assert!(
        text.contains("400 samples") && !text.contains("six-position"),
        "{text}"
    );

    // Swapped six-position files are caught.
    let swapped: Vec<&str> = ["calibrate", s(&seq), "-o", s(&cal_path)]
        .into_iter()
        .chain(["--six-xp", s(&six[0].1), "--six-xn", s(&six[1].1)])
        .chain(["--six-yp", s(&six[4].1), "--six-yn", s(&six[3].1)])
        .chain(["--six-zp", s(&six[2].1), "--six-zn", s(&six[5].1)])
        .collect();
    let err = failed(&maploc(&swapped));
    assert!(err.contains("with +y up reads"), "{err}");
}

#[test]
fn calibrate_errors_name_the_place() {
    let tmp = tempfile::tempdir().unwrap();
    let rest = tmp.path().join("rest.txt");
    std::fs::write(
        &rest,
        "imu_1 0 0 0 0 1 0 0 0 0 0 9.8\nimu_2 4 0 0 0 1 0 zero 0 0 0 9.8\n",
    )
    .unwrap();
    let cal = tmp.path().join("cal.toml");
    let err = failed(&maploc(&["calibrate", s(&rest), "-o", s(&cal)]));
    assert!(err.contains("rest.txt:2: column 8 (wy)"), "{err}");
    std::fs::write(&rest, "").unwrap();
    let err = failed(&maploc(&["calibrate", s(&rest), "-o", s(&cal)]));
    assert!(
        err.contains("rest.txt") && err.contains("no samples"),
        "{err}"
    );
    // The six-position flags come as a set.
    let err = failed(&maploc(&["calibrate", s(&rest), "--six-xp", s(&rest)]));
    assert!(err.contains("--six-xn"), "{err}");
    assert!(!cal.exists());
}
