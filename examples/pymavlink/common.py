"""Shared helpers of the Formation pymavlink examples."""
import argparse
import os
import sys
import time


def parse_args(description, extra=None):
    p = argparse.ArgumentParser(description=description)
    p.add_argument("--url", default="udpout:127.0.0.1:14550", help="formationd goal server, as pymavlink sees it")
    p.add_argument("--timeout", type=float, default=120.0, help="seconds before giving up")
    p.add_argument("--mavlink1", action="store_true", help="speak MAVLink 1 (the default is MAVLink 2)")
    if extra:
        extra(p)
    args = p.parse_args()
    if not args.mavlink1:
        os.environ["MAVLINK20"] = "1"
    return args


def connect(args):
    """Connects, announces ourselves (formationd answers whoever talks to it) and waits for
    the fleet's HEARTBEAT: a ground rover's, from component 1 (the robots' own systems say
    mode FOLLOW; the fleet's is the first, but a follower's may arrive first on a busy link).
    Returns the connection, with target_system and target_component set to the fleet's."""
    from pymavlink import mavutil

    m = mavutil.mavlink_connection(args.url, source_system=254, source_component=190)
    deadline = time.time() + min(args.timeout, 20.0)
    while time.time() < deadline:
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)
        hb = m.recv_match(type="HEARTBEAT", blocking=True, timeout=1.0)
        follower = hb is not None and hb.custom_mode == 6  # FOLLOW
        if hb is not None and hb.type == mavutil.mavlink.MAV_TYPE_GROUND_ROVER and not follower:
            m.target_system = hb.get_srcSystem()
            m.target_component = hb.get_srcComponent()
            return m
    fail("no HEARTBEAT from formationd at " + args.url)


def fail(msg, code=1):
    print("error: " + msg, file=sys.stderr)
    sys.exit(code)


def denial(msg):
    """True when a STATUSTEXT reports a denial."""
    return msg.get_type() == "STATUSTEXT" and "denied" in msg.text


def keep_alive(m, state={}):
    """Sends our HEARTBEAT once a second: the goal server forgets clients that go quiet, and
    a ground station that waits for a long goal must not be forgotten."""
    from pymavlink import mavutil

    now = time.time()
    if now - state.get("last", 0.0) >= 1.0:
        state["last"] = now
        m.mav.heartbeat_send(mavutil.mavlink.MAV_TYPE_GCS, mavutil.mavlink.MAV_AUTOPILOT_INVALID, 0, 0, 0)


def wait_reached(m, last_seq, timeout):
    """Waits for MISSION_ITEM_REACHED of `last_seq`, printing progress; fails on a denial."""
    deadline = time.time() + timeout
    while time.time() < deadline:
        keep_alive(m)
        msg = m.recv_match(type=["MISSION_ITEM_REACHED", "STATUSTEXT"], blocking=True, timeout=1.0)
        if msg is None:
            continue
        if denial(msg):
            fail(msg.text, code=2)
        if msg.get_type() == "STATUSTEXT":
            print("formationd: " + msg.text)
        elif msg.get_type() == "MISSION_ITEM_REACHED":
            print("reached item %d" % msg.seq)
            if msg.seq >= last_seq:
                return
    fail("timed out waiting for item %d" % last_seq)
