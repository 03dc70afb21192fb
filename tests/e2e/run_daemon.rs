//! `maploc run` as an autopilot sees it: the daemon on a recorded or simulated sequence, its
//! UDP stream decoded by the `mavlink` crate (CRC checked), counted on the messages' own
//! `time_usec` (no wall-clock thresholds), and its poses turned back into MAP and compared with
//! `replay` on the same sequence.

use std::net::{SocketAddr, UdpSocket};
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::Mutex;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{
    MavEstimatorType, MavFrame, MavMessage, MavState, HEARTBEAT_DATA, ODOMETRY_DATA, TIMESYNC_DATA,
};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use nalgebra::{Matrix3, Quaternion, UnitQuaternion, Vector3};

use maploc_e2e::{maploc, maploc_binary, stdout_ok};

/// One daemon at a time: each pins its threads, and two would share the cores.
pub(crate) static ONE_DAEMON: Mutex<()> = Mutex::new(());

pub(crate) fn simulate(dir: &Path, extra: &[&str]) {
    let d = dir.to_str().unwrap();
    let args = [&["simulate", d, "--resolution", "320x240"], extra].concat();
    stdout_ok(&maploc(&args));
}

#[derive(Default)]
pub(crate) struct Stream {
    pub(crate) odometry: Vec<(MavHeader, ODOMETRY_DATA)>,
    pub(crate) heartbeats: Vec<(MavHeader, HEARTBEAT_DATA)>,
    timesync: Vec<TIMESYNC_DATA>,
    other: usize,
    pub(crate) undecodable: usize,
    daemon: Option<SocketAddr>,
}

impl Stream {
    fn take(&mut self, bytes: &[u8], from: SocketAddr) {
        self.daemon = Some(from);
        match MavlinkReader::new(bytes).read_message::<MavMessage>(MavlinkVersion::V2) {
            Ok((h, MavMessage::ODOMETRY(o))) => self.odometry.push((h, o)),
            Ok((h, MavMessage::HEARTBEAT(b))) => self.heartbeats.push((h, b)),
            Ok((_, MavMessage::TIMESYNC(t))) => self.timesync.push(t),
            Ok(_) => self.other += 1,
            Err(_) => self.undecodable += 1,
        }
    }

    /// Stream time covered by ODOMETRY, seconds.
    fn span_s(&self) -> f64 {
        let t = |o: &ODOMETRY_DATA| o.time_usec as f64 * 1e-6;
        t(&self.odometry.last().unwrap().1) - t(&self.odometry.first().unwrap().1)
    }
}

fn spawn_run(args: &[&str], target: SocketAddr) -> Child {
    let target = format!("udp:{target}");
    Command::new(maploc_binary())
        .args([&["run", "--mavlink", &target], args].concat())
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("maploc run starts")
}

/// Receives until the daemon exits (or `limit`), calling `each` after every datagram.
pub(crate) fn collect(
    child: &mut Child,
    socket: &UdpSocket,
    limit: Duration,
    mut each: impl FnMut(&mut Stream, &mut Child),
) -> (Stream, std::process::Output) {
    socket
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let mut stream = Stream::default();
    let mut buf = [0u8; 2048];
    let start = Instant::now();
    loop {
        match socket.recv_from(&mut buf) {
            Ok((n, from)) => {
                stream.take(&buf[..n], from);
                each(&mut stream, child);
            }
            Err(_) => {
                if child.try_wait().unwrap().is_some() {
                    break;
                }
            }
        }
        if start.elapsed() > limit {
            let _ = child.kill();
            break;
        }
    }
    let out = std::mem::replace(child, Command::new("true").spawn().unwrap());
    (stream, out.wait_with_output().unwrap())
}

