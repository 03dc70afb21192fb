#!/usr/bin/env python3
"""An independent decoder of `maploc run`'s stream: pymavlink, not the crate that encodes it.

Runs the daemon on a short simulated sequence, receives its UDP stream and decodes every
datagram with pymavlink's MAVLink 2 parser (CRC and CRC_EXTRA checked, no robust parsing).
Checks the ids and the ODOMETRY fields a PX4 or ArduPilot reads. Exits non-zero on the first
violation, printing what it found.

usage: check_stream.py MAPLOC_BINARY
"""
import math
import socket
import subprocess
import sys
import tempfile
import time

from pymavlink.dialects.v20 import common as mavlink2

MAV_FRAME_LOCAL_FRD = 20
MAV_FRAME_BODY_FRD = 12
MAV_ESTIMATOR_TYPE_VISION = 2


def fail(why):
    print(f"pymavlink check FAILED: {why}", file=sys.stderr)
    sys.exit(1)


def main():
    binary = sys.argv[1]
    with tempfile.TemporaryDirectory() as d:
        subprocess.run([binary, "simulate", d, "--duration", "3", "--resolution", "320x240"],
                       check=True, stdout=subprocess.DEVNULL)
        sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        sock.bind(("127.0.0.1", 0))
        sock.settimeout(0.2)
        port = sock.getsockname()[1]
        daemon = subprocess.Popen(
            [binary, "run", "--source", f"sequence:{d}", "--mavlink", f"udp:127.0.0.1:{port}"],
            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        parser = mavlink2.MAVLink(None)
        parser.robust_parsing = False
        msgs, datagrams = [], 0
        deadline = time.time() + 60
        while time.time() < deadline:
            try:
                data, _ = sock.recvfrom(2048)
            except socket.timeout:
                if daemon.poll() is not None:
                    break
                continue
            datagrams += 1
            try:
                got = parser.parse_buffer(data) or []
            except mavlink2.MAVError as e:
                fail(f"datagram {datagrams} does not decode: {e}")
            if len(got) != 1:
                fail(f"datagram {datagrams} holds {len(got)} messages, not one")
            msgs.extend(got)
        out, err = daemon.communicate(timeout=10)
        if daemon.returncode != 0:
            fail(f"maploc run exited {daemon.returncode}\n{out}\n{err}")

    heartbeats = [m for m in msgs if m.get_type() == "HEARTBEAT"]
    odometry = [m for m in msgs if m.get_type() == "ODOMETRY"]
    others = {m.get_type() for m in msgs} - {"HEARTBEAT", "ODOMETRY"}
    if others:
        fail(f"unexpected messages {others}")
    if len(heartbeats) < 2 or len(odometry) < 100:
        fail(f"{len(heartbeats)} HEARTBEAT, {len(odometry)} ODOMETRY")
    for m in msgs:
        if (m.get_srcSystem(), m.get_srcComponent()) != (1, 197):
            fail(f"{m.get_type()} from {m.get_srcSystem()}/{m.get_srcComponent()}, not 1/197")
    for h in heartbeats:
        if (h.type, h.autopilot, h.base_mode) != (18, 8, 0):
            fail(f"HEARTBEAT type/autopilot/base_mode {h.type}/{h.autopilot}/{h.base_mode}")
        if h.system_status not in (3, 4, 5):
            fail(f"HEARTBEAT system_status {h.system_status}")
    last = -1
    for o in odometry:
        if o.time_usec <= last:
            fail(f"time_usec not increasing: {o.time_usec} after {last}")
        last = o.time_usec
        if (o.frame_id, o.child_frame_id) != (MAV_FRAME_LOCAL_FRD, MAV_FRAME_BODY_FRD):
            fail(f"frames {o.frame_id}/{o.child_frame_id}: ArduPilot takes only 20/12")
        if o.estimator_type != MAV_ESTIMATOR_TYPE_VISION:
            fail(f"estimator_type {o.estimator_type}")
        if not -1 <= o.quality <= 100:
            fail(f"quality {o.quality}")
        if o.quality > 0:
            n = math.sqrt(sum(v * v for v in o.q))
            if abs(n - 1.0) > 1e-5:
                fail(f"|q| = {n}")
            if not all(math.isfinite(v) for v in (o.x, o.y, o.z)):
                fail("non-finite position with quality > 0")
            c = o.pose_covariance
            if not (math.isfinite(c[0]) and c[0] > 0.0):
                fail(f"pose_covariance[0] = {c[0]}: a real variance, never 0")
            if not all(math.isfinite(c[i]) and c[i] > 0.0 for i in (0, 6, 11, 15, 18, 20)):
                fail(f"pose covariance diagonal {[c[i] for i in (0, 6, 11, 15, 18, 20)]}")
        v = o.velocity_covariance
        if o.quality > 0 and not all(math.isfinite(v[i]) and v[i] > 0.0 for i in (0, 6, 11, 15, 18, 20)):
            fail(f"velocity covariance diagonal {[v[i] for i in (0, 6, 11, 15, 18, 20)]}")
    span = (odometry[-1].time_usec - odometry[0].time_usec) * 1e-6
    rate = (len(odometry) - 1) / span
    if rate < 45.0:
        fail(f"{rate:.1f} ODOMETRY per second")
    print(f"pymavlink check: {len(msgs)} messages in {datagrams} datagrams decoded (CRC valid), "
          f"{len(heartbeats)} HEARTBEAT, {len(odometry)} ODOMETRY at {rate:.1f} Hz over {span:.2f} s")


if __name__ == "__main__":
    main()
