//! What `run` tells its operator: the status line every `[run] status_interval_s`, the
//! `--status` JSON file, and the summary at the end.

use std::path::Path;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use maploc_devices::clock::host_now;
use maploc_rt::counters::{state_name, thread_cpu_s, Counters, THREAD_NAMES};
use maploc_rt::resume::PersistedState;
use maploc_rt::service::{Event, Service};
use maploc_rt::Ended;

use super::STOP;

/// The status line every `status_interval_s` (also systemd's STATUS=), the state changes as
/// they come, the status file every second, the service manager's READY and watchdog, the
/// deadline; STOPPING=1 at the end.
pub(super) fn watch(
    counters: &Counters,
    run: &maploc_rt::RunParams,
    status: Option<&Path>,
    state: Option<(&Path, &crossbeam_channel::Receiver<PersistedState>)>,
    deadline: Option<Instant>,
    service: &mut Service,
) {
    let mut state_failed = false;
    let mut last_line = Instant::now();
    let mut last_file = Instant::now();
    let mut previous = snapshot(counters);
    let mut cpu_before = thread_cpus(counters);
    let mut away = (false, false);
    while !STOP.load(Ordering::SeqCst) {
        std::thread::sleep(Duration::from_millis(100));
        service_events(service, counters);
        let away_now = (
            counters.imu_away.load(Ordering::Relaxed),
            counters.camera_away.load(Ordering::Relaxed),
        );
        if state_changes(counters) || away_now != away {
            away = away_now;
            service.status(&format!(
                "{}{}",
                state_name(counters.state.load(Ordering::Relaxed)),
                devices_away(counters)
            ));
        }
        if let Some((dir, saved)) = state {
            if let Ok(s) = saved.try_recv() {
                if let Err(e) = maploc_rt::resume::write(dir, &s) {
                    if !state_failed {
                        eprintln!(
                            "run: warning: cannot save the state in {}: {e}",
                            dir.display()
                        );
                        state_failed = true;
                    }
                }
            }
        }
        if deadline.is_some_and(|d| Instant::now() >= d) {
            STOP.store(true, Ordering::SeqCst);
            break;
        }
        if let Some(path) = status {
            if last_file.elapsed() >= Duration::from_secs(1) {
                last_file = Instant::now();
                if let Err(e) = write_status(path, counters) {
                    eprintln!("run: warning: status file {}: {e}", path.display());
                }
            }
        }
        let dt = last_line.elapsed().as_secs_f64();
        if dt >= run.status_interval_s {
            let now = snapshot(counters);
            let rate = |i: usize| (now[i] - previous[i]) as f64 / dt;
            let cpu_now = thread_cpus(counters);
            let cpu = THREAD_NAMES
                .iter()
                .zip(cpu_now.iter().zip(&cpu_before))
                .map(|(name, (now, before))| match now {
                    // A thread that started during the interval counts from zero.
                    Some(t) => format!("{name} {:.0}%", (t - before.unwrap_or(0.0)) / dt * 100.0),
                    None => format!("{name} -"),
                })
                .collect::<Vec<_>>()
                .join(", ");
            cpu_before = cpu_now;
            let line = format!(
                "{}{} | imu {:.0} Hz, depth {:.1} Hz, fixes {:.1} Hz, odometry {:.1} Hz | dropped frames {} | last fix {} | cpu {cpu}",
                state_name(counters.state.load(Ordering::Relaxed)),
                devices_away(counters),
                rate(0),
                rate(1),
                rate(2),
                rate(3),
                now[4],
                fix_age(counters)
            );
            eprintln!("run: {line}");
            service.status(&line);
            previous = now;
            last_line = Instant::now();
        }
    }
}

/// Logs what the service tick found (READY, a loop stuck or moving again).
fn service_events(service: &mut Service, c: &Counters) {
    match service.tick(c) {
        Some(Event::Ready) => eprintln!(
            "run: both sources deliver: ready{}",
            match service.watchdog() {
                Some(w) => format!(
                    " (READY=1 sent; watchdog every {:.2} s)",
                    w.as_secs_f64() / 4.0
                ),
                None => String::new(),
            }
        ),
        Some(Event::Stuck { thread, for_s }) => eprintln!(
            "run: error: the {thread} loop has not come round for {for_s:.1} s (a call blocked \
             past its timeout){}",
            if service.watchdog().is_some() {
                ": watchdog pings stopped"
            } else {
                ""
            }
        ),
        Some(Event::Moving) => eprintln!("run: every loop comes round again"),
        None => {}
    }
}

/// Logs the tracking-state changes the IMU thread reported; true when there were any.
/// (t: the stamp of the IMU sample that changed it, host clock.)
fn state_changes(c: &Counters) -> bool {
    let mut any = false;
    while let Ok(ch) = c.state_changes.1.try_recv() {
        any = true;
        if ch.from == u8::MAX {
            eprintln!(
                "run: state {} at t = {:.3} s",
                state_name(ch.to),
                ch.t.0 as f64 * 1e-9
            );
        } else {
            eprintln!(
                "run: state {} -> {} at t = {:.3} s",
                state_name(ch.from),
                state_name(ch.to),
                ch.t.0 as f64 * 1e-9
            );
        }
    }
    any
}

