//! The link over real loopback sockets, decoded by the `mavlink` crate as a receiver would.

use std::net::{SocketAddr, UdpSocket};
use std::time::Duration;

use mavlink::dialects::common::{MavMessage, MavState, TIMESYNC_DATA};
use mavlink::{MavHeader, MavlinkReader, MavlinkVersion};
use proptest::prelude::*;

use maploc_link::{messages, Address, LinkState, UdpLink};

const US: Address = Address {
    system_id: 1,
    component_id: 197,
};

/// A peer (the autopilot's side) and a link that sends to it.
fn pair() -> (UdpSocket, UdpLink) {
    let peer = UdpSocket::bind("127.0.0.1:0").unwrap();
    peer.set_read_timeout(Some(Duration::from_secs(5))).unwrap();
    let link = UdpLink::open(
        "127.0.0.1:0".parse().unwrap(),
        peer.local_addr().unwrap(),
        US,
        false,
    )
    .unwrap();
    (peer, link)
}

fn receive(peer: &UdpSocket) -> (MavHeader, MavMessage, SocketAddr) {
    let mut buf = [0u8; 512];
    let (n, from) = peer.recv_from(&mut buf).expect("a datagram within 5 s");
    let (h, m) = MavlinkReader::new(&buf[..n])
        .read_message::<MavMessage>(MavlinkVersion::V2)
        .expect("a valid MAVLink 2 frame (CRC checked by the reader)");
    (h, m, from)
}

#[test]
fn heartbeats_arrive_from_our_address_with_increasing_sequence() {
    let (peer, mut link) = pair();
    link.send(&messages::heartbeat(LinkState::BeforeFirstFix));
    link.send(&messages::heartbeat(LinkState::Lost));
    let (h1, m1, _) = receive(&peer);
    let (h2, m2, _) = receive(&peer);
    assert_eq!((h1.system_id, h1.component_id), (1, 197));
    assert_eq!(h2.sequence, h1.sequence.wrapping_add(1));
    match (m1, m2) {
        (MavMessage::HEARTBEAT(a), MavMessage::HEARTBEAT(b)) => {
            assert_eq!(a.system_status, MavState::MAV_STATE_STANDBY);
            assert_eq!(b.system_status, MavState::MAV_STATE_CRITICAL);
            assert!(a.base_mode.is_empty(), "never claim to be armed");
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(link.counters.sent, 2);
}

fn send_from(peer: &UdpSocket, to: SocketAddr, msg: &MavMessage) {
    let mut frame = Vec::new();
    let header = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 0,
    };
    mavlink::write_v2_msg(&mut frame, header, msg).unwrap();
    peer.send_to(&frame, to).unwrap();
}

/// Polls until the link has read `datagrams` (sockets on loopback deliver promptly, but
/// asynchronously).
fn poll_until(link: &mut UdpLink, datagrams: u64, now_ns: i64) {
    for _ in 0..500 {
        link.poll(now_ns);
        if link.counters.datagrams_in >= datagrams {
            return;
        }
        std::thread::sleep(Duration::from_millis(2));
    }
    panic!(
        "the link read {} of {datagrams} datagrams",
        link.counters.datagrams_in
    );
}

#[test]
fn a_timesync_request_is_answered_to_its_sender() {
    let (peer, mut link) = pair();
    let request = MavMessage::TIMESYNC(TIMESYNC_DATA {
        tc1: 0,
        ts1: 777,
        target_system: 0,
        target_component: 0,
    });
    send_from(&peer, link.local_addr().unwrap(), &request);
    poll_until(&mut link, 1, 123_456_789);
    let (_, answer, _) = receive(&peer);
    match answer {
        MavMessage::TIMESYNC(t) => {
            assert_eq!((t.tc1, t.ts1), (123_456_789, 777));
            assert_eq!((t.target_system, t.target_component), (1, 1));
        }
        other => panic!("{other:?}"),
    }
    assert_eq!(link.counters.replies, 1);
}

#[test]
fn sending_with_nobody_listening_is_counted_not_fatal() {
    let gone = UdpSocket::bind("127.0.0.1:0").unwrap();
    let target = gone.local_addr().unwrap();
    drop(gone);
    let mut link = UdpLink::open("127.0.0.1:0".parse().unwrap(), target, US, false).unwrap();
    for _ in 0..10 {
        link.send(&messages::heartbeat(LinkState::Tracking));
        link.poll(0);
    }
    assert_eq!(link.counters.sent + link.counters.send_failures, 10);
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 64, ..ProptestConfig::default() })]

    /// Whatever arrives, the link neither panics nor stops streaming.
    #[test]
    fn arbitrary_datagrams_never_stop_the_stream(
        datagrams in prop::collection::vec(prop::collection::vec(any::<u8>(), 0..600), 1..8)
    ) {
        let (peer, mut link) = pair();
        let to = link.local_addr().unwrap();
        for d in &datagrams {
            peer.send_to(d, to).unwrap();
        }
        poll_until(&mut link, datagrams.len() as u64, 0);
        link.send(&messages::heartbeat(LinkState::Tracking));
        let (_, m, _) = receive(&peer);
        prop_assert!(matches!(m, MavMessage::HEARTBEAT(_)));
        let c = link.counters;
        prop_assert_eq!(c.datagrams_in, datagrams.len() as u64);
        // Random bytes are almost never a valid frame: nearly all are malformed.
        prop_assert!(c.malformed_in + c.ignored_in + c.replies >= 1);
    }
}

#[test]
fn a_signing_link_sends_frames_that_verify_with_its_key_and_not_with_another() {
    let (peer, mut link) = pair();
    link.sign_with([42u8; 32], 3);
    link.send(&messages::heartbeat(LinkState::Tracking));
    let mut buf = [0u8; 512];
    let (n, _) = peer.recv_from(&mut buf).unwrap();
    let bytes = &buf[..n];
    assert_eq!(bytes[2] & 0x01, 0x01, "incompat flag: signed");
    let verify = |key: [u8; 32]| {
        let signing =
            mavlink::SigningData::from_config(mavlink::SigningConfig::new(key, 0, false, false));
        MavlinkReader::new(bytes)
            .read_message_signed::<MavMessage>(MavlinkVersion::V2, Some(&signing))
            .map(|(_, m)| m)
    };
    assert!(matches!(verify([42u8; 32]), Ok(MavMessage::HEARTBEAT(_))));
    assert!(verify([43u8; 32]).is_err(), "a wrong key is rejected");
}
