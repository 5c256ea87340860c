#!/usr/bin/env python3
"""Upload a mission of waypoints with the MAVLink mission protocol, start it, and wait until
the leader has reached every item.

    python3 mission.py --url udpout:127.0.0.1:14550 --points 10,8 20,6 27,8

Each point is x,y (east, north) in metres. Items go out as MISSION_ITEM_INT with
MAV_CMD_NAV_WAYPOINT in MAV_FRAME_LOCAL_NED (x = north * 1e4, y = east * 1e4).
"""
import time

from common import connect, fail, parse_args, wait_reached


def extra(p):
    p.add_argument("--points", nargs="+", required=True, help="x,y pairs (east,north), m")


def main():
    args = parse_args(__doc__, extra)
    points = [tuple(float(v) for v in s.split(",")) for s in args.points]
    m = connect(args)
    from pymavlink import mavutil

    mav = mavutil.mavlink
    m.mav.mission_count_send(m.target_system, m.target_component, len(points))
    deadline = time.time() + 30.0
    while True:
        if time.time() > deadline:
            fail("mission upload timed out")
        msg = m.recv_match(type=["MISSION_REQUEST_INT", "MISSION_REQUEST", "MISSION_ACK"], blocking=True, timeout=2.0)
        if msg is None:
            continue
        if msg.get_type() == "MISSION_ACK":
            if msg.type != mav.MAV_MISSION_ACCEPTED:
                fail("mission denied: result %d" % msg.type, code=2)
            break
        x, y = points[msg.seq]
        m.mav.mission_item_int_send(
            m.target_system, m.target_component, msg.seq, mav.MAV_FRAME_LOCAL_NED, mav.MAV_CMD_NAV_WAYPOINT,
            0, 1, 0, 0, 0, 0, int(round(y * 1e4)), int(round(x * 1e4)), 0.0)
    print("mission of %d items uploaded" % len(points))
    m.mav.command_long_send(m.target_system, m.target_component, mav.MAV_CMD_MISSION_START, 0, 0, len(points) - 1, 0, 0, 0, 0, 0)
    ack = m.recv_match(type="COMMAND_ACK", blocking=True, timeout=5.0)
    if ack is None or ack.result != mav.MAV_RESULT_ACCEPTED:
        fail("MISSION_START not accepted: %s" % ack, code=2)
    wait_reached(m, len(points) - 1, args.timeout)
    print("mission complete")


if __name__ == "__main__":
    main()