/// `(q_map_local, host ns of recording t, recording t ns)` from the daemon's start lines.
pub(crate) fn start_lines(stdout: &str) -> (UnitQuaternion<f64>, i64, i64) {
    let line = stdout
        .lines()
        .find(|l| l.contains("q_map_local = ("))
        .unwrap_or_else(|| panic!("no frame line in\n{stdout}"));
    let inside = &line[line.find("= (").unwrap() + 3..line.find(')').unwrap()];
    let q: Vec<f64> = inside
        .split(',')
        .map(|v| v.trim().parse().unwrap())
        .collect();
    let q = UnitQuaternion::from_quaternion(Quaternion::new(q[0], q[1], q[2], q[3]));
    let clock = stdout
        .lines()
        .find(|l| l.starts_with("run: clock: recording t = "))
        .unwrap_or_else(|| panic!("no clock line in\n{stdout}"));
    let nums: Vec<i64> = clock
        .split_whitespace()
        .filter_map(|w| w.parse().ok())
        .collect();
    (q, nums[1], nums[0])
}

/// Replay's IMU-rate trajectory (TUM: t x y z qx qy qz qw) on the recording's clock.
fn replay_trajectory(dir: &Path, out: &Path) -> Vec<(f64, Vector3<f64>, UnitQuaternion<f64>)> {
    stdout_ok(&maploc(&[
        "replay",
        dir.to_str().unwrap(),
        "-s",
        "1",
        "--out",
        out.to_str().unwrap(),
    ]));
    std::fs::read_to_string(out.join("trajectory.txt"))
        .unwrap()
        .lines()
        .filter(|l| !l.starts_with('#') && !l.trim().is_empty())
        .map(|l| {
            let v: Vec<f64> = l.split_whitespace().map(|w| w.parse().unwrap()).collect();
            (
                v[0],
                Vector3::new(v[1], v[2], v[3]),
                UnitQuaternion::from_quaternion(Quaternion::new(v[7], v[4], v[5], v[6])),
            )
        })
        .collect()
}

/// Body FRD -> IMU (FLU) with the default identity mounting.
fn r_flu_frd() -> Matrix3<f64> {
    Matrix3::from_diagonal(&Vector3::new(1.0, -1.0, -1.0))
}

/// The largest position (cm) and rotation (deg) difference of the tracked ODOMETRY, turned
/// back into MAP, from replay's trajectory at the same stamps; and how many were compared.
fn worst_against_replay(s: &Stream, stdout: &str, dir: &Path) -> (f64, f64, usize) {
    let (q_map_local, host0, rec0) = start_lines(stdout);
    let replay = replay_trajectory(dir, &dir.join("replay"));
    let (mut worst_cm, mut worst_deg, mut compared) = (0.0f64, 0.0f64, 0);
    for (_, o) in s.odometry.iter().filter(|(_, o)| o.quality > 0) {
        let t = (o.time_usec as i64 * 1_000 - host0 + rec0) as f64 * 1e-9;
        let k = replay.partition_point(|r| r.0 < t - 1e-4);
        let Some((tr, p, q)) = replay.get(k) else {
            continue;
        };
        if (tr - t).abs() > 1e-4 {
            continue;
        }
        let p_local = Vector3::new(o.x, o.y, o.z).cast::<f64>();
        let p_map = q_map_local * p_local;
        worst_cm = worst_cm.max((p_map - p).norm() * 100.0);
        let q_local_frd = UnitQuaternion::from_quaternion(Quaternion::new(
            o.q[0] as f64,
            o.q[1] as f64,
            o.q[2] as f64,
            o.q[3] as f64,
        ));
        let r_map_imu = q_map_local.to_rotation_matrix().into_inner()
            * q_local_frd.to_rotation_matrix().into_inner()
            * r_flu_frd();
        let q_map_imu = UnitQuaternion::from_matrix(&r_map_imu);
        worst_deg = worst_deg.max(q_map_imu.angle_to(q).to_degrees());
        compared += 1;
    }
    (worst_cm, worst_deg, compared)
}

