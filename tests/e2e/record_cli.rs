//! `maploc record` as the "loses nothing" asks: killed (SIGKILL) at seeded random
//! moments and cut off by an emulated power cut (only what was synced survives), each folder
//! reads back with every line whole, `parameters.txt` at most one second behind the files, and
//! `replay` runs on it. Small frames and a short flight keep it to a few seconds.

use std::io::{BufRead, BufReader};
use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::Duration;

use maploc_e2e::{maploc, maploc_binary, stdout_ok};

/// Seeded moments in `[lo, hi)` seconds (splitmix64: no RNG crate needed for 20 numbers).
pub(crate) fn moments(seed: u64, n: usize, lo: f64, hi: f64) -> Vec<f64> {
    let mut x = seed;
    (0..n)
        .map(|_| {
            x = x.wrapping_add(0x9e37_79b9_7f4a_7c15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xbf58_476d_1ce4_e5b9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94d0_49bb_1331_11eb);
            z ^= z >> 31;
            lo + (hi - lo) * (z >> 11) as f64 / (1u64 << 53) as f64
        })
        .collect()
}

/// Times (ms) of an index file's lines, the second column.
fn times_ms(path: &Path) -> Vec<f64> {
    let text = std::fs::read_to_string(path).unwrap();
    text.lines()
        .map(|l| {
            let field = l.split_whitespace().nth(1).unwrap_or_else(|| {
                // `cloud_<k>.pcd <t>` and `imu_<k> <t> ...` both have the time second.
                panic!("{}: line without a time: {l:?}", path.display())
            });
            field.parse().unwrap()
        })
        .collect()
}

/// What a cut recording folder must show; returns (IMU lines read, frames read).
pub(crate) fn check_cut_folder(map_dir: &Path, what: &str) -> (usize, usize) {
    let dir = map_dir.join("sequence_1");
    for f in [
        "imus_data.txt",
        "clouds_data.txt",
        "parameters.txt",
        "imu_calibration.txt",
        "imu_calibration_params.txt",
        "origin.txt",
    ] {
        let p = dir.join(f);
        if let Ok(text) = std::fs::read_to_string(&p) {
            assert!(
                text.is_empty() || text.ends_with('\n'),
                "{what}: {f} ends in a torn line"
            );
        } else {
            assert!(
                !matches!(f, "imus_data.txt" | "clouds_data.txt" | "origin.txt"),
                "{what}: {f} is missing"
            );
        }
    }
    let (seq, warnings) = maploc_formats::sequence::read_sequence_with_warnings(map_dir, 1)
        .unwrap_or_else(|e| panic!("{what}: {e}"));
    assert!(
        !warnings.iter().any(|w| w.contains("unterminated")),
        "{what}: {warnings:?}"
    );
    // parameters.txt at most one second behind the files: the last line's time minus the
    // last counted line's (or the first line's, before the first count).
    let counts = std::fs::read_to_string(dir.join("parameters.txt"))
        .map(|t| {
            t.lines()
                .map(|l| {
                    l.split(':')
                        .nth(1)
                        .unwrap()
                        .trim()
                        .parse::<usize>()
                        .unwrap()
                })
                .collect::<Vec<_>>()
        })
        .unwrap_or_else(|_| vec![0, 0]);
    for (file, counted) in [("clouds_data.txt", counts[0]), ("imus_data.txt", counts[1])] {
        let t = times_ms(&dir.join(file));
        assert!(
            counted <= t.len(),
            "{what}: {file} counts {counted} of {}",
            t.len()
        );
        if let Some(last) = t.last() {
            let from = if counted == 0 { t[0] } else { t[counted - 1] };
            let lag_s = (last - from) * 1e-3;
            assert!(
                lag_s <= 1.0,
                "{what}: parameters.txt is {lag_s:.3} s behind {file}"
            );
        }
    }
    if counts != [0, 0] {
        assert_eq!(seq.imu.len(), counts[1], "{what}: the counted IMU lines");
    }
    (seq.imu.len(), seq.frames.len())
}

