//! The UDP socket beside the pure mapping: MAVLink 2 out to the router or autopilot, and the
//! few answers we owe (TIMESYNC, COMMAND_ACK). Non-blocking: the link thread never waits on
//! the network, and nobody listening (ICMP port unreachable) is normal, not an error.

use std::io::{self, ErrorKind};
use std::net::{SocketAddr, UdpSocket};

use mavlink::dialects::common::MavMessage;
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion, SigningConfig, SigningData};

use crate::incoming::{respond, Address, Response};

/// Largest MAVLink 2 frame (280 B signed); one message per datagram.
const FRAME_MAX: usize = 280;
/// Datagrams read per [`UdpLink::poll`], so a flood cannot starve the sender.
const POLL_MAX_DATAGRAMS: usize = 64;
/// Messages decoded per datagram at most (a 1500 B datagram holds fewer).
const DATAGRAM_MAX_MESSAGES: usize = 128;

/// What the link did, for the status line.
#[derive(Copy, Clone, Debug, Default, PartialEq, Eq)]
pub struct LinkCounters {
    pub sent: u64,
    /// Sends that failed: nobody listening, or the socket buffer full. The stream goes on.
    pub send_failures: u64,
    pub datagrams_in: u64,
    /// Datagrams with no valid MAVLink 2 message in them.
    pub malformed_in: u64,
    pub replies: u64,
    /// Valid messages that were not for us or need no answer.
    pub ignored_in: u64,
}

pub struct UdpLink {
    socket: UdpSocket,
    target: SocketAddr,
    us: Address,
    latch_system_id: bool,
    sequence: u8,
    frame: [u8; FRAME_MAX],
    datagram: [u8; 2048],
    signing: Option<SigningData>,
    pub counters: LinkCounters,
}

impl UdpLink {
    /// Binds `bind` (loopback unless configured otherwise) and sends to `target`.
    pub fn open(
        bind: SocketAddr,
        target: SocketAddr,
        us: Address,
        latch_system_id: bool,
    ) -> io::Result<Self> {
        let socket = UdpSocket::bind(bind)?;
        socket.set_nonblocking(true)?;
        Ok(UdpLink {
            socket,
            target,
            us,
            latch_system_id,
            sequence: 0,
            frame: [0; FRAME_MAX],
            datagram: [0; 2048],
            signing: None,
            counters: LinkCounters::default(),
        })
    }

    /// Signs every message sent from now on with `key` (MAVLink 2 signing, `link_id` our
    /// stream's); incoming messages are still accepted unsigned.
    pub fn sign_with(&mut self, key: [u8; 32], link_id: u8) {
        self.signing = Some(SigningData::from_config(SigningConfig::new(
            key, link_id, true, true,
        )));
    }

    pub fn local_addr(&self) -> io::Result<SocketAddr> {
        self.socket.local_addr()
    }

    pub fn address(&self) -> Address {
        self.us
    }

    /// Sends one message to the target. Never blocks; a failure is counted, not returned.
    pub fn send(&mut self, msg: &MavMessage) {
        let target = self.target;
        self.send_to(msg, target);
    }

    fn send_to(&mut self, msg: &MavMessage, to: SocketAddr) {
        let header = MavHeader {
            system_id: u32::from(self.us.system_id),
            component_id: self.us.component_id,
            sequence: self.sequence,
        };
        self.sequence = self.sequence.wrapping_add(1);
        let mut out: &mut [u8] = &mut self.frame;
        let len = match mavlink::write_v2_msg_signed(&mut out, header, msg, self.signing.as_ref()) {
            Ok(n) => n,
            Err(_) => {
                self.counters.send_failures += 1;
                return;
            }
        };
        match self.socket.send_to(&self.frame[..len], to) {
            Ok(_) => self.counters.sent += 1,
            Err(_) => self.counters.send_failures += 1,
        }
    }

    /// Reads what has arrived (at most [`POLL_MAX_DATAGRAMS`]) and answers it; `now_ns` is the
    /// daemon's clock for TIMESYNC. Returns the datagrams read.
    pub fn poll(&mut self, now_ns: i64) -> usize {
        let mut read = 0;
        while read < POLL_MAX_DATAGRAMS {
            let (n, from) = match self.socket.recv_from(&mut self.datagram) {
                Ok(r) => r,
                Err(e) if e.kind() == ErrorKind::WouldBlock => break,
                // ICMP errors of earlier sends surface here on Linux: not about this read.
                Err(_) => {
                    read += 1;
                    continue;
                }
            };
            read += 1;
            self.counters.datagrams_in += 1;
            self.handle_datagram(n, from, now_ns);
        }
        read
    }

    fn handle_datagram(&mut self, len: usize, from: SocketAddr, now_ns: i64) {
        let bytes = self.datagram;
        let mut reader = MavlinkReader::new(&bytes[..len]);
        let mut valid = 0;
        for _ in 0..DATAGRAM_MAX_MESSAGES {
            match reader.read_message::<MavMessage>(MavlinkVersion::V2) {
                Ok((header, msg)) => {
                    valid += 1;
                    match respond(self.us, &header, &msg, now_ns) {
                        Response::Reply(answer) => {
                            self.counters.replies += 1;
                            self.send_to(&answer, from);
                        }
                        Response::Autopilot { system_id } => {
                            if self.latch_system_id {
                                self.us.system_id = system_id;
                            }
                            self.counters.ignored_in += 1;
                        }
                        Response::Ignore => self.counters.ignored_in += 1,
                    }
                }
                Err(mavlink::error::MessageReadError::Io(_)) => break,
                // A known frame with an invalid field; the reader has moved past it.
                Err(mavlink::error::MessageReadError::Parse(_)) => continue,
            }
        }
        if valid == 0 {
            self.counters.malformed_in += 1;
        }
    }
}