#[test]
fn a_sequence_streams_valid_mavlink_that_matches_replay_and_ends_with_the_summary() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--duration", "4"]);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let source = format!("sequence:{}", dir.path().display());
    let mut child = spawn_run(&["--source", &source], socket.local_addr().unwrap());
    let (s, out) = collect(&mut child, &socket, Duration::from_secs(60), |_, _| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("run summary: the recording ended"),
        "{stdout}"
    );
    assert_eq!(s.undecodable, 0, "every datagram a valid MAVLink 2 frame");
    // The threads where [run] puts them, as /proc/<tid>/status reported from inside them.
    let cores = std::thread::available_parallelism().unwrap().get();
    if cores >= 2 {
        let want = format!("threads: imu on cpus {} (SCHED_FIFO", cores - 1);
        assert!(stdout.contains(&want), "{want:?} in\n{stdout}");
        assert!(
            stdout.contains(&format!("cloud on cpus {}", cores - 2)),
            "{stdout}"
        );
    }

    // Our address, on every message.
    for (h, _) in &s.odometry {
        assert_eq!((h.system_id, h.component_id), (1, 197));
    }
    // One HEARTBEAT per second of stream time, >= 45 ODOMETRY per second at 50 Hz.
    let span = s.span_s();
    assert!(span > 3.0, "{span} s of stream");
    let beats = s.heartbeats.len() as f64;
    assert!(
        beats >= span.floor() && beats <= span.ceil() + 2.0,
        "{beats} heartbeats over {span} s"
    );
    let rate = (s.odometry.len() - 1) as f64 / span;
    assert!(rate >= 45.0, "{rate} ODOMETRY per second");
    assert!(s.heartbeats.iter().all(|(_, b)| b.base_mode.is_empty()));
    assert!(s
        .heartbeats
        .iter()
        .any(|(_, b)| b.system_status == MavState::MAV_STATE_ACTIVE));
    // Stamps strictly increasing; frames and estimator type as PX4 and ArduPilot want them.
    assert!(s
        .odometry
        .windows(2)
        .all(|w| w[0].1.time_usec < w[1].1.time_usec));
    for (_, o) in &s.odometry {
        assert_eq!(o.frame_id, MavFrame::MAV_FRAME_LOCAL_FRD);
        assert_eq!(o.child_frame_id, MavFrame::MAV_FRAME_BODY_FRD);
        assert_eq!(
            o.estimator_type,
            MavEstimatorType::MAV_ESTIMATOR_TYPE_VISION
        );
        assert!((0..=100).contains(&o.quality), "quality {}", o.quality);
        let n: f32 = o.q.iter().map(|v| v * v).sum();
        assert!((n - 1.0).abs() < 1e-5, "unit quaternion: {:?}", o.q);
        assert!(o.pose_covariance[0].is_finite() && o.pose_covariance[0] > 0.0);
        // The ESKF's velocity covariance, rotated into body FRD, and the gyro's for the rates.
        for i in [0, 6, 11, 15, 18, 20] {
            let v = o.velocity_covariance[i];
            assert!(v.is_finite() && v > 0.0, "velocity covariance [{i}] = {v}");
        }
    }
    let tracked = s.odometry.iter().filter(|(_, o)| o.quality > 0).count();
    assert!(
        tracked * 10 >= s.odometry.len() * 9,
        "quality > 0 once fixes arrive"
    );

    // Back to MAP: within 1 cm / 0.2 deg of replay at the same stamps.
    let (worst_cm, worst_deg, compared) = worst_against_replay(&s, &stdout, dir.path());
    assert!(
        compared * 10 >= tracked * 9,
        "{compared} of {tracked} matched a replay stamp"
    );
    eprintln!(
        "run vs replay: {compared} poses, worst {worst_cm:.3} cm / {worst_deg:.4} deg; \
         {rate:.1} ODOMETRY/s and {beats} heartbeats over {span:.2} s"
    );
    assert!(worst_cm <= 1.0, "position {worst_cm:.3} cm from replay");
    assert!(worst_deg <= 0.2, "rotation {worst_deg:.3} deg from replay");
}

