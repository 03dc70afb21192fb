//! What to do with a message that arrived (mavlink-output.md §8): process only broadcasts and
//! what is addressed to us; the router forwards the rest. Nothing from the network changes the
//! localizer.

use mavlink::dialects::common::{MavAutopilot, MavMessage};
use mavlink::MavHeader;

use crate::messages;

/// Our address on the MAVLink network.
#[derive(Copy, Clone, Debug, PartialEq, Eq)]
pub struct Address {
    pub system_id: u8,
    pub component_id: u8,
}

/// The decision for one incoming message.
// Used at once and never stored: boxing the reply would only add an allocation per answer.
#[allow(clippy::large_enum_variant)]
#[derive(Clone, Debug, PartialEq)]
pub enum Response {
    /// Send this back to the sender.
    Reply(MavMessage),
    /// An autopilot announced itself with this system id (latch it when configured to).
    Autopilot { system_id: u8 },
    /// Nothing to do (counted).
    Ignore,
}

fn for_us(us: Address, system: u8, component: u8) -> bool {
    (system == 0 || system == us.system_id) && (component == 0 || component == us.component_id)
}

/// Classifies `msg` from `from`; `now_ns` is our clock for TIMESYNC answers.
pub fn respond(us: Address, from: &MavHeader, msg: &MavMessage, now_ns: i64) -> Response {
    let (sys, comp) = (from.system_id.min(255) as u8, from.component_id);
    match msg {
        MavMessage::TIMESYNC(t)
            if t.tc1 == 0 && for_us(us, t.target_system, t.target_component) =>
        {
            Response::Reply(messages::timesync_reply(now_ns, t.ts1, sys, comp))
        }
        MavMessage::COMMAND_LONG(c)
            if c.target_system == us.system_id && c.target_component == us.component_id =>
        {
            Response::Reply(messages::command_unsupported(c.command, sys, comp))
        }
        MavMessage::COMMAND_INT(c)
            if c.target_system == us.system_id && c.target_component == us.component_id =>
        {
            Response::Reply(messages::command_unsupported(c.command, sys, comp))
        }
        MavMessage::HEARTBEAT(h) if h.autopilot != MavAutopilot::MAV_AUTOPILOT_INVALID => {
            Response::Autopilot { system_id: sys }
        }
        _ => Response::Ignore,
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use mavlink::dialects::common::{
        MavCmd, MavResult, COMMAND_LONG_DATA, HEARTBEAT_DATA, TIMESYNC_DATA,
    };

    const US: Address = Address {
        system_id: 1,
        component_id: 197,
    };
    const PX4: MavHeader = MavHeader {
        system_id: 1,
        component_id: 1,
        sequence: 7,
    };

    fn timesync(tc1: i64, sys: u8, comp: u8) -> MavMessage {
        MavMessage::TIMESYNC(TIMESYNC_DATA {
            tc1,
            ts1: 42,
            target_system: sys,
            target_component: comp,
        })
    }

    #[test]
    fn a_timesync_request_to_us_or_everyone_is_answered_with_our_clock() {
        for (sys, comp) in [(0, 0), (1, 197), (1, 0)] {
            match respond(US, &PX4, &timesync(0, sys, comp), 5_000) {
                Response::Reply(MavMessage::TIMESYNC(t)) => {
                    assert_eq!((t.tc1, t.ts1), (5_000, 42));
                    assert_eq!((t.target_system, t.target_component), (1, 1));
                }
                other => panic!("{other:?}"),
            }
        }
        // A reply (tc1 != 0) or a request for someone else is not ours to answer.
        assert_eq!(respond(US, &PX4, &timesync(9, 0, 0), 1), Response::Ignore);
        assert_eq!(respond(US, &PX4, &timesync(0, 1, 191), 1), Response::Ignore);
    }

    #[test]
    fn a_command_to_us_is_unsupported_and_to_others_ignored() {
        let cmd = |comp| {
            MavMessage::COMMAND_LONG(COMMAND_LONG_DATA {
                param1: 0.0,
                param2: 0.0,
                param3: 0.0,
                param4: 0.0,
                param5: 0.0,
                param6: 0.0,
                param7: 0.0,
                command: MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN,
                target_system: 1,
                target_component: comp,
                confirmation: 0,
            })
        };
        match respond(US, &PX4, &cmd(197), 0) {
            Response::Reply(MavMessage::COMMAND_ACK(a)) => {
                assert_eq!(a.result, MavResult::MAV_RESULT_UNSUPPORTED);
                assert_eq!(a.command, MavCmd::MAV_CMD_PREFLIGHT_REBOOT_SHUTDOWN);
            }
            other => panic!("{other:?}"),
        }
        assert_eq!(respond(US, &PX4, &cmd(1), 0), Response::Ignore);
    }

    #[test]
    fn an_autopilot_heartbeat_names_its_system_and_ours_do_not() {
        let hb = |autopilot| {
            MavMessage::HEARTBEAT(HEARTBEAT_DATA {
                autopilot,
                ..HEARTBEAT_DATA::default()
            })
        };
        let from = MavHeader {
            system_id: 3,
            ..PX4
        };
        assert_eq!(
            respond(US, &from, &hb(MavAutopilot::MAV_AUTOPILOT_PX4), 0),
            Response::Autopilot { system_id: 3 }
        );
        assert_eq!(
            respond(US, &from, &hb(MavAutopilot::MAV_AUTOPILOT_INVALID), 0),
            Response::Ignore
        );
    }
}
