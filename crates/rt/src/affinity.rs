//! Pinning a thread to a core and asking for SCHED_FIFO: both are wishes, never failures (a
//! container or an unprivileged user may refuse them); the caller logs what it got.

use serde::{Deserialize, Serialize};

/// `[run]`: where the IMU and cloud threads run.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct RunParams {
    /// Core of the IMU thread; absent: the last core.
    pub imu_core: Option<usize>,
    /// Core of the cloud (ICP) thread; absent: the one before the last.
    pub cloud_core: Option<usize>,
    /// SCHED_FIFO priority of the IMU thread (1-99) when permitted (CAP_SYS_NICE or
    /// RLIMIT_RTPRIO); 0: do not ask.
    pub imu_fifo_priority: u8,
    /// Seconds between status lines in the log.
    pub status_interval_s: f64,
    /// With `--state-dir`: resume from a saved state at most this old (seconds, wall clock).
    pub resume_within_s: f64,
}

impl Default for RunParams {
    fn default() -> Self {
        RunParams {
            imu_core: None,
            cloud_core: None,
            imu_fifo_priority: 10,
            status_interval_s: 5.0,
            resume_within_s: 30.0,
        }
    }
}

/// Where each thread goes when this process may run on `allowed` (ascending cpu numbers: the
/// machine's, or fewer under systemd's `CPUAffinity=` or taskset): the IMU on the last, the
/// cloud on the one before it, unless `[run]` says. `None` runs it unpinned (one cpu: nothing
/// to separate them from).
pub fn placement(p: &RunParams, allowed: &[usize]) -> (Option<usize>, Option<usize>) {
    let [.., cloud, imu] = allowed else {
        return (None, None);
    };
    (
        Some(p.imu_core.unwrap_or(*imu)),
        Some(p.cloud_core.unwrap_or(*cloud)),
    )
}

impl RunParams {
    /// `allowed`: the cpus this process may run on ([`allowed_cpus`]).
    pub fn validate(&self, allowed: &[usize]) -> Result<(), String> {
        for (key, c) in [("imu_core", self.imu_core), ("cloud_core", self.cloud_core)] {
            if let Some(c) = c {
                if !allowed.contains(&c) {
                    let list: Vec<String> = allowed.iter().map(|c| c.to_string()).collect();
                    return Err(format!(
                        "[run] {key} = {c}: this process may run on cpus {} only (the \
                         machine's, or systemd's CPUAffinity=): make them agree",
                        list.join(",")
                    ));
                }
            }
        }
        if self.imu_fifo_priority > 99 {
            return Err(format!(
                "[run] imu_fifo_priority = {}: SCHED_FIFO priorities are 1..=99 (0: off)",
                self.imu_fifo_priority
            ));
        }
        if !(self.resume_within_s.is_finite() && self.resume_within_s >= 0.0) {
            return Err(format!(
                "[run] resume_within_s = {}: must be zero or positive seconds",
                self.resume_within_s
            ));
        }
        if !(self.status_interval_s.is_finite() && self.status_interval_s > 0.0) {
            return Err(format!(
                "[run] status_interval_s = {}: must be positive seconds",
                self.status_interval_s
            ));
        }
        Ok(())
    }
}

/// The cpus this process may run on, ascending (its affinity mask: all of the machine's, or
/// what `CPUAffinity=` / taskset left); `[0]` when the kernel does not say.
pub fn allowed_cpus() -> Vec<usize> {
    // SAFETY: cpu_set_t is plain data; sched_getaffinity(0, ...) fills it for this thread
    // (called before any pinning, it is the process's mask), CPU_ISSET only reads inside it.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        if libc::sched_getaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &mut set) != 0 {
            return vec![0];
        }
        (0..libc::CPU_SETSIZE as usize)
            .filter(|&c| libc::CPU_ISSET(c, &set))
            .collect()
    }
}

/// Pins the calling thread to `core`.
pub fn pin_current_thread(core: usize) -> Result<(), String> {
    // SAFETY: cpu_set_t is plain data; CPU_ZERO/CPU_SET only write inside it, and
    // sched_setaffinity(0, ...) applies to the calling thread.
    unsafe {
        let mut set: libc::cpu_set_t = std::mem::zeroed();
        libc::CPU_ZERO(&mut set);
        libc::CPU_SET(core, &mut set);
        if libc::sched_setaffinity(0, std::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
            return Err(format!(
                "cannot pin to core {core}: {}",
                std::io::Error::last_os_error()
            ));
        }
    }
    Ok(())
}

/// SCHED_FIFO at `priority` for the calling thread.
pub fn realtime_current_thread(priority: u8) -> Result<(), String> {
    let param = libc::sched_param {
        sched_priority: i32::from(priority),
    };
    // SAFETY: a valid sched_param; pid 0 is the calling thread.
    let rc = unsafe { libc::sched_setscheduler(0, libc::SCHED_FIFO, &param) };
    if rc != 0 {
        return Err(format!(
            "SCHED_FIFO {priority} refused ({}): grant CAP_SYS_NICE or an RLIMIT_RTPRIO (systemd \
             AmbientCapabilities=CAP_SYS_NICE or LimitRTPRIO=)",
            std::io::Error::last_os_error()
        ));
    }
    Ok(())
}

/// The calling thread's `Cpus_allowed_list` from /proc, as the kernel reports it.
pub fn current_thread_cpus_allowed() -> Option<String> {
    // SAFETY: gettid has no preconditions.
    let tid = unsafe { libc::gettid() };
    let status = std::fs::read_to_string(format!("/proc/self/task/{tid}/status")).ok()?;
    status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .map(|v| v.trim().to_owned())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn defaults_put_imu_last_and_cloud_before_it() {
        let p = RunParams::default();
        assert_eq!(placement(&p, &[0, 1]), (Some(1), Some(0)));
        assert_eq!(placement(&p, &[0, 1, 2, 3, 4, 5, 6, 7]), (Some(7), Some(6)));
        assert_eq!(placement(&p, &[0]), (None, None));
        // systemd's CPUAffinity=2 3 on a 4-core machine: the same cores as without it.
        assert_eq!(placement(&p, &[2, 3]), (Some(3), Some(2)));
        let p = RunParams {
            imu_core: Some(0),
            cloud_core: Some(3),
            ..p
        };
        assert_eq!(placement(&p, &[0, 1, 2, 3]), (Some(0), Some(3)));
    }

    #[test]
    fn invalid_settings_name_the_key() {
        let p = RunParams {
            imu_core: Some(2),
            ..RunParams::default()
        };
        let e = p.validate(&[0, 1]).unwrap_err();
        assert!(
            e.contains("[run] imu_core = 2") && e.contains("cpus 0,1 only"),
            "{e}"
        );
        assert!(p.validate(&[2, 3]).is_ok());
        let p = RunParams {
            imu_fifo_priority: 120,
            ..RunParams::default()
        };
        assert!(p
            .validate(&[0, 1])
            .unwrap_err()
            .contains("imu_fifo_priority"));
        assert!(RunParams::default().validate(&[0]).is_ok());
    }

    #[test]
    fn pinning_shows_in_proc() {
        let allowed = allowed_cpus();
        assert!(!allowed.is_empty());
        let core = *allowed.last().unwrap();
        std::thread::spawn(move || {
            pin_current_thread(core).unwrap();
            assert_eq!(current_thread_cpus_allowed().unwrap(), core.to_string());
        })
        .join()
        .unwrap();
    }
}