#[test]
fn on_a_tilted_map_the_sent_z_axis_is_true_gravity() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--duration", "1", "--tilted-map"]);
    let info: serde_json::Value = serde_json::from_str(
        &std::fs::read_to_string(dir.path().join("sequence_1/sim_info.json")).unwrap(),
    )
    .unwrap();
    let g: Vec<f64> = info["gravity_map_mps2"]
        .as_array()
        .unwrap()
        .iter()
        .map(|v| v.as_f64().unwrap())
        .collect();
    let down = Vector3::new(g[0], g[1], g[2]).normalize();
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let source = format!("sequence:{}", dir.path().display());
    let mut child = spawn_run(&["--source", &source], socket.local_addr().unwrap());
    let (s, out) = collect(&mut child, &socket, Duration::from_secs(60), |_, _| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(!s.odometry.is_empty());
    let (q_map_local, _, _) = start_lines(&stdout);
    let z_sent = q_map_local * Vector3::z();
    let angle = z_sent.angle(&down).to_degrees();
    assert!(angle <= 0.5, "sent z axis {angle:.3} deg from gravity");
    let tilt = down.angle(&-Vector3::z()).to_degrees();
    assert!(
        tilt > 2.0,
        "the map is tilted ({tilt:.1} deg): the check means something"
    );
}

#[test]
fn timesync_is_answered_and_sigterm_ends_the_sim_source_with_the_summary() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let mut child = spawn_run(
        &[
            "--source",
            "sim",
            "--sim-duration",
            "30",
            "--sim-resolution",
            "160x120",
        ],
        socket.local_addr().unwrap(),
    );
    let mut asked = false;
    let mut asked_at = 0;
    let mut terminated = false;
    let request = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 4242,
        target_system: 0,
        target_component: 0,
    });
    let (s, out) = collect(&mut child, &socket, Duration::from_secs(120), |s, child| {
        if !asked && s.odometry.len() >= 10 {
            let mut frame = Vec::new();
            let header = MavHeader {
                system_id: 1,
                component_id: 1,
                sequence: 0,
            };
            mavlink::write_v2_msg(&mut frame, header, &request).unwrap();
            socket.send_to(&frame, s.daemon.unwrap()).unwrap();
            // Garbage of every length, and a truncated frame: counted, never a stall.
            for n in 0..20usize {
                let junk: Vec<u8> = (0..n * 37).map(|i| (i * 31 + n) as u8).collect();
                socket.send_to(&junk, s.daemon.unwrap()).unwrap();
            }
            socket
                .send_to(&frame[..frame.len() / 2], s.daemon.unwrap())
                .unwrap();
            asked_at = s.odometry.len();
            asked = true;
        }
        if !terminated && !s.timesync.is_empty() && s.odometry.len() >= asked_at + 50 {
            // SAFETY: kill(2) on our own child's pid.
            unsafe { libc::kill(child.id() as i32, libc::SIGTERM) };
            terminated = true;
        }
    });
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(
        terminated,
        "{} odometry, timesync {:?}",
        s.odometry.len(),
        s.timesync
    );
    let t = &s.timesync[0];
    assert_eq!(t.ts1, 4242, "our ts1 echoed");
    assert!(t.tc1 > 0, "the daemon's clock in ns");
    assert_eq!((t.target_system, t.target_component), (1, 1));
    assert!(
        out.status.success(),
        "SIGTERM -> exit 0: {:?}\n{stdout}",
        out.status
    );
    assert!(stdout.contains("run summary: stopped"), "{stdout}");
    // 22 datagrams in: the request, 20 of garbage and half a frame; 21 malformed.
    assert!(
        stdout.contains("datagrams in 22 (malformed 21)"),
        "the garbage was read and counted, and the stream went on: {stdout}"
    );
}