/// What the status line says about a device that is away (nothing when both deliver).
fn devices_away(c: &Counters) -> String {
    let mut out = String::new();
    if c.imu_away.load(Ordering::Relaxed) {
        let last = c.last_imu_ns.load(Ordering::Relaxed);
        let since = if last < 0 {
            "no sample yet".to_owned()
        } else {
            format!("no sample for {:.2} s", (host_now().0 - last) as f64 * 1e-9)
        };
        out.push_str(&format!(" | IMU away ({since}): no ODOMETRY"));
    }
    if c.camera_away.load(Ordering::Relaxed) {
        out.push_str(" | camera away: IMU only");
    }
    out
}

/// CPU seconds used so far by each daemon thread.
fn thread_cpus(c: &Counters) -> [Option<f64>; 4] {
    std::array::from_fn(|i| thread_cpu_s(c.thread_ids[i].load(Ordering::Relaxed)))
}

fn snapshot(c: &Counters) -> [u64; 5] {
    [
        c.imu_samples.load(Ordering::Relaxed),
        c.frames_read.load(Ordering::Relaxed),
        c.fixes_accepted.load(Ordering::Relaxed),
        c.odometry_sent.load(Ordering::Relaxed),
        c.frames_dropped.load(Ordering::Relaxed),
    ]
}

/// Process start (the host clock's zero is its first reading, in main) to the first ODOMETRY.
fn first_odometry_s(c: &Counters) -> Option<f64> {
    let t = c.first_odometry_ns.load(Ordering::Relaxed);
    (t >= 0).then_some(t as f64 * 1e-9)
}

fn fix_age(c: &Counters) -> String {
    match c.last_fix_ns.load(Ordering::Relaxed) {
        t if t < 0 => "none yet".to_owned(),
        t => format!("{:.2} s ago", (host_now().0 - t) as f64 * 1e-9),
    }
}

fn status_json(c: &Counters) -> serde_json::Value {
    let g = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    serde_json::json!({
        "state": state_name(c.state.load(Ordering::Relaxed)),
        "imu_away": c.imu_away.load(Ordering::Relaxed),
        "camera_away": c.camera_away.load(Ordering::Relaxed),
        "imu_samples": g(&c.imu_samples),
        "imu_timeouts": g(&c.imu_timeouts),
        "frames_read": g(&c.frames_read),
        "frames_dropped": g(&c.frames_dropped),
        "frames_processed": g(&c.frames_processed),
        "fixes_accepted": g(&c.fixes_accepted),
        "fixes_rejected": g(&c.fixes_rejected),
        "reacquisitions": g(&c.reacquisitions),
        "odometry_sent": g(&c.odometry_sent),
        "heartbeats_sent": g(&c.heartbeats_sent),
        "datagrams_in": g(&c.datagrams_in),
        "malformed_in": g(&c.malformed_in),
        "last_fix_age_s": match c.last_fix_ns.load(Ordering::Relaxed) {
            t if t < 0 => serde_json::Value::Null,
            t => serde_json::json!((host_now().0 - t) as f64 * 1e-9),
        },
    })
}

/// Replaced atomically: a reader never sees half a file.
fn write_status(path: &Path, c: &Counters) -> std::io::Result<()> {
    let tmp = path.with_extension("json.tmp");
    std::fs::write(&tmp, serde_json::to_string_pretty(&status_json(c))?)?;
    std::fs::rename(&tmp, path)
}

pub(super) fn print_summary(
    c: &Counters,
    p: &maploc_rt::Placement,
    ended: &Ended,
    elapsed: Duration,
) {
    let g = |a: &std::sync::atomic::AtomicU64| a.load(Ordering::Relaxed);
    println!(
        "run summary: {} after {:.1} s",
        match ended {
            Ended::Stopped => "stopped",
            Ended::SourceEnded => "the recording ended",
        },
        elapsed.as_secs_f64()
    );
    println!(
        "  imu samples {} (timeouts {}), depth frames read {}, dropped {}, processed {}",
        g(&c.imu_samples),
        g(&c.imu_timeouts),
        g(&c.frames_read),
        g(&c.frames_dropped),
        g(&c.frames_processed)
    );
    println!(
        "  fixes accepted {}, rejected {}, re-acquisitions {}; final state {}",
        g(&c.fixes_accepted),
        g(&c.fixes_rejected),
        g(&c.reacquisitions),
        state_name(c.state.load(Ordering::Relaxed))
    );
    println!(
        "  mavlink: odometry {}, heartbeats {}, datagrams in {} (malformed {}), estimates not handed to the link {}",
        g(&c.odometry_sent),
        g(&c.heartbeats_sent),
        g(&c.datagrams_in),
        g(&c.malformed_in),
        g(&c.estimates_to_link_dropped)
    );
    let ms = |h: &maploc_rt::latency::Histogram, q| {
        h.quantile_s(q)
            .map_or("-".to_owned(), |s| format!("{:.2}", s * 1e3))
    };
    println!(
        "  latency (ms, median / p99): IMU sample -> ODOMETRY sent {} / {}, frame capture -> correction applied {} / {}",
        ms(&c.imu_to_odometry, 0.5),
        ms(&c.imu_to_odometry, 0.99),
        ms(&c.capture_to_correction, 0.5),
        ms(&c.capture_to_correction, 0.99)
    );
    if let Some(first) = first_odometry_s(c) {
        println!("  first ODOMETRY {first:.2} s after the process started");
    }
    println!(
        "  threads: imu on cpus {} (SCHED_FIFO {}), cloud on cpus {}, link on cpus {}",
        p.imu_cpus_allowed.as_deref().unwrap_or("?"),
        if p.imu_realtime { "yes" } else { "no" },
        p.cloud_cpus_allowed.as_deref().unwrap_or("?"),
        p.link_cpus_allowed.as_deref().unwrap_or("?")
    );
}
