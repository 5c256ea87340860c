#!/usr/bin/env python3
"""MAVSDK (native ctypes binding, mavsdk 4.1) test driver for the formationd goal server.

Usage (the server listens, so MAVSDK has to send first: MAVSDK 2+/4.x spells that
"udpout://HOST:PORT"; "udp://" is deprecated and "udpin://" would listen instead):

    .venv/bin/python tests/python/mavsdk_fleet.py --url udpout://127.0.0.1:14550 \
        --origin 47.397742,8.545594 --home 0,0 --goal 6,4 \
        --mission 5,0 5,5 0,5 --robots 4 --timeout 150

Every check prints one line "ok <step>: ..." to stdout.  The first failed check
prints one line "error: <step>: ..." to stderr and the script exits with 1 (2 when
the overall --timeout runs out).  MAVSDK's own WARN/ERROR log lines go to stderr,
prefixed "mavsdk[...]".

All mavsdk calls below use the synchronous ctypes API of mavsdk 4.1
(site-packages/mavsdk/...); each blocking call runs in a helper thread with its own
timeout, so no step can hang: see call().
"""

import argparse
import math
import os
import re
import sys
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from checks import (OUT_LOCK, Frame, add_timing_args, budget, elapsed, fail,  # noqa: E402
                    info, ok, remaining, run_main, start_watchdog)


# --------------------------------------------------------------------------- calls


def call(step, what, fn, *args, timeout=15.0):
    """Run one blocking mavsdk call in a daemon thread, with a timeout.

    Returns (result, exception): the exception the call raised, or None.  A call that
    does not return within the timeout is a failed check.
    """
    box = {}

    def run():
        try:
            box["r"] = fn(*args)
        except BaseException as e:  # noqa: BLE001 - handed back to the caller
            box["e"] = e

    t = threading.Thread(target=run, name=what, daemon=True)
    t.start()
    limit = budget(timeout)
    t.join(limit)
    if t.is_alive():
        fail(step, "%s did not return within %.1f s" % (what, limit))
    return box.get("r"), box.get("e")


def call_ok(step, what, fn, *args, timeout=15.0):
    """Like call(), but an exception is a failed check too."""
    r, e = call(step, what, fn, *args, timeout=timeout)
    if e is not None:
        fail(step, "%s failed: %s: %s" % (what, type(e).__name__, e))
    return r


def wait_until(step, what, probe, timeout, period=0.1):
    """Poll probe() until it returns (True, value) or the timeout runs out.

    probe() returns (done, value, description); on timeout the last description is
    reported.
    """
    limit = budget(timeout)
    end = time.monotonic() + limit
    last = "no sample"
    while True:
        try:
            done, value, last = probe()
        except Exception as e:  # noqa: BLE001 - a probe error is a sample like any other
            done, value, last = False, None, "%s: %s" % (type(e).__name__, e)
        if done:
            return value
        if time.monotonic() >= end:
            fail(step, "%s not reached within %.1f s (last: %s)" % (what, limit, last))
        time.sleep(period)


# --------------------------------------------------------------------------- helpers


def mode_name(telemetry):
    """Flight mode name for messages; never raises."""
    try:
        return telemetry.flight_mode().name
    except Exception as e:  # noqa: BLE001 - only used in report lines
        return "?(%s)" % e


def finite(*values):
    return all(v is not None and math.isfinite(v) for v in values)


def parse_xy(text, what):
    try:
        x, y = (float(v) for v in text.split(","))
    except ValueError:
        raise argparse.ArgumentTypeError("%s must be X,Y (metres), got %r" % (what, text))
    return x, y


# --------------------------------------------------------------------------- main


