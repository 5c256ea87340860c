#!/usr/bin/env python3
"""A Foxglove WebSocket client (protocol v1, with the `websockets` package) against a running
`formationd run --foxglove ADDR`.

    foxglove_live.py --url ws://127.0.0.1:PORT --ids leader,left,right,tail --rate 100 [--seconds 3]

Checks: the server selects the `foxglove.websocket.v1` subprotocol and sends Server Info, then
Advertise with every channel (Foxglove's schema names, JSON schemas that parse); a Subscribe to
/tf, /scene and the first robot's state brings the scene at once (bounds, obstacles, every
body) and then Message Data frames on the subscription ids only, with log times monotonic per
robot; every robot's /tf arrives at the loop's rate (within 15 %) over --seconds; an
Unsubscribe stops /tf; a malformed request gets a warning Status and the connection stays up.

Exit 0 when every check passed, 1 at the first failure (one "error: <step>: ..." line), 2 when
--timeout ran out.
"""

import argparse
import json
import os
import struct
import sys
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from checks import fail, ok, run_main, start_watchdog  # noqa: E402

from websockets.sync.client import connect  # noqa: E402

SUBPROTOCOL = "foxglove.websocket.v1"


def recv_json(ws, op, timeout=5.0):
    """The next text message with `op` (other text messages are skipped, binary ones too)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        m = ws.recv(timeout=max(0.01, deadline - time.monotonic()))
        if isinstance(m, str):
            v = json.loads(m)
            if v.get("op") == op:
                return v
    fail(op, "no %s message within %.0f s" % (op, timeout))


def data_frame(m):
    """(subscription id, log time ns, payload) of a Message Data frame."""
    if not isinstance(m, bytes) or len(m) < 13 or m[0] != 0x01:
        fail("data", "not a Message Data frame: %r" % (m[:16],))
    sub, t = struct.unpack_from("<IQ", m, 1)
    return sub, t, json.loads(m[13:])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--url", required=True)
    ap.add_argument("--ids", required=True, help="robot ids, comma-separated")
    ap.add_argument("--rate", type=float, required=True, help="the loop's rate, Hz")
    ap.add_argument("--seconds", type=float, default=3.0)
    ap.add_argument("--timeout", type=float, default=60.0)
    args = ap.parse_args()
    start_watchdog(args.timeout)
    robots = args.ids.split(",")

    deadline = time.monotonic() + 20
    while True:
        try:
            ws = connect(args.url, subprotocols=[SUBPROTOCOL], open_timeout=5)
            break
        except OSError as e:
            if time.monotonic() > deadline:
                fail("connect", "%s: %s" % (args.url, e))
            time.sleep(0.2)
    with ws:
        if ws.subprotocol != SUBPROTOCOL:
            fail("connect", "the server chose subprotocol %r" % ws.subprotocol)
        info = recv_json(ws, "serverInfo")
        ok("connect", "%s, server %s" % (SUBPROTOCOL, info.get("name")))

        adv = recv_json(ws, "advertise")
        by_topic = {c["topic"]: c for c in adv["channels"]}
        want = {"/tf": "foxglove.FrameTransform", "/scene": "foxglove.SceneUpdate", "/log": "foxglove.Log",
                "/status": "formation.FleetStatus", "/goals": "formation.Goals"}
        want.update({"/robots/%s/state" % r: "formation.RobotState" for r in robots})
        for topic, name in want.items():
            c = by_topic.get(topic)
            if c is None or c["schemaName"] != name or c["encoding"] != "json":
                fail("advertise", "%s: %r" % (topic, c))
            if json.loads(c["schema"]).get("type") != "object":
                fail("advertise", "%s: the schema is not a JSON schema of an object" % topic)
        ok("advertise", "%d channels: %s" % (len(adv["channels"]), ", ".join(sorted(by_topic))))

        first = "/robots/%s/state" % robots[0]
        subs = {10: by_topic["/tf"]["id"], 11: by_topic["/scene"]["id"], 12: by_topic[first]["id"]}
        ws.send(json.dumps({"op": "subscribe",
                            "subscriptions": [{"id": s, "channelId": c} for s, c in subs.items()]}))
        scene_ids, tf_times, states = set(), {r: [] for r in robots}, 0
        t0 = None
        while True:
            m = ws.recv(timeout=5)
            if isinstance(m, str):
                continue
            sub, t, body = data_frame(m)
            if sub not in subs:
                fail("data", "a frame for subscription %d, which was never made" % sub)
            if sub == 11:
                # Each scene message is the whole scene (a new plan sends it all again).
                scene_ids = {e["id"] for e in body["entities"]}
            elif sub == 10:
                rid = body["child_frame_id"]
                if rid not in tf_times:
                    fail("data", "a transform of unknown robot %r" % rid)
                if tf_times[rid] and t < tf_times[rid][-1]:
                    fail("data", "%s: log time went back (%d after %d)" % (rid, t, tf_times[rid][-1]))
                if t0 is None:
                    t0 = time.monotonic()
                tf_times[rid].append(t)
            else:
                if body["robot"] != robots[0]:
                    fail("data", "the state of %r on %s" % (body["robot"], first))
                states += 1
            if t0 is not None and time.monotonic() - t0 >= args.seconds:
                break
        scene_want = {"bounds", "obstacles"} | {"body/%s" % r for r in robots}
        if not scene_want <= scene_ids:
            fail("scene", "the scene lacks %s" % sorted(scene_want - scene_ids))
        ok("scene", "entities %s" % sorted(scene_ids))
        for rid, ts in tf_times.items():
            if len(ts) < 2:
                fail("rate", "%s: %d transforms" % (rid, len(ts)))
            span = (ts[-1] - ts[0]) * 1e-9
            rate = (len(ts) - 1) / span if span > 0 else 0.0
            if abs(rate - args.rate) > 0.15 * args.rate:
                fail("rate", "%s: %.1f transforms/s (loop time), the loop runs at %.0f Hz" % (rid, rate, args.rate))
        wall = (len(tf_times[robots[0]])) / args.seconds
        if wall < 0.85 * args.rate:
            fail("rate", "%.1f transforms/s of %s arrived in wall time, the loop runs at %.0f Hz"
                 % (wall, robots[0], args.rate))
        if states == 0:
            fail("rate", "no state of %s" % robots[0])
        ok("rate", "per robot %s transforms in %.1f s (%.0f/s arriving); %d states of %s"
           % ({r: len(t) for r, t in tf_times.items()}, args.seconds, wall, states, robots[0]))

        ws.send("{not json")
        status = recv_json(ws, "status")
        if status.get("level") != 1:
            fail("status", "a malformed request got %r" % status)
        ok("status", "a malformed request: warning %r" % status["message"])

        ws.send(json.dumps({"op": "unsubscribe", "subscriptionIds": [10]}))
        # The server answers its requests in order on one stream: the warning for this
        # unsupported op comes after the unsubscribe took effect. /tf frames before it were in
        # flight (skipped by recv_json); after it, none may come.
        ws.send(json.dumps({"op": "marker"}))
        marker = recv_json(ws, "status")
        if "marker" not in marker.get("message", ""):
            fail("unsubscribe", "expected the marker's warning, got %r" % marker)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            try:
                m = ws.recv(timeout=0.1)
            except TimeoutError:
                continue
            if isinstance(m, bytes) and data_frame(m)[0] == 10:
                fail("unsubscribe", "a /tf frame after unsubscribing")
        ok("unsubscribe", "no /tf after unsubscribing; the other subscriptions go on")


if __name__ == "__main__":
    run_main(main)
