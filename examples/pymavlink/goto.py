#!/usr/bin/env python3
"""Send the fleet's leader to one goal and wait until it arrives.

    python3 goto.py --url udpout:127.0.0.1:14550 --x 20 --y 8

x is east, y north, in metres in the map frame. The goal goes out as
SET_POSITION_TARGET_LOCAL_NED (position only, MAV_FRAME_LOCAL_NED: north = y, east = x).
Exit 0 on arrival, 2 when formationd denies the goal (the reason is printed), 1 on timeout.
"""
import time

from common import connect, denial, fail, parse_args, wait_reached


def extra(p):
    p.add_argument("--x", type=float, required=True, help="goal east, m")
    p.add_argument("--y", type=float, required=True, help="goal north, m")


def main():
    args = parse_args(__doc__, extra)
    m = connect(args)
    from pymavlink import mavutil

    mask = 0b0000_1111_1111_1000  # use x, y, z; ignore velocity, acceleration, yaw, yaw rate
    m.mav.set_position_target_local_ned_send(
        0, m.target_system, m.target_component, mavutil.mavlink.MAV_FRAME_LOCAL_NED, mask,
        args.y, args.x, 0.0, 0, 0, 0, 0, 0, 0, 0, 0)
    # The goal is accepted or denied with a STATUSTEXT.
    deadline = time.time() + 10.0
    while time.time() < deadline:
        msg = m.recv_match(type="STATUSTEXT", blocking=True, timeout=1.0)
        if msg is None:
            continue
        if denial(msg):
            fail(msg.text, code=2)
        if "accepted" in msg.text:
            print("formationd: " + msg.text)
            break
    else:
        fail("no answer to the goal")
    wait_reached(m, 0, args.timeout)
    print("arrived")


if __name__ == "__main__":
    main()
