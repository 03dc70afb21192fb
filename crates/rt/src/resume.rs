//! What a restart in flight resumes from: the last published pose, the biases and gravity,
//! written atomically about once a second (temporary file, fsync, rename, fsync of the
//! folder), so that a supervisor's restart has no rest period to wait for and no stale origin.

use std::io::Write;
use std::path::{Path, PathBuf};

use serde::{Deserialize, Serialize};

/// The state file in the state directory.
pub const STATE_FILE: &str = "state.json";

/// The localizer's state worth resuming from.
#[derive(Copy, Clone, Debug, PartialEq, Serialize, Deserialize)]
pub struct PersistedState {
    /// Wall-clock time of the estimate, seconds since the UNIX epoch: a restarted process has
    /// a new monotonic clock, so freshness is judged on the wall clock.
    pub unix_time_s: f64,
    /// The estimate's host monotonic time in the process that wrote it, ns.
    pub host_t_ns: i64,
    /// `t_map_imu`: position (m) and quaternion (x, y, z, w).
    pub position: [f64; 3],
    pub orientation_xyzw: [f64; 4],
    pub velocity_map: [f64; 3],
    pub accel_bias: [f64; 3],
    pub gyro_bias: [f64; 3],
    pub gravity_map: [f64; 3],
    /// Only a pose that was tracked is worth resuming from.
    pub tracked: bool,
}

/// The current wall-clock time, seconds since the UNIX epoch.
pub fn unix_now_s() -> f64 {
    std::time::SystemTime::now()
        .duration_since(std::time::UNIX_EPOCH)
        .map_or(0.0, |d| d.as_secs_f64())
}

/// Replaces `dir/state.json` atomically: a reader (or a power cut) sees the old or the new file.
pub fn write(dir: &Path, state: &PersistedState) -> std::io::Result<()> {
    let path = dir.join(STATE_FILE);
    let tmp = dir.join(format!("{STATE_FILE}.tmp"));
    let text = serde_json::to_string_pretty(state).map_err(std::io::Error::other)?;
    let mut f = std::fs::File::create(&tmp)?;
    f.write_all(text.as_bytes())?;
    f.sync_all()?;
    drop(f);
    std::fs::rename(&tmp, &path)?;
    std::fs::File::open(dir)?.sync_all()
}

/// Why there is nothing to resume from, for the log.
#[derive(Clone, Debug, PartialEq)]
pub enum NoResume {
    Missing(PathBuf),
    Unreadable(String),
    Stale { age_s: f64, limit_s: f64 },
    NotTracked,
}

impl std::fmt::Display for NoResume {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            NoResume::Missing(p) => write!(f, "no saved state at {}", p.display()),
            NoResume::Unreadable(e) => write!(f, "the saved state is unreadable: {e}"),
            NoResume::Stale { age_s, limit_s } => write!(
                f,
                "the saved state is {age_s:.1} s old (resume only within {limit_s} s)"
            ),
            NoResume::NotTracked => write!(f, "the saved state was not tracked"),
        }
    }
}

/// The saved state of `dir`, when it is at most `within_s` old at `now_unix_s` and tracked.
pub fn read_fresh(dir: &Path, within_s: f64, now_unix_s: f64) -> Result<PersistedState, NoResume> {
    let path = dir.join(STATE_FILE);
    let text = match std::fs::read_to_string(&path) {
        Ok(t) => t,
        Err(e) if e.kind() == std::io::ErrorKind::NotFound => return Err(NoResume::Missing(path)),
        Err(e) => return Err(NoResume::Unreadable(format!("{}: {e}", path.display()))),
    };
    let s: PersistedState = serde_json::from_str(&text)
        .map_err(|e| NoResume::Unreadable(format!("{}: {e}", path.display())))?;
    let age_s = now_unix_s - s.unix_time_s;
    if !(age_s.is_finite() && (0.0..=within_s).contains(&age_s)) {
        return Err(NoResume::Stale {
            age_s,
            limit_s: within_s,
        });
    }
    if !s.tracked {
        return Err(NoResume::NotTracked);
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn state(unix_time_s: f64, tracked: bool) -> PersistedState {
        PersistedState {
            unix_time_s,
            host_t_ns: 5,
            position: [1.0, 2.0, 3.0],
            orientation_xyzw: [0.0, 0.0, 0.0, 1.0],
            velocity_map: [0.1, 0.0, 0.0],
            accel_bias: [0.01, 0.0, 0.0],
            gyro_bias: [0.0, 0.001, 0.0],
            gravity_map: [0.0, 0.0, -9.81],
            tracked,
        }
    }

    #[test]
    fn written_state_reads_back_while_fresh_and_tracked() {
        let dir = tempfile::tempdir().unwrap();
        let s = state(1000.0, true);
        write(dir.path(), &s).unwrap();
        assert_eq!(read_fresh(dir.path(), 30.0, 1010.0), Ok(s));
        assert!(
            !dir.path().join("state.json.tmp").exists(),
            "renamed into place"
        );
        assert!(matches!(
            read_fresh(dir.path(), 30.0, 1031.0),
            Err(NoResume::Stale { .. })
        ));
        // A clock that went backwards is no proof of freshness.
        assert!(matches!(
            read_fresh(dir.path(), 30.0, 990.0),
            Err(NoResume::Stale { .. })
        ));
        write(dir.path(), &state(1000.0, false)).unwrap();
        assert_eq!(
            read_fresh(dir.path(), 30.0, 1001.0),
            Err(NoResume::NotTracked)
        );
    }

    #[test]
    fn missing_and_broken_files_say_so() {
        let dir = tempfile::tempdir().unwrap();
        let e = read_fresh(dir.path(), 30.0, 0.0).unwrap_err();
        assert!(matches!(e, NoResume::Missing(_)), "{e}");
        std::fs::write(dir.path().join(STATE_FILE), "{ not json").unwrap();
        let e = read_fresh(dir.path(), 30.0, 0.0).unwrap_err();
        assert!(e.to_string().contains("state.json"), "{e}");
    }
}
