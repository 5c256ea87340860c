#!/usr/bin/env python3
"""Print the fleet's telemetry: every robot is a MAVLink system of its own, the leader the
fleet's (formationd's `[goal_server] system_id`), robot k (the other robots in the order of
[[robots]] in the configuration) the fleet's id + k; each sends LOCAL_POSITION_NED.

    python3 telemetry.py --url udpout:127.0.0.1:14550 --seconds 5 --robots 4

Exit 0 when every one of --robots robots was heard.
"""
import time

from common import connect, fail, parse_args


def extra(p):
    p.add_argument("--seconds", type=float, default=5.0)
    p.add_argument("--robots", type=int, default=1, help="robots that must be heard")


def main():
    args = parse_args(__doc__, extra)
    m = connect(args)
    seen = {}
    end = time.time() + args.seconds
    while time.time() < end:
        msg = m.recv_match(type=["LOCAL_POSITION_NED", "STATUSTEXT"], blocking=True, timeout=0.5)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT":
            print("formationd: " + msg.text)
            continue
        k = msg.get_srcSystem() - m.target_system
        seen[k] = msg
        print("robot %d: east %.2f m north %.2f m, v_east %.2f v_north %.2f m/s" % (k, msg.y, msg.x, msg.vy, msg.vx))
    if len(seen) < args.robots:
        fail("heard %d of %d robots" % (len(seen), args.robots))


if __name__ == "__main__":
    main()
