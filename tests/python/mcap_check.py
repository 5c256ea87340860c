#!/usr/bin/env python3
"""Reads a Formation MCAP recording with the `mcap` package from PyPI (an independent reader)
and checks it against the run's trace.csv.

    mcap_check.py --mcap run.mcap --trace trace.csv --metrics metrics.json   (simulate)
    mcap_check.py --mcap rec.mcap --ids a,b,c [--records N] [--goals G]      (run --record)

Checks: every channel exists with its schema (Foxglove's well-known types by name, JSON
schemas that parse and name the fields the messages carry); /tf has one FrameTransform per
robot per traced tick and every /robots/<id>/state one message per traced tick; log times are
monotonic in file order on every channel; poses on /tf and on the state topics match trace.csv
to 2e-6; the scene holds the bounds, the obstacles, every body and every leader's path; /log
holds one line per mode change of metrics.json; /metrics is the run's metrics.  A recording
of `run --record` has no trace: there the robots are --ids and the file must hold --records
robot records (a transform and a state each), the same number for every robot, with times
one tick apart at most --max-gap seconds, a fleet status every 0.1 s that counts every
robot's mode, the first robot a leader with no formation error and every other one a finite
error in every tick, and for --goals G goals sent, G `/goals` messages, new paths and log lines, and for --denials
D at least D warnings of the goal server on /log.

Exit 0 when every check passed, 1 at the first failure (one "error: <step>: ..." line).
"""

import argparse
import csv
import json
import math
import os
import sys

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from checks import fail, ok, run_main  # noqa: E402

from mcap.reader import make_reader  # noqa: E402

POSE_TOLERANCE = 2e-6  # trace.csv has 6 decimals, the recording a millionth


def read_trace(path):
    """Rows of trace.csv per robot id, in file order."""
    rows = {}
    with open(path, newline="") as f:
        for r in csv.DictReader(f):
            rows.setdefault(r["robot"], []).append(r)
    return rows


def check_schemas(summary, robots):
    """Every expected topic has one channel with the expected schema; returns topic -> channel id."""
    expected = {"/tf": "foxglove.FrameTransform", "/scene": "foxglove.SceneUpdate", "/log": "foxglove.Log",
                "/metrics": "formation.Metrics", "/status": "formation.FleetStatus", "/goals": "formation.Goals"}
    for rid in robots:
        expected["/robots/%s/state" % rid] = "formation.RobotState"
    channels = {}
    for cid, ch in summary.channels.items():
        if ch.topic in channels:
            fail("channels", "topic %s has two channels" % ch.topic)
        channels[ch.topic] = cid
    for topic, name in expected.items():
        if topic not in channels:
            fail("channels", "no channel %s (have %s)" % (topic, sorted(channels)))
        ch = summary.channels[channels[topic]]
        schema = summary.schemas.get(ch.schema_id)
        if schema is None or schema.name != name:
            fail("schemas", "%s has schema %s, not %s" % (topic, schema and schema.name, name))
        if schema.encoding != "jsonschema" or ch.message_encoding != "json":
            fail("schemas", "%s: encoding %s/%s, not jsonschema/json" % (topic, schema.encoding, ch.message_encoding))
        parsed = json.loads(schema.data)
        if parsed.get("type") != "object" or not parsed.get("properties"):
            fail("schemas", "%s: the schema lists no properties" % topic)
    ok("channels", "%d channels, each with its schema: %s" % (len(expected), ", ".join(sorted(expected))))
    return channels


def read_messages(path, robots):
    """The summary, topic -> channel id, and topic -> [(log time, message)] of a recording."""
    with open(path, "rb") as f:
        reader = make_reader(f)
        summary = reader.get_summary()
        if summary is None or summary.statistics is None:
            fail("summary", "the file has no summary section (not finished?)")
        channels = check_schemas(summary, robots)
        schema_props = {cid: set(json.loads(summary.schemas[ch.schema_id].data)["properties"])
                        for cid, ch in summary.channels.items()}
        messages = {topic: [] for topic in channels}
        last_time = {}
        for schema, channel, message in reader.iter_messages(log_time_order=False):
            cid = channel.id
            if message.log_time < last_time.get(cid, 0):
                fail("time", "%s: log time %d after %d" % (channel.topic, message.log_time, last_time[cid]))
            last_time[cid] = message.log_time
            body = json.loads(message.data)
            extra = set(body) - schema_props[cid]
            if extra:
                fail("schemas", "%s carries fields its schema lacks: %s" % (channel.topic, sorted(extra)))
            messages[channel.topic].append((message.log_time, body))
    ok("time", "log times monotonic on every channel; every field is in its schema")
    topic_of = {cid: ch.topic for cid, ch in summary.channels.items()}
    stats = summary.statistics
    total = sum(len(m) for m in messages.values())
    if stats.message_count != total:
        fail("summary", "statistics count %d messages, the file holds %d" % (stats.message_count, total))
    for cid, n in stats.channel_message_counts.items():
        if n != len(messages[topic_of[cid]]):
            fail("summary", "%s: statistics %d, file %d" % (topic_of[cid], n, len(messages[topic_of[cid]])))
    ok("summary", "%d messages, as the summary says" % total)
    return messages


