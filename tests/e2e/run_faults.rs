//! `maploc run` under scripted device faults (`--fault`), as systemd and the autopilot see it:
//! a fake notify socket (a Unix datagram socket this test binds, `WATCHDOG_USEC` set) collects
//! READY, STATUS, WATCHDOG and STOPPING; the MAVLink stream is decoded as in `run_daemon`.
//! Times of the stream are the messages' own `time_usec` (the source's clock); only the
//! watchdog's cadence is judged on arrival times, against the interval systemd would enforce.

use std::net::UdpSocket;
use std::os::unix::net::UnixDatagram;
use std::path::Path;
use std::process::{Child, Command, Stdio};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::{Duration, Instant};

use mavlink::dialects::common::{MavState, ODOMETRY_DATA};

use maploc_e2e::maploc_binary;

use crate::run_daemon::{collect, simulate, start_lines, Stream, ONE_DAEMON};

/// What the fake service manager was sent, with arrival times.
struct Notified(Vec<(Instant, String)>);

impl Notified {
    fn all(&self, prefix: &str) -> Vec<(Instant, &str)> {
        self.0
            .iter()
            .filter(|(_, m)| m.starts_with(prefix))
            .map(|(t, m)| (*t, m.as_str()))
            .collect()
    }

    /// Gaps between consecutive WATCHDOG=1 after READY=1, seconds.
    fn ping_gaps_s(&self) -> Vec<f64> {
        let ready = self.all("READY=1")[0].0;
        let pings: Vec<Instant> = self
            .all("WATCHDOG=1")
            .into_iter()
            .map(|(t, _)| t)
            .filter(|&t| t >= ready)
            .collect();
        pings
            .windows(2)
            .map(|w| (w[1] - w[0]).as_secs_f64())
            .collect()
    }
}

/// 2 s: pings every 0.5 s, a loop stuck after 1 s.
const WATCHDOG_USEC: &str = "2000000";

/// Runs the daemon on `dir`'s sequence with `faults` and a fake notify socket until it ends.
fn run_with_faults(dir: &Path, faults: &[&str]) -> (Stream, String, String, Notified, Vec<usize>) {
    let notify_path = dir.join("notify");
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    notify
        .set_read_timeout(Some(Duration::from_millis(100)))
        .unwrap();
    let done = Arc::new(AtomicBool::new(false));
    let listener = std::thread::spawn({
        let done = done.clone();
        move || {
            let mut got = Vec::new();
            let mut buf = [0u8; 4096];
            while !done.load(Ordering::SeqCst) {
                if let Ok(n) = notify.recv(&mut buf) {
                    got.push((
                        Instant::now(),
                        String::from_utf8_lossy(&buf[..n]).into_owned(),
                    ));
                }
            }
            got
        }
    });
    let socket = UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = format!("udp:{}", socket.local_addr().unwrap());
    let source = format!("sequence:{}", dir.display());
    let mut args = vec!["run", "--mavlink", &target, "--source", &source];
    for f in faults {
        args.extend(["--fault", f]);
    }
    let mut child: Child = Command::new(maploc_binary())
        .args(&args)
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", WATCHDOG_USEC)
        .stdout(Stdio::piped())
        .stderr(Stdio::piped())
        .spawn()
        .expect("maploc run starts");
    // For each HEARTBEAT, how many ODOMETRY had arrived before it (their order on the wire).
    let mut heartbeat_after = Vec::new();
    let (stream, out) = collect(&mut child, &socket, Duration::from_secs(90), |s, _| {
        if s.heartbeats.len() > heartbeat_after.len() {
            heartbeat_after.push(s.odometry.len());
        }
    });
    // The last datagrams of the notify socket (STOPPING) are in by now: the process ended.
    done.store(true, Ordering::SeqCst);
    let notified = Notified(listener.join().unwrap());
    let stdout = String::from_utf8_lossy(&out.stdout).into_owned();
    let stderr = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{stdout}\n{stderr}");
    assert!(!stderr.contains("panicked"), "{stderr}");
    assert_eq!(stream.undecodable, 0);
    (stream, stdout, stderr, notified, heartbeat_after)
}