#[test]
fn a_kidnap_is_reported_lost_with_nan_pose_and_the_reacquisition_bumps_reset_counter() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    // 18 s after the jump: the search walks its grid (nearest starts first; this jump is a
    // half turn) at whatever frame rate a debug build sharing 2 cores with the other tests
    // leaves it: the depth thread drops what the cloud thread cannot take, so under load
    // fewer frames search (a release build re-acquires this one in about 1.5 s of live
    // frames; this debug build in 4-6 s on an idle or lightly loaded 2-core machine, and CI
    // has processed only 111 of 361 frames in 12 s while other tests ran).
    simulate(dir.path(), &["--duration", "20", "--kidnap", "2"]);
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let source = format!("sequence:{}", dir.path().display());
    let mut child = spawn_run(&["--source", &source], socket.local_addr().unwrap());
    let (s, out) = collect(&mut child, &socket, Duration::from_secs(90), |_, _| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    let lost: Vec<&ODOMETRY_DATA> = s
        .odometry
        .iter()
        .map(|(_, o)| o)
        .filter(|o| o.quality == -1)
        .collect();
    assert!(!lost.is_empty(), "LOST after the kidnap\n{stdout}");
    for o in &lost {
        assert!(
            o.x.is_nan() && o.y.is_nan() && o.z.is_nan(),
            "NaN position while LOST"
        );
        assert!(o.q.iter().all(|v| v.is_nan()), "NaN quaternion while LOST");
    }
    assert!(s
        .heartbeats
        .iter()
        .any(|(_, b)| b.system_status == MavState::MAV_STATE_CRITICAL));
    let first_lost = s
        .odometry
        .iter()
        .position(|(_, o)| o.quality == -1)
        .unwrap();
    let before = s.odometry[first_lost - 1].1.reset_counter;
    let after = &s.odometry.last().unwrap().1;
    assert!(after.quality > 0, "tracking again by the end\n{stdout}");
    assert_eq!(
        after.reset_counter,
        before.wrapping_add(1),
        "one jump, one reset\n{stdout}"
    );
}

#[test]
fn a_restart_resumes_from_the_saved_state_without_a_rest_recording() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--duration", "6"]);
    let state = dir.path().join("state");
    let source = format!("sequence:{}", dir.path().display());
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let first = &[
        "--source",
        &source,
        "--state-dir",
        state.to_str().unwrap(),
        "--duration",
        "3",
    ];
    let mut child = spawn_run(first, socket.local_addr().unwrap());
    let (_, out) = collect(&mut child, &socket, Duration::from_secs(60), |_, _| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(
        stdout.contains("starting afresh: no saved state"),
        "{stdout}"
    );
    let saved: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(state.join("state.json")).unwrap()).unwrap();
    assert_eq!(saved["tracked"], true, "{saved}");
    let (_, host0, rec0) = start_lines(&stdout);
    let saved_at = (saved["host_t_ns"].as_i64().unwrap() - host0 + rec0) as f64 * 1e-9;
    assert!(saved_at > 0.5, "saved at {saved_at} s of the recording");

    // The supervisor restarts it half a second of flight later: no rest, the old origin stale.
    let from = format!("{:.3}", saved_at + 0.5);
    let second = &[
        "--source",
        &source,
        "--state-dir",
        state.to_str().unwrap(),
        "--from",
        &from,
    ];
    let mut child = spawn_run(second, socket.local_addr().unwrap());
    let (s, out) = collect(&mut child, &socket, Duration::from_secs(60), |_, _| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{stdout}");
    assert!(stdout.contains("resuming from the state saved"), "{stdout}");
    assert!(stdout.contains("final state TRACKING"), "{stdout}");
    let tail = &s.odometry[s.odometry.len() * 3 / 4..];
    assert!(
        tail.iter().all(|(_, o)| o.quality > 0),
        "tracking at the end\n{stdout}"
    );
}