def disarmed_denies(step, args, tel, action, mission, leader_xy, glat, glon, alt,
                    ActionError, ActionResult, MissionRawError, MissionRawResult):
    """While disarmed, a goal (goto_location) and a mission start must be DENIED."""
    st = args.step_timeout
    (xd, yd), _p = leader_xy()
    _r, err = call(step, "goto_location while disarmed", action.goto_location, glat, glon, alt,
                   args.goal_yaw, timeout=st)
    if err is None:
        fail(step, "goto_location was accepted while disarmed (expected DENIED)")
    if not isinstance(err, ActionError) or err.result not in (ActionResult.COMMAND_DENIED,
                                                                ActionResult.FAILED):
        fail(step, "goto_location while disarmed: expected COMMAND_DENIED, got %s: %s"
             % (type(err).__name__, err))
    ok(step, "goto_location while disarmed -> %s" % err.result.name)
    _r, err = call(step, "start_mission while disarmed", mission.start_mission, timeout=st)
    if err is None:
        fail(step, "start_mission was accepted while disarmed (expected DENIED)")
    if not isinstance(err, MissionRawError) or err.result in (MissionRawResult.TIMEOUT,
                                                               MissionRawResult.NO_SYSTEM,
                                                               MissionRawResult.BUSY):
        fail(step, "start_mission while disarmed: expected DENIED, got %s: %s"
             % (type(err).__name__, err))
    ok(step, "start_mission while disarmed -> %s" % err.result.name)
    time.sleep(min(1.0, remaining()))
    (xe, ye), _p = leader_xy()
    moved = math.hypot(xe - xd, ye - yd)
    if moved > 0.1:
        fail(step, "leader moved %.2f m while disarmed" % moved)
    if tel.armed():
        fail(step, "armed became true by itself")
    ok(step, "leader still (moved %.3f m), still disarmed" % moved)
    # Leave it in HOLD for the re-arm (a denied GUIDED switch may or may not have happened).
    _r, err = call(step, "hold()", action.hold, timeout=st)
    info(step, "hold() while disarmed -> %s; flight mode %s"
         % ("ok" if err is None else err, mode_name(tel)))


_COORD = re.compile(r"^-[0-9.]+(e-?[0-9]+)?,-?[0-9.]+(e-?[0-9]+)?$")


def parse_args(argv=None):
    argv = list(sys.argv[1:] if argv is None else argv)
    # "X,Y" with a negative X ("-3,2") looks like an option to argparse; a leading space
    # makes it a plain value (float() ignores the space).
    argv = [" " + a if _COORD.match(a) else a for a in argv]
    p = argparse.ArgumentParser(
        description="Drive a formationd fleet through MAVSDK 4.1 (native binding) and check "
        "telemetry, parameters, mission, goto, hold, disarm/arm and a follower's own system.",
        epilog="Example: %(prog)s --url udpout://127.0.0.1:14550 --origin 47.397742,8.545594 "
        "--home 0,0 --goal 6,4 --mission 5,0 5,5 0,5",
    )
    p.add_argument("--url", required=True,
                   help="MAVSDK connection URL; the server listens, so use udpout://HOST:PORT "
                   "(MAVSDK sends first)")
    p.add_argument("--origin", required=True, type=lambda s: parse_xy(s, "--origin"),
                   metavar="LAT,LON", help="[map] origin in degrees")
    p.add_argument("--home", required=True, type=lambda s: parse_xy(s, "--home"),
                   metavar="X,Y", help="the leader's start position in map metres")
    p.add_argument("--goal", required=True, type=lambda s: parse_xy(s, "--goal"),
                   metavar="X,Y", help="goto_location target in map metres")
    p.add_argument("--mission", required=True, nargs="+", type=lambda s: parse_xy(s, "--mission"),
                   metavar="X,Y", help="mission waypoints in map metres (home is added as item 0)")
    p.add_argument("--robots", type=int, default=4, help="robots in the fleet (default 4)")
    p.add_argument("--sysid", type=int, default=1, help="the leader's MAVLink system id (default 1)")
    add_timing_args(p)
    p.add_argument("--mission-timeout", type=float, default=90.0,
                   help="timeout for driving the mission (default 90, cut to what is left)")
    p.add_argument("--goto-timeout", type=float, default=60.0,
                   help="timeout for reaching --goal (default 60, cut to what is left)")
    p.add_argument("--pos-tol", type=float, default=1.0,
                   help="position tolerance in metres for home/goal/arrival (default 1.0)")
    p.add_argument("--goal-yaw", type=float, default=float("nan"),
                   help="yaw_deg passed to goto_location (default nan = keep heading)")
    p.add_argument("--no-denied-check", action="store_true",
                   help="skip the check that goto/mission start are DENIED while disarmed")
    p.add_argument("--health-optional", action="store_true",
                   help="report MAVSDK's health flags but do not fail on them")
    p.add_argument("--verbose", action="store_true", help="also show MAVSDK's DEBUG/INFO log")
    a = p.parse_args(argv)
    if a.robots < 2:
        p.error("--robots must be at least 2 (the follower check needs system --sysid+1)")
    return a