/// Host time (ns) of `s` seconds of the recording, from the daemon's clock line.
fn host_ns(stdout: &str, s: f64) -> i64 {
    let (_, host0, _) = start_lines(stdout);
    host0 + (s * 1e9).round() as i64
}

fn t_ns(o: &ODOMETRY_DATA) -> i64 {
    o.time_usec as i64 * 1_000
}

/// Seconds from `back` (host ns) to the first ODOMETRY after it with quality > 0.
fn recovery_s(s: &Stream, back: i64) -> f64 {
    let first = s
        .odometry
        .iter()
        .map(|(_, o)| o)
        .find(|o| t_ns(o) >= back && o.quality > 0)
        .expect("a tracked pose after the device came back");
    (t_ns(first) - back) as f64 * 1e-9
}

#[test]
fn an_unplugged_camera_degrades_then_loses_keeps_the_watchdog_and_recovers_after_the_replug() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--duration", "6"]);
    let (s, stdout, stderr, notified, _) = run_with_faults(dir.path(), &["unplug:camera:2:1.5"]);
    let (away, back) = (host_ns(&stdout, 2.0), host_ns(&stdout, 3.5));

    // The service manager: READY once, STATUS lines naming the fault, STOPPING at the end,
    // and WATCHDOG=1 at its cadence all along: the unplug must not get the daemon killed.
    assert_eq!(notified.all("READY=1").len(), 1);
    assert!(
        notified
            .all("STATUS=")
            .iter()
            .any(|(_, m)| m.contains("camera away")),
        "{:?}",
        notified.0
    );
    assert_eq!(notified.0.last().unwrap().1, "STOPPING=1");
    let gaps = notified.ping_gaps_s();
    let longest = gaps.iter().cloned().fold(0.0, f64::max);
    assert!(gaps.len() >= 10, "{} pings", gaps.len());
    assert!(
        longest < 2.0,
        "a ping gap of {longest:.2} s: systemd would kill it"
    );

    // IMU only while the camera is away: the covariance grows and the quality falls, then
    // LOST sends quality -1 (the existing timers: DEGRADED after 0.3 s, LOST after 1 s).
    let during: Vec<&ODOMETRY_DATA> = s
        .odometry
        .iter()
        .map(|(_, o)| o)
        .filter(|o| (away..back).contains(&t_ns(o)))
        .collect();
    let lost = during
        .iter()
        .position(|o| o.quality == -1)
        .unwrap_or_else(|| panic!("LOST while the camera is away\n{stderr}"));
    // From half a second in: any fix of a frame taken before the unplug has been applied.
    let imu_only: Vec<&&ODOMETRY_DATA> = during[..lost]
        .iter()
        .filter(|o| t_ns(o) >= away + 500_000_000)
        .collect();
    assert!(imu_only.len() >= 10, "{} IMU-only poses", imu_only.len());
    for w in imu_only.windows(2) {
        assert!(w[1].pose_covariance[0] >= w[0].pose_covariance[0], "grows");
        assert!(w[1].quality <= w[0].quality, "falls");
    }
    let (first, last) = (imu_only[0], imu_only[imu_only.len() - 1]);
    assert!(last.pose_covariance[0] > first.pose_covariance[0]);
    assert!(first.quality > 0 && last.quality > 0);
    assert!(during[lost..].iter().all(|o| o.quality == -1), "LOST stays");

    // Re-opened after the replug, tracked again within 1 s of the camera's return.
    let recovered = recovery_s(&s, back);
    eprintln!(
        "camera unplug: tracked {recovered:.3} s after the camera came back; {} pings, longest \
         gap {longest:.2} s, median {:.2} s",
        gaps.len() + 1,
        median(&gaps)
    );
    assert!(recovered <= 1.0, "{recovered} s\n{stderr}");
    let last = s.odometry.last().unwrap().1.quality;
    assert!(last > 0, "the last ODOMETRY has quality {last}\n{stderr}");
    // Every change is in the log: the device's and the state's.
    for line in [
        "link lost",
        "unplugged (scripted fault",
        "recovered after",
        "state TRACKING -> DEGRADED",
        "state DEGRADED -> LOST",
        "state LOST -> ",
    ] {
        assert!(stderr.contains(line), "{line:?} in\n{stderr}");
    }
    assert!(stdout.contains("final state TRACKING"), "{stdout}");
}