#[test]
fn with_a_signing_key_the_stream_is_signed() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--duration", "1"]);
    let key = dir.path().join("mavlink.key");
    std::fs::write(&key, "5a".repeat(32)).unwrap();
    let config = dir.path().join("config.toml");
    std::fs::write(
        &config,
        format!(
            "[mavlink]\nsigning_key_file = {:?}\n",
            key.to_str().unwrap()
        ),
    )
    .unwrap();
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let source = format!("sequence:{}", dir.path().display());
    let args = ["--source", &source, "--config", config.to_str().unwrap()];
    let mut child = spawn_run(&args, socket.local_addr().unwrap());
    socket
        .set_read_timeout(Some(Duration::from_secs(10)))
        .unwrap();
    let mut buf = [0u8; 512];
    let (n, _) = socket.recv_from(&mut buf).expect("a datagram");
    let _ = child.kill();
    let _ = child.wait();
    let signing =
        mavlink::SigningData::from_config(mavlink::SigningConfig::new([0x5a; 32], 0, false, false));
    let verified = MavlinkReader::new(&buf[..n])
        .read_message_signed::<MavMessage>(MavlinkVersion::V2, Some(&signing));
    assert!(
        verified.is_ok(),
        "signed with the configured key: {verified:?}"
    );
}

#[test]
fn a_phidget_trace_as_the_imu_streams_the_poses_replay_computes() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("imu.trace");
    simulate(
        dir.path(),
        &[
            "--duration",
            "3",
            "--phidget-trace",
            trace.to_str().unwrap(),
        ],
    );
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let source = format!("sequence:{}", dir.path().display());
    let imu = format!("trace:{}", trace.display());
    let mut child = spawn_run(
        &["--source", &source, "--imu-source", &imu],
        socket.local_addr().unwrap(),
    );
    let (s, out) = collect(&mut child, &socket, Duration::from_secs(60), |_, _| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(
        stdout.contains("(firmware 505), 751 samples at 250.0 Hz, 0 lost"),
        "{stdout}"
    );
    assert!(
        stdout.contains("run summary: the recording ended"),
        "{stdout}"
    );
    assert!(
        stdout.contains("imu samples 751 "),
        "every trace sample read: {stdout}"
    );
    assert_eq!(s.undecodable, 0);
    let span = s.span_s();
    assert!(span > 2.5, "{span} s of stream");
    let rate = (s.odometry.len() - 1) as f64 / span;
    assert!(rate >= 45.0, "{rate} ODOMETRY per second");
    // Decoded from float32 reports on the sequence's own stamps: the poses replay computes
    // from the sequence's IMU file.
    let tracked = s.odometry.iter().filter(|(_, o)| o.quality > 0).count();
    let (worst_cm, worst_deg, compared) = worst_against_replay(&s, &stdout, dir.path());
    assert!(
        compared * 10 >= tracked * 9 && tracked * 10 >= s.odometry.len() * 8,
        "{compared} of {tracked} tracked of {} matched a replay stamp",
        s.odometry.len()
    );
    eprintln!(
        "trace IMU: {compared} poses, worst {worst_cm:.3} cm / {worst_deg:.4} deg from replay"
    );
    assert!(worst_cm <= 1.0, "position {worst_cm:.3} cm from replay");
    assert!(worst_deg <= 0.2, "rotation {worst_deg:.3} deg from replay");
}