def main():
    args = parse_args()
    start_watchdog(args.timeout)

    # Imported after argument parsing so that --help works without loading the C library.
    import mavsdk
    from mavsdk import ComponentType, Configuration, Mavsdk, Autopilot, Vehicle
    from mavsdk.logging import LogLevel, log_subscribe
    from mavsdk.plugins.action import Action, ActionError, ActionResult
    from mavsdk.plugins.mission_raw import MissionItem, MissionRaw, MissionRawError, MissionRawResult
    from mavsdk.plugins.param import Param
    from mavsdk.plugins.telemetry import FlightMode, Telemetry

    # MAVSDK logs to stdout by default; keep stdout for our step lines.
    # mavsdk/logging.py:33 log_subscribe(callback(level, message, file, line) -> bool),
    # returning True suppresses MAVSDK's own printing.
    def on_log(level, message, _file, _line):
        if args.verbose or level >= LogLevel.WARN:
            with OUT_LOCK:
                sys.stderr.write("mavsdk[%s] %s\n" % (level.name, message))
                sys.stderr.flush()
        return True

    log_subscribe(on_log)

    frame = Frame(*args.origin)
    leader_id = args.sysid
    follower_id = args.sysid + 1
    tol = args.pos_tol
    st = args.step_timeout

    # ------------------------------------------------------------------ connect
    step = "connect"
    # mavsdk/mavsdk.py:50 Configuration.create_with_component_type(ComponentType)
    # A ground station sends its own HEARTBEAT, which the listening server needs.
    drone = Mavsdk(Configuration.create_with_component_type(ComponentType.GROUND_STATION))
    # mavsdk/mavsdk.py:183 add_any_connection_with_handle(url) raises
    # mavsdk.exceptions.ConnectionError when the result is not SUCCESS.
    call_ok(step, "add_any_connection(%s)" % args.url, drone.add_any_connection_with_handle,
            args.url, timeout=st)
    ok(step, "mavsdk %s connection %s added" % (mavsdk.__version__, args.url))

    # ------------------------------------------------------------------ discover
    step = "discover"
    # mavsdk/mavsdk.py:252 first_autopilot(timeout_s) -> System or None
    wait_s = budget(st)
    system = call_ok(step, "first_autopilot(%.0f)" % wait_s, drone.first_autopilot, wait_s,
                     timeout=wait_s + 5.0)
    if system is None:
        fail(step, "first_autopilot(%.0f s) found no autopilot" % wait_s)
    first_id = system.get_system_id()  # mavsdk/system.py:126
    if first_id != leader_id:
        # All robots are autopilots of their own system, and first_autopilot() returns
        # whichever was heard first; then take the leader from get_systems().
        info(step, "first_autopilot() returned system %d (heard first), not the leader %d; "
             "taking %d from get_systems()" % (first_id, leader_id, leader_id))

        def find_leader():
            for s in drone.get_systems():
                if s.get_system_id() == leader_id and s.has_autopilot():
                    return True, s, "found"
            return False, None, "systems %s" % sorted(s.get_system_id() for s in drone.get_systems())

        system = wait_until(step, "system %d with an autopilot" % leader_id, find_leader, st)
    # mavsdk/system.py:195 autopilot_type() -> Autopilot, :199 vehicle_type() -> Vehicle.
    # Both come from the component-1 HEARTBEAT; MAVSDK lists a system (has_autopilot) as
    # soon as any message of its component 1 arrives, so give the HEARTBEAT a moment.
    def types():
        ap_, vt_ = system.autopilot_type(), system.vehicle_type()
        return (ap_ == Autopilot.ARDUPILOT and vt_ == Vehicle.ROVER), (ap_, vt_), (
            "autopilot type %s (want ARDUPILOT = MAV_AUTOPILOT_ARDUPILOTMEGA), vehicle type %s "
            "(want ROVER = MAV_TYPE_GROUND_ROVER)" % (ap_.name, vt_.name))

    ap, vt = wait_until(step, "system %d: ArduPilot rover HEARTBEAT" % leader_id, types, st)
    ok(step, "first_autopilot() -> system %d; leader system %d: autopilot %s, vehicle %s"
       % (first_id, system.get_system_id(), ap.name, vt.name))

    # Every robot is its own MAVLink system (leader S, followers S+1..S+N-1).
    # mavsdk 4.1 enumerates systems with Mavsdk.get_systems() (mavsdk/mavsdk.py:235).
    want_ids = set(range(leader_id, leader_id + args.robots))

    def all_robots():
        seen = {s.get_system_id(): s.has_autopilot() for s in drone.get_systems()}
        have = {i for i, has_ap in seen.items() if has_ap}
        return want_ids <= have, seen, "systems (id: has_autopilot) %s" % dict(sorted(seen.items()))

    seen = wait_until(step, "%d robot systems %s" % (args.robots, sorted(want_ids)), all_robots, st)
    ok(step, "%d robot systems discovered, each with its own autopilot: %s"
       % (args.robots, sorted(i for i in seen if seen[i])))

    # ------------------------------------------------------------------ telemetry
    step = "telemetry"
    tel = Telemetry(system)
    texts = []  # STATUSTEXTs, from MAVSDK's callback thread

    # mavsdk/plugins/telemetry/telemetry.py:3258 subscribe_status_text(callback(StatusText, user_data))
    tel.subscribe_status_text(lambda st_, _ud: texts.append(st_.text))

    def leader_xy():
        p = tel.position()  # telemetry.py:2383, NaN until the first GLOBAL_POSITION_INT
        if not finite(p.latitude_deg, p.longitude_deg):
            raise ValueError("no position yet")
        return frame.to_map(p.latitude_deg, p.longitude_deg), p

    def near(target, label):
        def probe():
            (x, y), _p = leader_xy()
            d = math.hypot(x - target[0], y - target[1])
            return d <= tol, (x, y, d), "leader at (%.2f, %.2f), %.2f m from %s" % (x, y, d, label)
        return probe

    x, y, d = wait_until(step, "position within %.1f m of --home" % tol,
                         near(args.home, "--home (%.2f, %.2f)" % args.home), st)
    ok(step, "position (%.2f, %.2f) m, %.2f m from --home (%.2f, %.2f)" % (x, y, d, *args.home))

    def attitude():
        a = tel.attitude_euler()  # telemetry.py:2775, from ATTITUDE
        return finite(a.yaw_deg), a.yaw_deg, "yaw_deg=%s" % a.yaw_deg

    yaw = wait_until(step, "a finite yaw", attitude, st)
    ok(step, "attitude yaw %.1f deg" % yaw)

    def health():
        h = tel.health()  # telemetry.py:3187
        good = h.is_global_position_ok and h.is_home_position_ok
        return good, h, ("is_global_position_ok=%s is_home_position_ok=%s"
                         % (h.is_global_position_ok, h.is_home_position_ok))

    if args.health_optional:
        h = tel.health()
        info(step, "health (not checked): is_global_position_ok=%s is_home_position_ok=%s "
             "is_local_position_ok=%s" % (h.is_global_position_ok, h.is_home_position_ok,
                                          h.is_local_position_ok))
    else:
        # MAVSDK sets global position ok from SYS_STATUS (MAV_SYS_STATUS_SENSOR_GPS present and
        # healthy) or, when SYS_STATUS has no GPS bit, from GPS_RAW_INT (fix>=3, >=8 sats);
        # home ok once HOME_POSITION arrives.
        h = wait_until(step, "health global position ok and home position ok "
                       "(needs SYS_STATUS GPS sensor bits or GPS_RAW_INT, and HOME_POSITION)",
                       health, st)
        ok(step, "health is_global_position_ok=%s is_home_position_ok=%s is_local_position_ok=%s"
           % (h.is_global_position_ok, h.is_home_position_ok, h.is_local_position_ok))

    def mode_is(want):
        def probe():
            m = tel.flight_mode()  # telemetry.py:3131, from the component-1 HEARTBEAT
            return m == want, m, "flight_mode=%s" % m.name
        return probe

    wait_until(step, "flight mode HOLD", mode_is(FlightMode.HOLD), st)
    ok(step, "flight mode HOLD (custom_mode 4)")

    def armed_is(want):
        def probe():
            a = tel.armed()  # telemetry.py:2605, HEARTBEAT base_mode SAFETY_ARMED
            return a == want, a, "armed=%s" % a
        return probe

    wait_until(step, "armed true", armed_is(True), st)
    ok(step, "armed true")

    # ------------------------------------------------------------------ params
    step = "params"
    param = Param(system)
    name = "NAV_GAIN"
    # mavsdk/plugins/param/param.py:359 get_param_float(name) -> float, raises ParamError
    old = call_ok(step, "get_param_float(%s)" % name, param.get_param_float, name, timeout=st)
    ok(step, "%s = %g" % (name, old))

    new = 1.5 if abs(old - 1.5) > 1e-3 else 2.0
    # param.py:375 set_param_float(name, value), raises ParamError unless the PARAM_VALUE
    # answer carries the value that was set.
    call_ok(step, "set_param_float(%s, %g)" % (name, new), param.set_param_float, name, new, timeout=st)
    back = call_ok(step, "get_param_float(%s)" % name, param.get_param_float, name, timeout=st)
    if abs(back - new) > 1e-5:
        fail(step, "%s read back %g after setting %g" % (name, back, new))
    ok(step, "set %s = %g, read back %g" % (name, new, back))

    bad = 1e-6
    n_texts = len(texts)
    # A refused set: the server answers PARAM_VALUE with the old value; MAVSDK retries and
    # then reports an error (ParamError, e.g. TIMEOUT) instead of SUCCESS.
    _r, err = call(step, "set_param_float(%s, %g)" % (name, bad), param.set_param_float, name, bad,
                   timeout=st)
    back = call_ok(step, "get_param_float(%s)" % name, param.get_param_float, name, timeout=st)
    if abs(back - new) > 1e-5:
        fail(step, "invalid %s=%g was not refused: read back %g (expected the old %g; set raised %s)"
             % (name, bad, back, new, err if err is not None else "nothing"))
    denied = [t for t in texts[n_texts:] if "%s denied" % name in t]
    ok(step, "invalid %s=%g refused: set -> %s, read back %g (the old %g); STATUSTEXT %s"
       % (name, bad, ("%s(%s)" % (type(err).__name__, err)) if err is not None else "no error",
          back, new, repr(denied[0]) if denied else "not seen"))

    call_ok(step, "set_param_float(%s, %g)" % (name, old), param.set_param_float, name, old, timeout=st)
    ok(step, "%s restored to %g" % (name, old))

    # ------------------------------------------------------------------ mission
    step = "mission"
    mission = MissionRaw(system)
    # MISSION_ITEM_INT as mavsdk_raw wants it: mavsdk/plugins/mission_raw/mission_raw.py:151
    # MissionItem(seq, frame, command, current, autocontinue, param1..4, x, y, z, mission_type)
    # with x/y = lat/lon in degE7.  Item 0 is home (ArduPilot convention).
    MAV_FRAME_GLOBAL_RELATIVE_ALT_INT = 6
    MAV_CMD_NAV_WAYPOINT = 16
    points = [args.home] + list(args.mission)
    items = []
    for seq, (px, py) in enumerate(points):
        lat, lon = frame.to_global(px, py)
        items.append(MissionItem(
            seq=seq, frame=MAV_FRAME_GLOBAL_RELATIVE_ALT_INT, command=MAV_CMD_NAV_WAYPOINT,
            current=1 if seq == 0 else 0, autocontinue=1,
            param1=0.0, param2=0.0, param3=0.0, param4=0.0,
            x=int(round(lat * 1e7)), y=int(round(lon * 1e7)), z=0.0, mission_type=0))
    total = len(items)

    progress = []  # (current, total), from MAVSDK's callback thread
    # mission_raw.py:925 subscribe_mission_progress(callback(MissionProgress, user_data))
    mission.subscribe_mission_progress(lambda pr, _ud: progress.append((pr.current, pr.total)))

    # mission_raw.py:478 upload_mission(list of MissionItem), raises MissionRawError
    call_ok(step, "upload_mission(%d items)" % total, mission.upload_mission, items, timeout=st)
    ok(step, "uploaded %d items (home + %d waypoints)" % (total, total - 1))

    # mission_raw.py:657 download_mission() -> list of MissionItem, raises MissionRawError
    down = call_ok(step, "download_mission()", mission.download_mission, timeout=st)
    if len(down) != total:
        fail(step, "downloaded %d items, uploaded %d" % (len(down), total))
    worst = 0.0
    for up, dn in zip(items, down):
        if dn.seq != up.seq or dn.command != up.command:
            fail(step, "item %d: downloaded seq %d command %d, uploaded seq %d command %d"
                 % (up.seq, dn.seq, dn.command, up.seq, up.command))
        dlat, dlon = abs(dn.x - up.x) * 1e-7, abs(dn.y - up.y) * 1e-7
        worst = max(worst, dlat, dlon)
        if dlat > 1e-6 or dlon > 1e-6:
            fail(step, "item %d: downloaded (%.7f, %.7f), uploaded (%.7f, %.7f)"
                 % (up.seq, dn.x * 1e-7, dn.y * 1e-7, up.x * 1e-7, up.y * 1e-7))
    ok(step, "downloaded %d items, positions match (max diff %.1e deg)" % (len(down), worst))

    # mission_raw.py:809 start_mission(): for ArduPilot MAVSDK sends DO_SET_MODE to AUTO
    # (FlightMode::Mission -> Rover AUTO 10), raises MissionRawError.
    call_ok(step, "start_mission()", mission.start_mission, timeout=st)
    ok(step, "start_mission() accepted")
    def auto_or_done():
        m_ = tel.flight_mode()
        done_ = any(c >= t > 0 for c, t in progress)
        return m_ == FlightMode.MISSION or done_, m_, "flight_mode=%s, progress %s" % (
            m_.name, progress[-1] if progress else "-")

    m_ = wait_until(step, "flight mode MISSION (AUTO)", auto_or_done, st)
    ok(step, "flight mode %s after start_mission()" % m_.name)

    def mission_done():
        seen_done = any(c >= t > 0 for c, t in progress)
        pr = mission.mission_progress()  # mission_raw.py:974
        finished = None
        try:
            finished = mission.is_mission_finished()  # mission_raw.py:1135
        except MissionRawError:
            pass
        last = progress[-1] if progress else (pr.current, pr.total)
        done = seen_done or (pr.total > 0 and pr.current >= pr.total) or bool(finished)
        return done, (last, finished), "progress %d/%d, is_mission_finished=%s" % (
            last[0], last[1], finished)

    (cur, tot), finished = wait_until(step, "mission progress current == total (%d)" % total,
                                      mission_done, args.mission_timeout, period=0.2)
    ok(step, "mission progress %d/%d, is_mission_finished=%s (progress reports: %d)"
       % (cur, tot, finished, len(progress)))
    last_wp = points[-1]
    x, y, d = wait_until(step, "leader within %.1f m of the last waypoint" % tol,
                         near(last_wp, "last waypoint (%.2f, %.2f)" % last_wp), st)
    ok(step, "leader arrived at (%.2f, %.2f), %.2f m from the last waypoint; flight mode %s"
       % (x, y, d, mode_name(tel)))

    # ------------------------------------------------------------------ goto
    step = "goto"
    action = Action(system)
    (x0, y0), p = leader_xy()
    glat, glon = frame.to_global(*args.goal)
    alt = p.absolute_altitude_m if finite(p.absolute_altitude_m) else 0.0
    # mavsdk/plugins/action/action.py:486 goto_location(lat, lon, absolute_altitude_m, yaw_deg):
    # for ArduPilot MAVSDK switches to GUIDED (FlightMode::Offboard) first, then sends
    # COMMAND_INT MAV_CMD_DO_REPOSITION in MAV_FRAME_GLOBAL_INT.  Raises ActionError.
    call_ok(step, "goto_location(%.7f, %.7f, %.1f, %s)" % (glat, glon, alt, args.goal_yaw),
            action.goto_location, glat, glon, alt, args.goal_yaw, timeout=st)
    ok(step, "goto_location to --goal (%.2f, %.2f) accepted, leader %.2f m away"
       % (args.goal[0], args.goal[1], math.hypot(x0 - args.goal[0], y0 - args.goal[1])))
    x, y, d = wait_until(step, "leader within %.1f m of --goal" % tol,
                         near(args.goal, "--goal (%.2f, %.2f)" % args.goal), args.goto_timeout)
    ok(step, "leader at (%.2f, %.2f), %.2f m from --goal; flight mode %s"
       % (x, y, d, mode_name(tel)))

    # ------------------------------------------------------------------ hold
    step = "hold"
    # action.py:673 hold(): DO_SET_MODE, FlightMode::Hold -> Rover HOLD 4.
    call_ok(step, "hold()", action.hold, timeout=st)
    wait_until(step, "flight mode HOLD", mode_is(FlightMode.HOLD), st)
    ok(step, "hold() accepted, flight mode HOLD")

    # ------------------------------------------------------------------ disarm
    step = "disarm"
    call_ok(step, "disarm()", action.disarm, timeout=st)  # action.py:211
    wait_until(step, "armed false", armed_is(False), st)
    ok(step, "disarm() accepted, armed false")

    def ground_speed():
        v = tel.velocity_ned()  # telemetry.py:2901, from GLOBAL_POSITION_INT vx/vy
        speed = math.hypot(v.north_m_s, v.east_m_s)
        return speed < 0.02, speed, "velocity_ned ground speed %.3f m/s" % speed

    speed = wait_until(step, "velocity_ned ground speed < 0.02 m/s", ground_speed, 5.0)
    ok(step, "stopped: velocity_ned ground speed %.3f m/s (< 0.02 within 5 s)" % speed)
    # Cross-check with position deltas over 1 s (lat/lon steps of 1e-7 deg are ~1 cm, so the
    # limit allows for that quantisation).
    (x1, y1), _p = leader_xy()
    t1 = time.monotonic()
    time.sleep(min(1.0, remaining()))
    (x2, y2), _p = leader_xy()
    dspeed = math.hypot(x2 - x1, y2 - y1) / max(1e-3, time.monotonic() - t1)
    if dspeed >= 0.05:
        fail(step, "still moving after disarm: %.3f m/s from position deltas over 1 s" % dspeed)
    ok(step, "stopped: %.3f m/s from position deltas over 1 s (< 0.05)" % dspeed)

    # ------------------------------------------------------------------ denied while disarmed
    step = "disarmed-denies"
    if not args.no_denied_check:
        disarmed_denies(step, args, tel, action, mission, leader_xy, glat, glon, alt,
                        ActionError, ActionResult, MissionRawError, MissionRawResult)

    # ------------------------------------------------------------------ arm
    step = "arm"
    call_ok(step, "arm()", action.arm, timeout=st)  # action.py:145
    wait_until(step, "armed true", armed_is(True), st)
    ok(step, "arm() accepted, armed true")

    # ------------------------------------------------------------------ one robot on its own
    step = "follower"
    # Each follower is its own MAVLink system; mavsdk 4.1 lists them in get_systems() and
    # every plugin works per System, so Telemetry(follower) reads that robot's own
    # GLOBAL_POSITION_INT.
    def find_follower():
        for s in drone.get_systems():
            if s.get_system_id() == follower_id:
                return True, s, "found"
        return False, None, "systems %s" % sorted(s.get_system_id() for s in drone.get_systems())

    fsys = wait_until(step, "system %d" % follower_id, find_follower, st)
    ftel = Telemetry(fsys)

    def follower_pos():
        p = ftel.position()
        if not finite(p.latitude_deg, p.longitude_deg):
            return False, None, "no position from system %d yet" % follower_id
        return True, frame.to_map(p.latitude_deg, p.longitude_deg), "ok"

    fx, fy = wait_until(step, "a position from system %d" % follower_id, follower_pos, st)
    (lx, ly), _p = leader_xy()
    d = math.hypot(fx - lx, fy - ly)
    if not 0.3 < d < 5.0:
        fail(step, "follower %d at (%.2f, %.2f) is %.2f m from the leader at (%.2f, %.2f); "
             "expected 0.3..5 m" % (follower_id, fx, fy, d, lx, ly))
    ok(step, "system %d (autopilot %s, flight mode %s) at (%.2f, %.2f), %.2f m from the leader "
       "at (%.2f, %.2f)" % (follower_id, fsys.has_autopilot(), mode_name(ftel),
                            fx, fy, d, lx, ly))

    ok("done", "all checks passed in %.1f s" % elapsed())
    sys.stdout.flush()
    sys.stderr.flush()
    os._exit(0)


if __name__ == "__main__":
    run_main(main)
