//! The systemd notify protocol (sd_notify(3)): datagrams of newline-separated `KEY=VALUE`
//! assignments to the Unix socket `$NOTIFY_SOCKET` names — a path, or `@name` for a socket in
//! the abstract namespace. A few lines, so no crate.

use std::io;
use std::os::linux::net::SocketAddrExt;
use std::os::unix::net::{SocketAddr, UnixDatagram};
use std::time::Duration;

/// A connection to the service manager's notify socket.
#[derive(Debug)]
pub struct Notifier {
    socket: UnixDatagram,
    addr: SocketAddr,
    name: String,
}

impl Notifier {
    /// From `$NOTIFY_SOCKET`: `Ok(None)` when it is unset (not started by systemd with
    /// `Type=notify`), an error naming the socket when it cannot be used.
    pub fn from_env() -> Result<Option<Notifier>, String> {
        match std::env::var("NOTIFY_SOCKET") {
            Ok(name) if !name.is_empty() => Notifier::to_socket(&name).map(Some),
            _ => Ok(None),
        }
    }

    /// To the socket `name` (a path, or `@name`: abstract).
    pub fn to_socket(name: &str) -> Result<Notifier, String> {
        let fail = |e: io::Error| format!("NOTIFY_SOCKET={name}: {e}");
        let addr = match name.strip_prefix('@') {
            Some(abstract_name) => SocketAddr::from_abstract_name(abstract_name.as_bytes()),
            None if name.starts_with('/') => SocketAddr::from_pathname(name),
            None => {
                return Err(format!(
                    "NOTIFY_SOCKET={name}: neither an absolute path nor @abstract"
                ))
            }
        }
        .map_err(fail)?;
        let socket = UnixDatagram::unbound().map_err(fail)?;
        // A full socket buffer (a service manager that does not read) must not block the
        // status thread; the next message tries again.
        socket.set_nonblocking(true).map_err(fail)?;
        Ok(Notifier {
            socket,
            addr,
            name: name.to_owned(),
        })
    }

    /// Sends one message, e.g. `READY=1` or `STATUS=...\n` lines.
    pub fn send(&self, message: &str) -> Result<(), String> {
        self.socket
            .send_to_addr(message.as_bytes(), &self.addr)
            .map(|_| ())
            .map_err(|e| format!("NOTIFY_SOCKET={}: {e}", self.name))
    }
}

/// The watchdog interval from `$WATCHDOG_USEC`, when `$WATCHDOG_PID` is unset or this process.
pub fn watchdog_from_env() -> Option<Duration> {
    watchdog_interval(
        std::env::var("WATCHDOG_USEC").ok().as_deref(),
        std::env::var("WATCHDOG_PID").ok().as_deref(),
        std::process::id(),
    )
}

/// `WATCHDOG_USEC` and `WATCHDOG_PID` as sd_watchdog_enabled(3) reads them: the interval, or
/// `None` (unset, zero, unreadable, or meant for another process).
pub fn watchdog_interval(usec: Option<&str>, pid: Option<&str>, our_pid: u32) -> Option<Duration> {
    let usec: u64 = usec?.trim().parse().ok().filter(|&u| u > 0)?;
    if let Some(pid) = pid {
        if pid.trim().parse::<u32>().ok() != Some(our_pid) {
            return None;
        }
    }
    Some(Duration::from_micros(usec))
}

/// A `STATUS=` message: one line (the protocol separates assignments by newlines).
pub fn status_message(line: &str) -> String {
    format!("STATUS={}", line.replace('\n', " "))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_watchdog_variables_are_read_as_systemd_sets_them() {
        let s = Duration::from_secs;
        assert_eq!(watchdog_interval(Some("5000000"), None, 7), Some(s(5)));
        assert_eq!(watchdog_interval(Some("5000000"), Some("7"), 7), Some(s(5)));
        assert_eq!(watchdog_interval(Some("5000000"), Some("8"), 7), None);
        assert_eq!(watchdog_interval(Some("0"), None, 7), None);
        assert_eq!(watchdog_interval(Some("soon"), None, 7), None);
        assert_eq!(watchdog_interval(None, Some("7"), 7), None);
    }

    #[test]
    fn messages_reach_a_path_socket_and_an_abstract_one() {
        let dir = tempfile::tempdir().unwrap();
        let path = dir.path().join("notify");
        let listener = UnixDatagram::bind(&path).unwrap();
        let n = Notifier::to_socket(path.to_str().unwrap()).unwrap();
        n.send("READY=1").unwrap();
        let mut buf = [0u8; 64];
        let got = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..got], b"READY=1");

        let name = format!("maploc-test-{}", std::process::id());
        let addr = SocketAddr::from_abstract_name(name.as_bytes()).unwrap();
        let listener = UnixDatagram::bind_addr(&addr).unwrap();
        let n = Notifier::to_socket(&format!("@{name}")).unwrap();
        n.send(&status_message("TRACKING\nimu 250 Hz")).unwrap();
        let got = listener.recv(&mut buf).unwrap();
        assert_eq!(&buf[..got], b"STATUS=TRACKING imu 250 Hz");
    }

    #[test]
    fn a_bad_socket_name_or_a_missing_socket_is_an_error_naming_it() {
        let e = Notifier::to_socket("relative/path").unwrap_err();
        assert!(e.contains("NOTIFY_SOCKET=relative/path"), "{e}");
        let n = Notifier::to_socket("/nonexistent/notify").unwrap();
        let e = n.send("READY=1").unwrap_err();
        assert!(e.contains("/nonexistent/notify"), "{e}");
    }
}