#[test]
fn an_unplugged_imu_stops_odometry_and_a_stalled_camera_stops_the_watchdog() {
    let _one = ONE_DAEMON.lock().unwrap_or_else(|e| e.into_inner());
    let dir = tempfile::tempdir().unwrap();
    simulate(dir.path(), &["--duration", "9"]);
    let (s, stdout, stderr, notified, heartbeat_after) =
        run_with_faults(dir.path(), &["unplug:imu:1.5:1.2", "stall:camera:4:4"]);

    // The IMU away: no ODOMETRY at all (no stale pose sent as current), up to the last
    // sample before it went; the status says why, and the HEARTBEAT says CRITICAL.
    let (away, back) = (host_ns(&stdout, 1.5), host_ns(&stdout, 2.7));
    assert!(
        !s.odometry
            .iter()
            .any(|(_, o)| (away..back).contains(&t_ns(o))),
        "ODOMETRY while the IMU was away"
    );
    let last_before = s
        .odometry
        .iter()
        .map(|(_, o)| t_ns(o))
        .filter(|&t| t < away)
        .max()
        .unwrap();
    assert!(
        away - last_before <= 100_000_000,
        "ODOMETRY went on until the IMU went ({} ms before)",
        (away - last_before) / 1_000_000
    );
    assert!(
        notified
            .all("STATUS=")
            .iter()
            .any(|(_, m)| m.contains("IMU away")),
        "{:?}",
        notified.0
    );
    let gap_starts = s.odometry.partition_point(|(_, o)| t_ns(o) < away);
    let in_gap: Vec<MavState> = heartbeat_after
        .iter()
        .zip(&s.heartbeats)
        .filter(|&(&n, _)| n == gap_starts)
        .map(|(_, (_, b))| b.system_status)
        .collect();
    assert!(!in_gap.is_empty(), "a HEARTBEAT while the IMU was away");
    assert!(in_gap.contains(&MavState::MAV_STATE_CRITICAL), "{in_gap:?}");
    let recovered = recovery_s(&s, back);
    assert!(recovered <= 1.0, "{recovered} s\n{stderr}");

    // The camera's read blocks for 4 s, past its timeout: the depth loop stands still, the
    // pings stop for longer than the watchdog interval (systemd would restart it), the log
    // says which loop; they come back when it does.
    let gaps = notified.ping_gaps_s();
    let longest = gaps.iter().cloned().fold(0.0, f64::max);
    let at = gaps.iter().position(|&g| g == longest).unwrap();
    eprintln!(
        "imu unplug: tracked {recovered:.3} s after the IMU came back; camera stall: longest ping \
         gap {longest:.2} s, the others at most {:.2} s",
        gaps.iter()
            .enumerate()
            .filter(|&(i, _)| i != at)
            .map(|(_, &g)| g)
            .fold(0.0, f64::max)
    );
    assert!(longest >= 2.0, "pings stopped for {longest:.2} s only");
    assert!(at + 1 < gaps.len(), "pings again after the stall");
    assert!(
        stderr.contains("the depth loop has not come round"),
        "{stderr}"
    );
    assert!(stderr.contains("every loop comes round again"), "{stderr}");
}

fn median(v: &[f64]) -> f64 {
    let mut v = v.to_vec();
    v.sort_by(f64::total_cmp);
    v[v.len() / 2]
}