def transforms_of(messages):
    """/tf per child frame, checking the parent frame."""
    tf_of = {}
    for _, m in messages["/tf"]:
        if m["parent_frame_id"] != "map":
            fail("tf", "parent frame %r" % m["parent_frame_id"])
        tf_of.setdefault(m["child_frame_id"], []).append(m)
    return tf_of


def check_scene(messages, robots, leaders):
    """Every /scene message holds the whole scene: after a seek a player shows only the last."""
    want = {"bounds", "obstacles"} | {"body/%s" % r for r in robots} | {"path/%s" % r for r in leaders}
    if not messages["/scene"]:
        fail("scene", "no /scene message")
    for t, m in messages["/scene"]:
        ids = {e["id"] for e in m["entities"]}
        if not want <= ids:
            fail("scene", "the scene at %d ns lacks %s" % (t, sorted(want - ids)))
    ok("scene", "%d scene messages, each with %s" % (len(messages["/scene"]), sorted(ids)))


def check_simulation(args):
    trace = read_trace(args.trace)
    with open(args.metrics) as f:
        metrics = json.load(f)
    robots = [r["id"] for r in metrics["robots"]]
    if sorted(robots) != sorted(trace):
        fail("trace", "trace.csv robots %s, metrics.json robots %s" % (sorted(trace), robots))
    messages = read_messages(args.mcap, robots)
    rows = sum(len(r) for r in trace.values())
    tf = messages["/tf"]
    if len(tf) != rows:
        fail("counts", "/tf has %d transforms, trace.csv %d rows" % (len(tf), rows))
    tf_of = transforms_of(messages)
    worst = 0.0
    for rid in robots:
        states = messages["/robots/%s/state" % rid]
        if len(states) != len(trace[rid]) or len(tf_of.get(rid, [])) != len(trace[rid]):
            fail("counts", "%s: %d states and %d transforms for %d trace rows"
                 % (rid, len(states), len(tf_of.get(rid, [])), len(trace[rid])))
        for row, (t, state), tfm in zip(trace[rid], states, tf_of[rid]):
            want_t = float(row["time_s"])
            if abs(t * 1e-9 - want_t) > 1e-4:
                fail("poses", "%s: message at %.6f s, trace row at %.4f s" % (rid, t * 1e-9, want_t))
            x, y, th = float(row["x_m"]), float(row["y_m"]), float(row["theta_rad"])
            q = tfm["rotation"]
            yaw = 2.0 * math.atan2(q["z"], q["w"])
            dyaw = abs(math.remainder(yaw - th, 2.0 * math.pi))
            d = max(abs(state["x"] - x), abs(state["y"] - y), abs(math.remainder(state["theta"] - th, 2 * math.pi)),
                    abs(tfm["translation"]["x"] - x), abs(tfm["translation"]["y"] - y), dyaw)
            worst = max(worst, d)
            if d > POSE_TOLERANCE:
                fail("poses", "%s at %.2f s: recorded (%.6f, %.6f, %.6f) / tf (%.6f, %.6f, yaw %.6f), trace (%s, %s, %s)"
                     % (rid, want_t, state["x"], state["y"], state["theta"], tfm["translation"]["x"],
                        tfm["translation"]["y"], yaw, x, y, th))
            if state["mode"] != row["mode"]:
                fail("poses", "%s at %.2f s: mode %s, trace %s" % (rid, want_t, state["mode"], row["mode"]))
    ok("counts", "%d robots x ticks: /tf %d, per robot %s" % (len(robots), len(tf), len(trace[robots[0]])))
    ok("poses", "every pose matches trace.csv (worst difference %.1e)" % worst)
    check_scene(messages, robots, [r["id"] for r in metrics["robots"] if r["role"] == "leader"])

    changes = sum(r["mode_transitions"] for r in metrics["robots"])
    logs = messages["/log"]
    if len(logs) != changes:
        fail("log", "%d log lines for %d mode changes" % (len(logs), changes))
    if any("->" not in m["message"] for _, m in logs):
        fail("log", "a log line is not a mode change")
    ok("log", "%d mode changes" % len(logs))

    recorded = messages["/metrics"]
    if len(recorded) != 1 or recorded[0][1]["goal_reached"] != metrics["goal_reached"] \
            or len(recorded[0][1]["robots"]) != len(robots):
        fail("metrics", "/metrics is not the run's metrics.json")
    ok("metrics", "goal_reached %s" % metrics["goal_reached"])


