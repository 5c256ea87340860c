#!/usr/bin/env python3
"""Change the formation spacing at run time with PARAM_SET, and read it back.

    python3 spacing.py --url udpout:127.0.0.1:14550 --value 1.5

FORM_SPACING scales every follower's slot distance (1.0: as configured). formationd validates
it like the configuration: a spacing that would make a follower overlap its leader is
refused, and PARAM_VALUE then carries the old value. Exit 0 when the new value is in force,
2 when refused.
"""
import time

from common import connect, fail, parse_args


def extra(p):
    p.add_argument("--name", default="FORM_SPACING")
    p.add_argument("--value", type=float, required=True)


def main():
    args = parse_args(__doc__, extra)
    m = connect(args)
    from pymavlink import mavutil

    m.mav.param_set_send(m.target_system, m.target_component, args.name.encode(), args.value, mavutil.mavlink.MAV_PARAM_TYPE_REAL32)
    deadline = time.time() + 10.0
    denied = None
    while time.time() < deadline:
        msg = m.recv_match(type=["PARAM_VALUE", "STATUSTEXT"], blocking=True, timeout=1.0)
        if msg is None:
            continue
        if msg.get_type() == "STATUSTEXT" and "denied" in msg.text:
            denied = msg.text
        if msg.get_type() == "PARAM_VALUE" and msg.param_id == args.name:
            print("%s = %g" % (msg.param_id, msg.param_value))
            if abs(msg.param_value - args.value) < 1e-6:
                return
            time.sleep(0.2)
            while True:
                more = m.recv_match(type="STATUSTEXT", blocking=False)
                if more is None:
                    break
                if "denied" in more.text:
                    denied = more.text
            fail(denied or "value not taken", code=2)
    fail("no PARAM_VALUE for " + args.name)


if __name__ == "__main__":
    main()