/// `replay` on the folder ends well.
pub(crate) fn replay_ok(map_dir: &Path, what: &str) {
    let out = maploc(&[
        "replay",
        map_dir.to_str().unwrap(),
        "-s",
        "1",
        "--out",
        map_dir.join("replay").to_str().unwrap(),
    ]);
    assert!(
        out.status.success(),
        "{what}: replay failed\n{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

/// Small and short: 80x60 frames at 10 Hz (replaying them is most of the test's CPU), 2.5 s of
/// flight after a 0.3 s rest segment.
const SIM: &[&str] = &[
    "--source",
    "sim",
    "--sim-rate",
    "10",
    "--sim-duration",
    "2.5",
    "--sim-resolution",
    "80x60",
    "--sim-map-spacing",
    "0.1",
    "--rest",
    "0.3",
];

/// Starts `maploc record` and kills it `after_s` after it says it is recording.
fn record_and_kill(map_dir: PathBuf, after_s: f64) {
    let mut child = Command::new(maploc_binary())
        .args([&["record", map_dir.to_str().unwrap()], SIM].concat())
        .stdout(Stdio::piped())
        .stderr(Stdio::null())
        .spawn()
        .expect("maploc record starts");
    let stdout = child.stdout.take().unwrap();
    let mut lines = BufReader::new(stdout).lines();
    let started = lines
        .by_ref()
        .map_while(Result::ok)
        .any(|l| l.starts_with("record: recording to"));
    assert!(started, "maploc record never started recording");
    std::thread::sleep(Duration::from_secs_f64(after_s));
    child.kill().unwrap(); // SIGKILL
    let _ = child.wait();
}

#[test]
fn sigkill_at_20_seeded_moments_leaves_folders_that_read_and_replay() {
    let seed = 16;
    // From the first sync (0.5 s) to the end of the flight.
    let at = moments(seed, 20, 0.7, 2.6);
    println!("SIGKILL moments after `recording to`, seed {seed}: {at:.3?}");
    let tmp = tempfile::tempdir().unwrap();
    let dirs: Vec<PathBuf> = (0..at.len())
        .map(|i| tmp.path().join(format!("kill_{i}")))
        .collect();
    // All at once: they sleep more than they compute.
    for chunk in dirs.iter().zip(&at).collect::<Vec<_>>().chunks(20) {
        std::thread::scope(|s| {
            for (dir, t) in chunk {
                let dir = (*dir).clone();
                let t = **t;
                s.spawn(move || record_and_kill(dir, t));
            }
        });
    }
    for chunk in dirs.iter().zip(&at).collect::<Vec<_>>().chunks(2) {
        std::thread::scope(|s| {
            for (dir, t) in chunk {
                s.spawn(move || {
                    let what = format!("killed at {t:.3} s");
                    let (imu, frames) = check_cut_folder(dir, &what);
                    println!("{what}: {imu} IMU samples and {frames} frames read back");
                    replay_ok(dir, &what);
                });
            }
        });
    }
}

#[test]
fn a_finished_recording_counts_every_line_and_replays() {
    let tmp = tempfile::tempdir().unwrap();
    let d = tmp.path().to_str().unwrap();
    let out = stdout_ok(&maploc(
        &[
            &[
                "record",
                d,
                "--depth-format",
                "pcd",
                "--duration",
                "1.5",
                "--traces",
            ],
            SIM,
        ]
        .concat(),
    ));
    assert!(out.contains("record summary: recorded"), "{out}");
    let dir = tmp.path().join("sequence_1");
    assert!(dir.join("clouds/cloud_1.pcd").is_file());
    check_synthetic_trace(&dir);
    let (imu, frames) = check_cut_folder(tmp.path(), "finished");
    let params = std::fs::read_to_string(dir.join("parameters.txt")).unwrap();
    assert_eq!(
        params,
        format!("Cld_instances: {frames}\nImu_instances: {imu}\n")
    );
    assert_eq!(
        std::fs::read_to_string(dir.join("imus_data.txt"))
            .unwrap()
            .lines()
            .count(),
        imu,
        "a finished recording counts every line"
    );
    assert!(imu > 200 && frames > 8, "{imu} IMU, {frames} frames");
    replay_ok(tmp.path(), "finished");
    // A second recording into the same sequence is refused, naming the file.
    let again = maploc(&[&["record", d], SIM].concat());
    assert!(!again.status.success());
    let e = String::from_utf8_lossy(&again.stderr);
    assert!(
        e.contains("sequence_1/clouds_data.txt") && e.contains("already exists"),
        "{e}"
    );
}

/// The recorder in-process over the power-cut layer, fed by the simulator in real time; at
/// 20 seeded moments the layer is cut: only what was synced is written out, and must read,
/// lag and replay as after a SIGKILL.
#[test]
fn a_power_cut_at_20_seeded_moments_keeps_only_synced_data_and_it_reads_and_replays() {
    use std::sync::atomic::{AtomicBool, AtomicU64};
    use std::sync::Arc;

    use maploc_formats::storage::PowerCut;
    use maploc_rt::record::{self, RecordParams};
    use maploc_rt::{depth_frames_of, PacedDepth, PacedImu, Pacer};

    let mut sc = maploc_sim::SimConfig::small(maploc_sim::TrajectoryKind::Figure8, 2.0);
    sc.camera.width = 80;
    sc.camera.height = 60;
    sc.map.spacing_m = 0.1;
    sc.imu.calibration_s = 0.3;
    let sim = maploc_sim::simulate(&sc).unwrap();
    let tmp = tempfile::tempdir().unwrap();
    let map = tmp.path().join("map.pcd");
    maploc_formats::pcd::write_pcd(&map, &sim.map, maploc_formats::pcd::Encoding::Binary).unwrap();

    // The rest recording, on the flight's clock just before it, then the flight.
    let seq = &sim.sequence;
    let period = seq.imu[1].sample.t - seq.imu[0].sample.t;
    let n_rest = seq.calibration.len() as i64;
    let mut imu: Vec<_> = seq
        .calibration
        .iter()
        .enumerate()
        .map(|(k, r)| maploc_geom::ImuSample {
            t: seq.imu[0].sample.t + (k as i64 - n_rest) * period,
            ..r.sample
        })
        .collect();
    imu.extend(seq.imu.iter().map(|r| r.sample));
    let depth = depth_frames_of(seq).unwrap();
    let frame_size = (depth[0].width, depth[0].height);
    let pacer = Pacer::starting_in(Duration::from_millis(50), imu[0].t, 1.0);

    let root = Path::new("/powercut");
    let fs = PowerCut::new(root);
    let recorder = record::start(
        RecordParams {
            map_dir: root.join("map"),
            sequence: 1,
            format: maploc_formats::sequence::CloudFormat::Pcd,
            range: Default::default(),
            rest_s: 0.3,
            origin: Some(seq.origin),
            frame_size,
            given_rest: Vec::new(),
            traces: false,
        },
        Arc::new(fs.clone()),
        |line| eprintln!("record: {line}"),
    )
    .unwrap();
    let seed = 1616;
    let mut at = moments(seed, 20, 0.7, 2.2);
    at.sort_by(f64::total_cmp);
    println!("power cuts after the start, seed {seed}: {at:.3?}");
    let stop = AtomicBool::new(false);
    let (n_imu, n_frames) = (AtomicU64::new(0), AtomicU64::new(0));
    let started = std::time::Instant::now();
    let mut lost = Vec::new();
    let cuts: Vec<PathBuf> = std::thread::scope(|s| {
        let (stop, n_imu, n_frames) = (&stop, &n_imu, &n_frames);
        let madgwick = maploc_imu::Madgwick::new(maploc_imu::MadgwickParams::default());
        let imu_source = PacedImu::new("sim", imu, pacer);
        let depth_source = PacedDepth::new("sim", depth, pacer);
        let (imu_tap, frame_tap) = (recorder.imu, recorder.frames);
        s.spawn(move || record::imu_record_loop(imu_source, madgwick, imu_tap, stop, n_imu));
        s.spawn(move || {
            record::depth_record_loop(depth_source, frame_tap, frame_size, stop, n_frames)
        });
        let mut cuts = Vec::new();
        for (i, t) in at.iter().enumerate() {
            let left = Duration::from_secs_f64(*t).saturating_sub(started.elapsed());
            std::thread::sleep(left);
            lost.push(fs.unsynced_bytes());
            let out = tmp.path().join(format!("cut_{i}"));
            fs.materialize(&out).unwrap();
            std::fs::copy(&map, out.join("map/map.pcd")).unwrap();
            cuts.push(out.join("map"));
        }
        stop.store(true, std::sync::atomic::Ordering::SeqCst);
        cuts
    });
    let summary = record::wait(recorder.writer);
    assert_eq!(summary.stopped, None);
    assert!(
        lost.iter().any(|&b| b > 0),
        "the cuts discard unsynced bytes: {lost:?}"
    );
    // Cuts between the same two syncs leave the same folder: each is read, and replay runs
    // once per distinct folder.
    let mut distinct = std::collections::BTreeMap::new();
    for (dir, t) in cuts.iter().zip(&at) {
        let what = format!("power cut at {t:.3} s");
        let (imu, frames) = check_cut_folder(dir, &what);
        println!("{what}: {imu} IMU samples and {frames} frames read back");
        let state: Vec<Vec<u8>> = ["imus_data.txt", "clouds_data.txt", "parameters.txt"]
            .iter()
            .map(|f| std::fs::read(dir.join("sequence_1").join(f)).unwrap_or_default())
            .collect();
        distinct.entry(state).or_insert((dir, what));
    }
    println!("{} distinct folders replayed", distinct.len());
    assert!(distinct.len() >= 2, "cuts across several syncs");
    let distinct: Vec<_> = distinct.into_values().collect();
    for chunk in distinct.chunks(2) {
        std::thread::scope(|s| {
            for (dir, what) in chunk {
                s.spawn(move || replay_ok(dir, what));
            }
        });
    }
}

/// `--traces` without a device: the trace decodes, through the real driver, to the recorded
/// samples.
fn check_synthetic_trace(dir: &Path) {
    use maploc_devices::phidget::{PhidgetConfig, PhidgetImu, Trace, TraceTransport};
    use maploc_devices::ImuSource;
    let trace = Trace::load(&dir.join("phidget_trace.txt")).unwrap();
    let recorded = maploc_formats::sequence::read_imu_file(dir.join("imus_data.txt")).unwrap();
    let cfg = PhidgetConfig {
        zero_gyro: false,
        ..PhidgetConfig::default()
    };
    let mut imu = PhidgetImu::open(TraceTransport::new(trace), cfg).unwrap();
    let mut decoded = Vec::new();
    while let Ok(s) = imu.next_sample(Duration::from_secs(1)) {
        decoded.push(s);
    }
    assert_eq!(
        decoded.len(),
        recorded.len(),
        "one sample per recorded line"
    );
    for (d, r) in decoded.iter().zip(&recorded) {
        // The 1044_1 sends float32: the values come back to float precision.
        assert!((d.accel - r.sample.accel).norm() < 1e-4, "{d:?} vs {r:?}");
        assert!((d.gyro - r.sample.gyro).norm() < 1e-5, "{d:?} vs {r:?}");
    }
}