def check_live(args):
    robots = args.ids.split(",")
    messages = read_messages(args.mcap, robots)
    tf_of = transforms_of(messages)
    per_robot = {rid: len(messages["/robots/%s/state" % rid]) for rid in robots}
    if len(set(per_robot.values())) != 1 or per_robot[robots[0]] < 2:
        fail("counts", "states per robot %s" % per_robot)
    if args.records is not None and sum(per_robot.values()) != args.records:
        fail("counts", "states per robot %s, the run reported %d records" % (per_robot, args.records))
    for rid in robots:
        if len(tf_of.get(rid, [])) != per_robot[rid]:
            fail("counts", "%s: %d transforms, %d states" % (rid, len(tf_of.get(rid, [])), per_robot[rid]))
        states = messages["/robots/%s/state" % rid]
        times = [t * 1e-9 for t, _ in states]
        gap = max(b - a for a, b in zip(times, times[1:]))
        if gap > args.max_gap:
            fail("counts", "%s: %.4f s between two records (at most %.4f)" % (rid, gap, args.max_gap))
        for (_, s), tfm in zip(states, tf_of[rid]):
            if abs(s["x"] - tfm["translation"]["x"]) > 1e-9 or abs(s["y"] - tfm["translation"]["y"]) > 1e-9:
                fail("poses", "%s: the state and the transform of one tick disagree" % rid)
    ok("counts", "%d records, %d per robot, transforms and states agree"
       % (sum(per_robot.values()), per_robot[robots[0]]))
    # Formation errors as the controller measured them: 0 for a leader (the first id), a
    # finite distance of metres for every follower in every tick.
    errors = {rid: [s["formation_error"] for _, s in messages["/robots/%s/state" % rid]] for rid in robots}
    if any(e != 0 for e in errors[robots[0]]):
        fail("errors", "the leader %s has a formation error" % robots[0])
    for rid in robots[1:]:
        bad = [e for e in errors[rid] if e is None or not 0 <= e < 100]
        if bad:
            fail("errors", "%s: %d formation errors missing or absurd, e.g. %r" % (rid, len(bad), bad[0]))
    ok("errors", "followers' formation errors, last: %s"
       % ", ".join("%s %.3f m" % (rid, errors[rid][-1]) for rid in robots[1:]))
    modes = {s["mode"] for rid in robots for _, s in messages["/robots/%s/state" % rid]}
    ok("modes", "modes recorded: %s; %d log lines" % (sorted(modes), len(messages["/log"])))
    check_scene(messages, robots, [])

    # The fleet's status at 10 Hz of loop time, consistent with the robots' states.
    status = messages["/status"]
    t_first = messages["/robots/%s/state" % robots[0]][0][0] * 1e-9
    t_last = messages["/robots/%s/state" % robots[0]][-1][0] * 1e-9
    want = (t_last - t_first) * 10.0
    if len(status) < 0.9 * want or len(status) > want + 2:
        fail("status", "%d status messages over %.2f s (10 Hz)" % (len(status), t_last - t_first))
    for _, s in status:
        if s["robots"] != len(robots) or sum(s["modes"].values()) != len(robots) \
                or s["failsafe"] != s["modes"]["FAILSAFE"]:
            fail("status", "an inconsistent status: %r" % s)
    ok("status", "%d fleet status messages, each counting every robot's mode" % len(status))

    # Goals received: one /goals message, one new path in the scene and one log line each.
    if args.goals is not None:
        goals = messages["/goals"]
        paths = [e for _, m in messages["/scene"] for e in m["entities"] if e["id"].startswith("path/")]
        missions = [m for _, m in messages["/log"] if "new mission" in m["message"]]
        if len(goals) != args.goals or len(missions) != args.goals or len(paths) < args.goals:
            fail("goals", "%d /goals messages, %d mission log lines, %d paths for %d goals sent"
                 % (len(goals), len(missions), len(paths), args.goals))
        for _, g in goals:
            if not g["subgoals"] or g["robot"] not in robots:
                fail("goals", "a goal message without sub-goals or robot: %r" % g)
        last = goals[-1][1]["subgoals"][-1]
        ok("goals", "%d goals recorded, the last to (%.2f, %.2f)" % (len(goals), last["x"], last["y"]))
    if args.denials is not None:
        denials = [m["message"] for _, m in messages["/log"]
                   if m["name"] == "goal server" and m["level"] == 3 and "denied" in m["message"]]
        if len(denials) < args.denials:
            fail("denials", "%d denials on /log, %d sent" % (len(denials), args.denials))
        ok("denials", "on /log as warnings: %s" % "; ".join(denials))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mcap", required=True)
    ap.add_argument("--trace", help="trace.csv of the simulate run")
    ap.add_argument("--metrics", help="metrics.json of the simulate run")
    ap.add_argument("--ids", help="robot ids of a run --record recording, comma-separated")
    ap.add_argument("--records", type=int, help="robot records the run reported writing")
    ap.add_argument("--max-gap", type=float, default=0.1, help="most time between two records of a robot, s")
    ap.add_argument("--goals", type=int, help="goals the run was sent (run --record)")
    ap.add_argument("--denials", type=int, help="goals the run denied (run --record)")
    args = ap.parse_args()
    if args.trace and args.metrics:
        check_simulation(args)
    elif args.ids:
        check_live(args)
    else:
        fail("usage", "give --trace and --metrics, or --ids")


if __name__ == "__main__":
    run_main(main)