#[test]
fn bad_arguments_are_one_clear_line() {
    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("imu.trace");
    std::fs::write(
        &trace,
        "# a report with a stray character\n0 attach release=0x0505 serial=- in=57 out=25\n5 in 0x00\n",
    )
    .unwrap();
    let garbled = format!("trace:{}", trace.display());
    let good_trace = format!(
        "trace:{}/traces/sim_int16_1044_0.trace",
        env!("CARGO_MANIFEST_DIR")
    );
    for (args, says) in [
        (
            &["run", "--source", "nowhere"][..],
            "expected sequence:DIR[:N], sim or devices",
        ),
        (
            &["run", "--source", "sequence:/nonexistent"][..],
            "/nonexistent",
        ),
        (
            &["run", "--source", "sim", "--mavlink", "tcp:1.2.3.4:5"][..],
            "expected udp:HOST:PORT",
        ),
        (
            &["run", "--source", "devices"][..],
            "built without the device features",
        ),
        (
            &["run", "--source", "sim", "--imu-source", "imu.trace"][..],
            "--imu-source imu.trace: expected trace:FILE",
        ),
        (
            &[
                "run",
                "--source",
                "sim",
                "--imu-source",
                "trace:/nonexistent/imu.trace",
            ][..],
            "--imu-source trace:/nonexistent/imu.trace: /nonexistent/imu.trace: cannot read",
        ),
        (
            &["run", "--source", "sim", "--imu-source", garbled.as_str()][..],
            "imu.trace line 3: bad hex",
        ),
        (
            &["run", "--source", "devices", "--fault", "unplug:imu:1:1"][..],
            "--fault unplug:imu:1:1: scripted faults are for the sequence: and sim sources",
        ),
        (
            &["run", "--source", "sim", "--fault", "unplug:gps:1:1"][..],
            "unknown device \"gps\"",
        ),
        (
            &[
                "run",
                "--source",
                "sim",
                "--imu-source",
                good_trace.as_str(),
                "--fault",
                "unplug:imu:1:1",
            ][..],
            "--fault unplug:imu:1:1: the IMU comes from a trace (--imu-source)",
        ),
    ] {
        let o = maploc(args);
        assert!(!o.status.success(), "{args:?}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains(says), "{args:?}: {e}");
        assert!(!e.contains("panicked"), "{e}");
        assert_eq!(e.trim_end().lines().count(), 1, "one line: {e}");
    }
}

#[test]
fn a_full_disk_stops_the_recording_cleanly_while_odometry_keeps_its_rate() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    let out_dir = dir.path().join("rec");
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    // 160x120 clouds are ~0.1 MB: 2.5 MB takes the first sync (0.5 s) and fills in the next.
    let mut child = spawn_run(
        &[
            "--source",
            "sim",
            "--sim-duration",
            "3",
            "--sim-resolution",
            "160x120",
            "--record",
            out_dir.to_str().unwrap(),
            "--record-byte-budget",
            "2500000",
            "--record-depth-format",
            "pcd",
        ],
        socket.local_addr().unwrap(),
    );
    let (s, out) = collect(&mut child, &socket, Duration::from_secs(60), |_, _| {});
    let stdout = String::from_utf8_lossy(&out.stdout);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{stdout}\n{stderr}");
    let stops: Vec<&str> = stderr
        .lines()
        .filter(|l| l.contains("recording stopped"))
        .collect();
    assert_eq!(stops.len(), 1, "one clear line:\n{stderr}");
    assert!(stops[0].contains("no space left on device"), "{}", stops[0]);
    assert!(stdout.contains("STOPPED EARLY"), "{stdout}");
    // ODOMETRY after the stop, at its 50 Hz, counted on its own stamps.
    let stop_s: f64 = stops[0]
        .split("host t = ")
        .nth(1)
        .and_then(|r| r.split(' ').next())
        .unwrap()
        .parse()
        .unwrap();
    let after: Vec<f64> = s
        .odometry
        .iter()
        .map(|(_, o)| o.time_usec as f64 * 1e-6)
        .filter(|&t| t > stop_s)
        .collect();
    let span = after.last().unwrap() - after[0];
    assert!(span > 1.5, "{span} s of ODOMETRY after the stop");
    let rate = (after.len() - 1) as f64 / span;
    assert!(rate >= 45.0, "{rate} ODOMETRY per second after the stop");
    // What was written stays readable.
    let (seq, _) = maploc_formats::sequence::read_sequence_with_warnings(&out_dir, 1).unwrap();
    assert!(!seq.imu.is_empty(), "the synced part of the recording");
}
