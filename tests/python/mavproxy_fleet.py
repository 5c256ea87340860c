#!/usr/bin/env python3
"""MAVProxy 1.8.75 test driver for the formationd goal server.

Usage:

    .venv/bin/python tests/python/mavproxy_fleet.py --url udpout:127.0.0.1:14550 \
        --wpl /tmp/mission.waypoints --timeout 150

MAVProxy runs as a subprocess in its *interactive* mode with stdin and stdout on
pipes: in --daemon / --non-interactive mode mavproxy.py never reads stdin (its main
thread only sleeps, mavproxy.py:1649-1652), while the interactive input_loop()
(mavproxy.py:1244) reads one command per line with input() and stops MAVProxy on
EOF.  So every command is written to MAVProxy's stdin and its stdout is read by a
thread, waiting for the expected line with a timeout.  MAVProxy picks its vehicle by
itself (the first autopilot HEARTBEAT, "online system N"); no target_system /
target_component is set.

Other MAVProxy settings used: --no-state (no logs or mav.parm written), HOME and cwd
set to a fresh temporary directory (no ~/.mavinit.scr from the user), and
--cmd "set param_ftp 0": MAVProxy would otherwise first try to fetch the parameters
over MAVFTP (param_ftp defaults to True, mavproxy.py:297), which the server does not
offer, and fall back to PARAM_REQUEST_LIST only after the FTP request timed out
(about 10 retries).  "--param-ftp" keeps MAVProxy's default.

Every check prints one line "ok <step>: ..." to stdout.  The first failed check
prints MAVProxy's last output lines to stderr (prefixed "mavproxy| ") followed by one
line "error: <step>: ..." and exits with 1 (2 when --timeout runs out).
"""

import argparse
import os
import re
import shutil
import signal
import subprocess
import sys
import tempfile
import threading
import time

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
from checks import (OUT_LOCK, add_cleanup, add_fail_report, add_timing_args, budget,  # noqa: E402
                    elapsed, fail, ok, run_main, start_watchdog)

_STATE = {"mp": None, "workdir": None}

# MAVProxy writes its prompt ("MAV> ", "HOLD> ", ...) without a newline in front of
# the next output; strip any number of them from the start of a line.
PROMPT_RE = re.compile(r"^((?:[^\s>]+> )+)")
# print() writes its text and the newline separately, so a prompt written by MAVProxy's
# input thread in between ends up at the end of the line instead.
TRAIL_PROMPT_RE = re.compile(r"((?:(?:[A-Z][A-Z0-9_]*|Mode\(\w+\))> )+)$")
NUM = r"(-?(?:\d+(?:\.\d*)?|\.\d+)(?:[eE][-+]?\d+)?|nan|inf|-inf)"


def _mavproxy_tail():
    """On failure: MAVProxy's last 30 output lines, printed before the error line."""
    mp = _STATE["mp"]
    return ["mavproxy| %s" % line for line in mp.tail(30)] if mp is not None else []


def _stop_mavproxy():
    """On failure, after the error line: kill MAVProxy and remove its work directory."""
    mp = _STATE["mp"]
    if mp is not None:
        mp.kill()
    if _STATE["workdir"]:
        shutil.rmtree(_STATE["workdir"], ignore_errors=True)


add_fail_report(_mavproxy_tail)
add_cleanup(_stop_mavproxy)


class MavProxy:
    """mavproxy.py as a subprocess: commands on stdin, output lines collected by a thread."""

    def __init__(self, argv, env, cwd, echo):
        self.echo = echo
        self.lines = []   # output lines with leading prompts removed
        self.modes = []   # (line index, mode) from prompts "HOLD> " and "Mode HOLD" lines
        self.cond = threading.Condition()
        self.eof = False
        # Own session, so that kill() can end MAVProxy and anything it started, by its id.
        self.proc = subprocess.Popen(
            argv, stdin=subprocess.PIPE, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
            cwd=cwd, env=env, text=True, bufsize=1, errors="replace", start_new_session=True)
        self.reader = threading.Thread(target=self._read, name="mavproxy-stdout", daemon=True)
        self.reader.start()

    def _read(self):
        for raw in self.proc.stdout:
            raw = raw.rstrip("\r\n")
            m = PROMPT_RE.match(raw)
            prompts = m.group(1).split("> ")[:-1] if m else []
            line = raw[m.end():] if m else raw
            trailing = []
            t = TRAIL_PROMPT_RE.search(line)
            if t and t.start() > 0:
                trailing = t.group(1).split("> ")[:-1]
                line = line[:t.start()]
            mm = re.match(r"^Mode (\S+)\s*$", line)
            seen = prompts + ([mm.group(1)] if mm else []) + trailing
            with self.cond:
                idx = len(self.lines)
                for p in seen:
                    if p != "MAV":  # MAVProxy's prompt before any mode is known
                        self.modes.append((idx, p))
                self.lines.append(line)
                self.cond.notify_all()
            if self.echo:
                with OUT_LOCK:
                    sys.stderr.write("mavproxy> %s\n" % raw)
                    sys.stderr.flush()
        with self.cond:
            self.eof = True
            self.cond.notify_all()

    def send(self, step, command):
        if self.proc.poll() is not None:
            fail(step, "MAVProxy exited (rc %s) before %r" % (self.proc.returncode, command))
        try:
            self.proc.stdin.write(command + "\n")
            self.proc.stdin.flush()
        except (BrokenPipeError, OSError) as e:
            fail(step, "could not send %r to MAVProxy: %s" % (command, e))

    def mark(self):
        with self.cond:
            return len(self.lines)

    def tail(self, n):
        # Not blocking for long: fail() may run in the watchdog while another thread
        # holds the lock.
        got = self.cond.acquire(timeout=1.0)
        try:
            return list(self.lines[-n:])
        finally:
            if got:
                self.cond.release()

    def wait_for(self, step, what, patterns, start, timeout, bad=None):
        """Wait for a line (index >= start) matching one of the patterns.

        Returns (index, pattern number, match).  A line matching one of the `bad`
        patterns is a failed check at once.
        """
        pats = [re.compile(p) for p in ([patterns] if isinstance(patterns, str) else patterns)]
        bads = [re.compile(p) for p in (bad or [])]
        limit = budget(timeout)
        t_end = time.monotonic() + limit
        i = start
        with self.cond:
            while True:
                while i < len(self.lines):
                    line = self.lines[i]
                    for b in bads:
                        if b.search(line):
                            fail(step, "%s: MAVProxy printed %r" % (what, line))
                    for k, p in enumerate(pats):
                        m = p.search(line)
                        if m:
                            return i, k, m
                    i += 1
                left = t_end - time.monotonic()
                if self.eof:
                    fail(step, "%s: MAVProxy exited (rc %s)" % (what, self.proc.poll()))
                if left <= 0:
                    fail(step, "%s: not seen within %.1f s" % (what, limit))
                self.cond.wait(min(left, 0.5))

    def mode_after(self, start):
        with self.cond:
            return [m for i, m in self.modes if i >= start]

    def current_mode(self):
        with self.cond:
            return self.modes[-1][1] if self.modes else None

    def close_stdin(self):
        try:
            self.proc.stdin.close()
        except OSError:
            pass

    def kill(self):
        self.close_stdin()
        if self.proc.poll() is None:
            for sig in (signal.SIGTERM, signal.SIGKILL):
                try:
                    os.killpg(self.proc.pid, sig)
                except ProcessLookupError:
                    return
                try:
                    self.proc.wait(2.0)
                    return
                except subprocess.TimeoutExpired:
                    continue


# ------------------------------------------------------------------------------ WPL file


def read_wpl(path):
    """QGC WPL 110: header line, then 12 fields per item:
    seq current frame command p1 p2 p3 p4 lat lon alt autocontinue
    (the same fields pymavlink/mavwp.py:123 _read_waypoints_v110 reads)."""
    items = []
    with open(path) as f:
        header = f.readline().strip()
        if not header.startswith("QGC WPL 110"):
            raise ValueError("%s: first line is %r, expected 'QGC WPL 110'" % (path, header))
        for n, line in enumerate(f, start=2):
            line = line.strip()
            if not line or line.startswith("#"):
                continue
            a = line.split()
            if len(a) != 12:
                raise ValueError("%s:%d: %d fields, expected 12" % (path, n, len(a)))
            items.append(dict(seq=int(a[0]), frame=int(a[2]), command=int(a[3]),
                              lat=float(a[8]), lon=float(a[9]), alt=float(a[10])))
    if not items:
        raise ValueError("%s: no mission items" % path)
    return items


# The same position frame with or without the _INT suffix.
FRAME_CLASS = {0: 0, 5: 0, 3: 3, 6: 3, 10: 10, 11: 10}


def same_frame(a, b):
    return FRAME_CLASS.get(a, a) == FRAME_CLASS.get(b, b)


# ------------------------------------------------------------------------------ main


def parse_args():
    default_mp = os.path.join(os.path.dirname(os.path.abspath(sys.executable)), "mavproxy.py")
    p = argparse.ArgumentParser(
        description="Drive MAVProxy 1.8.75 non-interactively against a formationd fleet: "
        "vehicle detection, param fetch/show/set (and a refused set), wp load/list, "
        "mode HOLD, arm throttle, mode AUTO until the mission completes, clean exit.",
        epilog="Example: %(prog)s --url udpout:127.0.0.1:14550 --wpl /tmp/mission.waypoints")
    p.add_argument("--url", required=True,
                   help="MAVProxy --master in pymavlink form; the server listens, so "
                   "udpout:HOST:PORT (MAVProxy sends first)")
    p.add_argument("--wpl", required=True, help="QGC WPL 110 mission file (item 0 = home)")
    add_timing_args(p)
    p.add_argument("--mission-timeout", type=float, default=100.0,
                   help="timeout for the mission to complete (default 100, cut to what is left)")
    p.add_argument("--sysid", type=int, default=1,
                   help="the leader's system id MAVProxy must pick by itself (default 1)")
    p.add_argument("--robots", type=int, default=4,
                   help="robots whose own 'Detected vehicle K:1' must appear (default 4; 0 = "
                   "do not check)")
    p.add_argument("--mavproxy", default=default_mp,
                   help="mavproxy.py to run with this interpreter (default %(default)s)")
    p.add_argument("--param-ftp", action="store_true",
                   help="leave MAVProxy's param_ftp on (slow fallback, see the module doc)")
    p.add_argument("--echo", action="store_true", help="copy all MAVProxy output to stderr")
    return p.parse_args()


def main():
    args = parse_args()
    start_watchdog(args.timeout)
    st = args.step_timeout
    leader = args.sysid

    step = "wpl"
    try:
        wpl = read_wpl(args.wpl)
    except (OSError, ValueError) as e:
        fail(step, str(e))
    n_items = len(wpl)
    last_seq = wpl[-1]["seq"]
    ok(step, "%s: %d items (home + %d waypoints), last seq %d"
       % (args.wpl, n_items, n_items - 1, last_seq))

    # ------------------------------------------------------------------ start
    step = "start"
    if not os.path.exists(args.mavproxy):
        fail(step, "no mavproxy.py at %s (use --mavproxy)" % args.mavproxy)
    workdir = tempfile.mkdtemp(prefix="mavproxy_fleet_")
    _STATE["workdir"] = workdir
    env = dict(os.environ, HOME=workdir, PYTHONUNBUFFERED="1")
    argv = [sys.executable, "-u", args.mavproxy, "--master", args.url, "--no-state"]
    if not args.param_ftp:
        argv += ["--cmd", "set param_ftp 0"]
    mp = MavProxy(argv, env, workdir, args.echo)
    _STATE["mp"] = mp
    ok(step, "pid %d: %s" % (mp.proc.pid, " ".join(argv[1:])))

    # ------------------------------------------------------------------ vehicle
    step = "vehicle"
    # mavproxy_link.py:1021 prints "Detected vehicle SYS:COMP on link N" for every new
    # HEARTBEAT source; mavproxy_link.py:782 says "online system N" when MAVProxy takes the
    # first autopilot HEARTBEAT as its vehicle.
    mp.wait_for(step, "'Detected vehicle %d:1'" % leader,
                r"^Detected vehicle %d:1 on link" % leader, 0, st)
    _i, _k, m = mp.wait_for(step, "'online system N'", r"^online system (\d+)", 0, st)
    chosen = int(m.group(1))
    if chosen != leader:
        fail(step, "MAVProxy picked system %d as its vehicle (the first autopilot HEARTBEAT it "
             "heard), expected the leader %d" % (chosen, leader))
    # The mode is announced ("Mode HOLD", mavproxy_link.py:812) and becomes the prompt.
    limit = budget(st)
    end = time.monotonic() + limit
    while mp.current_mode() is None and time.monotonic() < end:
        time.sleep(0.1)
    if mp.current_mode() is None:
        fail(step, "no flight mode shown by MAVProxy within %.0f s" % limit)
    if args.robots > 0:
        for k in range(leader, leader + args.robots):
            mp.wait_for(step, "'Detected vehicle %d:1' (robot %d is its own system)" % (k, k),
                        r"^Detected vehicle %d:1 on link" % k, 0, st)
    detected = sorted(set(re.findall(r"^Detected vehicle (\d+:\d+)", "\n".join(mp.tail(10 ** 6)),
                                     re.M)))
    ok(step, "online system %d, mode %s, detected %s" % (chosen, mp.current_mode(), " ".join(detected)))

    # ------------------------------------------------------------------ param fetch / show
    step = "param-fetch"
    start = mp.mark()
    mp.send(step, "param fetch")
    # mavproxy_param.py:271 "Received %u parameters"
    _i, _k, m = mp.wait_for(step, "'Received N parameters'", r"^Received (\d+) parameters", start, 30.0)
    ok(step, "param fetch: received %s parameters" % m.group(1))

    def show(step_, name):
        s = mp.mark()
        mp.send(step_, "param show %s" % name)
        # mavproxy_param.py:836 "%-16.16s %s" % (name, value)
        _i, _k, mm = mp.wait_for(step_, "'param show %s' output" % name,
                                 r"^%s\s+%s(?:\s+#.*)?\s*$" % (name, NUM), s, st,
                                 bad=[r"Unable to find parameter"])
        return float(mm.group(1))

    def fetch_one(step_, name):
        s = mp.mark()
        mp.send(step_, "param fetch %s" % name)
        # mavproxy_param.py:267 "%s = %.7f" when the requested PARAM_VALUE arrives
        _i, _k, mm = mp.wait_for(step_, "'%s = value' after 'param fetch %s'" % (name, name),
                                 r"^%s = %s" % (name, NUM), s, st)
        return float(mm.group(1))

    v0 = show(step, "NAV_GAIN")
    ok(step, "param show NAV_GAIN -> %g" % v0)

    # ------------------------------------------------------------------ param set
    step = "param-set"
    mp.send(step, "param set NAV_GAIN 1.5")
    # MAVProxy prints nothing on success; the cache behind "param show" takes the value
    # of the PARAM_VALUE answer (mavproxy_param.py:263), so poll it.
    end = time.monotonic() + budget(st)
    while True:
        v = show(step, "NAV_GAIN")
        if abs(v - 1.5) < 1e-5:
            break
        if time.monotonic() > end:
            fail(step, "param show NAV_GAIN still %g after 'param set NAV_GAIN 1.5'" % v)
        time.sleep(0.5)
    fresh = fetch_one(step, "NAV_GAIN")
    if abs(fresh - 1.5) > 1e-5:
        fail(step, "param fetch NAV_GAIN read %g from the vehicle, expected 1.5" % fresh)
    ok(step, "param set NAV_GAIN 1.5 -> param show %g, param fetch %g" % (v, fresh))

    # ------------------------------------------------------------------ refused set
    step = "param-refused"
    start = mp.mark()
    mp.send(step, "param set NAV_GAIN 100")
    # STATUSTEXT is shown as "AP: <text>" (mavproxy_link.py:647), only from MAVProxy's own
    # vehicle (system:component it picked, here 1:1).
    _i, _k, m = mp.wait_for(step, "STATUSTEXT 'NAV_GAIN denied' (shown as 'AP: ...'; MAVProxy "
                            "shows STATUSTEXT only from its vehicle %d:1)" % leader,
                            r"^AP: (.*NAV_GAIN denied.*)$", start, 10.0)
    denied = m.group(1)
    # After its 3 attempts MAVProxy reports the last value the vehicle answered
    # (mavproxy_param.py:161 print_expired_message).
    _i, _k, m = mp.wait_for(step, "'Failed to set NAV_GAIN to 100 (...)'",
                            r"^Failed to set NAV_GAIN to 100 \((.*)\)", start, 15.0)
    reason = m.group(1)
    mv = re.match(r"invalid returned value %s" % NUM, reason)
    if not mv:
        fail(step, "refused set not answered with a PARAM_VALUE: MAVProxy says (%s)" % reason)
    if abs(float(mv.group(1)) - 1.5) > 1e-5:
        fail(step, "the PARAM_VALUE answer to the refused set carried %s, expected the old 1.5"
             % mv.group(1))
    v = show(step, "NAV_GAIN")
    fresh = fetch_one(step, "NAV_GAIN")
    if abs(v - 1.5) > 1e-5 or abs(fresh - 1.5) > 1e-5:
        fail(step, "after the refused set: param show %g, param fetch %g, expected 1.5" % (v, fresh))
    ok(step, "param set NAV_GAIN 100 refused: 'AP: %s', MAVProxy: (%s); param show %g, fetch %g"
       % (denied, reason, v, fresh))

    # ------------------------------------------------------------------ wp load
    step = "wp-load"
    start = mp.mark()
    mp.send(step, 'wp load "%s"' % args.wpl)
    bad = [r"^Unable to load", r"^Request for bad", r"^wp: no vehicle connected",
           r"module not available"]
    # mission_item_protocol.py:483 "Loaded %u waypoints from FILE" (file read),
    # :451 "Loaded %u waypoints in %.2fs" and :456 "Sent all %u waypoints" (upload done),
    # mavproxy_link.py:991 "Got MISSION_ACK: TYPE_MISSION: ACCEPTED".
    _i, _k, m = mp.wait_for(step, "'Loaded N waypoints from'", r"^Loaded (\d+) waypoints from ",
                            start, st, bad)
    if int(m.group(1)) != n_items:
        fail(step, "MAVProxy read %s items from %s, the file has %d" % (m.group(1), args.wpl, n_items))
    _i, _k, m = mp.wait_for(step, "'Sent all N waypoints'", r"^Sent all (\d+) waypoints", start, st, bad)
    if int(m.group(1)) != n_items:
        fail(step, "MAVProxy sent %s items, expected %d" % (m.group(1), n_items))
    _i, _k, m = mp.wait_for(step, "MISSION_ACK after the upload", r"^Got MISSION_ACK: (\S+): (\S+)",
                            start, st)
    if "MISSION" not in m.group(1) or m.group(2) != "ACCEPTED":
        fail(step, "MISSION_ACK %s: %s, expected TYPE_MISSION: ACCEPTED" % (m.group(1), m.group(2)))
    ok(step, "wp load: sent all %d waypoints, MISSION_ACK %s: %s" % (n_items, m.group(1), m.group(2)))

    # ------------------------------------------------------------------ wp list
    step = "wp-list"
    start = mp.mark()
    mp.send(step, "wp list")
    # mission_item_protocol.py:259 "Requesting %u waypoints t=... now=...", then
    # :1079 one line per item "%u %u %.10f %.10f %f p1=..." (command frame lat lon alt).
    i0, _k, m = mp.wait_for(step, "'Requesting N waypoints'", r"^Requesting (\d+) waypoints", start, st)
    if int(m.group(1)) != n_items:
        fail(step, "the vehicle holds %s items, %d were uploaded" % (m.group(1), n_items))
    item_re = r"^(\d+) (\d+) %s %s %s p1=" % (NUM, NUM, NUM)
    got = []
    at = i0 + 1
    while len(got) < n_items:
        i, _k, m = mp.wait_for(step, "item line %d of 'wp list'" % len(got), item_re, at, st)
        got.append((int(m.group(1)), int(m.group(2)), float(m.group(3)), float(m.group(4))))
        at = i + 1
    worst = 0.0
    for seq, (w, (cmd, frame, lat, lon)) in enumerate(zip(wpl, got)):
        if cmd != w["command"] or not same_frame(frame, w["frame"]):
            fail(step, "item %d: listed command %d frame %d, file has command %d frame %d"
                 % (seq, cmd, frame, w["command"], w["frame"]))
        d = max(abs(lat - w["lat"]), abs(lon - w["lon"]))
        worst = max(worst, d)
        if d > 1e-6:
            fail(step, "item %d: listed (%.7f, %.7f), file has (%.7f, %.7f)"
                 % (seq, lat, lon, w["lat"], w["lon"]))
    ok(step, "wp list: %d items read back, commands/frames match, max position diff %.1e deg"
       % (len(got), worst))

    def mode_cmd(step_, mode):
        s = mp.mark()
        mp.send(step_, "mode %s" % mode)
        # mavproxy_mode.py:41 set_mode -> COMMAND_LONG DO_SET_MODE; the answer is shown as
        # "Got COMMAND_ACK: DO_SET_MODE: <RESULT>" (mavproxy_link.py:967).
        _i, _k, mm = mp.wait_for(step_, "COMMAND_ACK for 'mode %s'" % mode,
                                 r"^Got COMMAND_ACK: DO_SET_MODE: (\S+)", s, st,
                                 bad=[r"^Unknown mode", r"^No mode mapping"])
        if mm.group(1) != "ACCEPTED":
            fail(step_, "'mode %s' answered %s" % (mode, mm.group(1)))
        return s

    # ------------------------------------------------------------------ mode HOLD
    step = "mode-hold"
    before = mp.current_mode()
    s = mode_cmd(step, "HOLD")
    end = time.monotonic() + budget(5.0)
    while mp.current_mode() != "HOLD" and time.monotonic() < end:
        time.sleep(0.1)
    if mp.current_mode() != "HOLD":
        fail(step, "mode is %s after 'mode HOLD' (accepted)" % mp.current_mode())
    ok(step, "mode HOLD accepted; MAVProxy shows mode %s (was %s)" % (mp.current_mode(), before))

    # ------------------------------------------------------------------ arm throttle
    step = "arm"
    start = mp.mark()
    mp.send(step, "arm throttle")
    # mavproxy_arm.py:170 COMMAND_LONG COMPONENT_ARM_DISARM(1)
    _i, _k, m = mp.wait_for(step, "COMMAND_ACK for 'arm throttle'",
                            r"^Got COMMAND_ACK: COMPONENT_ARM_DISARM: (\S+)", start, st)
    ok(step, "arm throttle answered %s" % m.group(1))

    # ------------------------------------------------------------------ mode AUTO / mission
    step = "mission"
    start = mp.mark()
    mp.send(step, "watch MISSION_ITEM_REACHED")
    # mavproxy.py:573 cmd_watch: received messages of that type are printed as
    # "< MISSION_ITEM_REACHED {seq : N}" (mavproxy_link.py:557)
    mp.wait_for(step, "'Watching' after 'watch MISSION_ITEM_REACHED'", r"^Watching ", start, st)
    s = mode_cmd(step, "AUTO")
    ok(step, "mode AUTO accepted")
    patterns = [
        r"(?i)^AP: .*mission complete",
        r"^< MISSION_ITEM_REACHED \{seq : (\d+)",
        r"(?i)^AP: .*reached (?:waypoint|wp) #?(\d+)",
    ]
    at = s
    reached = []
    while True:
        i, k, m = mp.wait_for(step, "mission completion ('AP: ...Mission Complete', or "
                              "MISSION_ITEM_REACHED / 'Reached waypoint' for seq %d; reached so "
                              "far %s)" % (last_seq, reached), patterns, at, args.mission_timeout)
        at = i + 1
        if k == 0:
            how = "STATUSTEXT %r" % mp.lines[i]
            break
        seq = int(m.group(1))
        if seq not in reached:
            reached.append(seq)
        if seq == last_seq:
            how = "%r" % mp.lines[i]
            break
    progress = re.findall(r"^waypoint (\d+)$", "\n".join(mp.lines[s:]), re.M)
    ok(step, "mission complete: %s; reached %s; MISSION_CURRENT shown: %s; modes since 'mode AUTO': %s"
       % (how, reached or "-", " ".join(progress) or "-",
          " ".join(dict.fromkeys(mp.mode_after(s))) or "-"))

    # ------------------------------------------------------------------ exit
    step = "exit"
    # EOF on stdin ends input_loop (mavproxy.py:1250), which stops MAVProxy; it then unloads
    # its modules and exits (with status 1, mavproxy.py:1684, whatever happened).
    start = mp.mark()
    mp.close_stdin()
    limit = budget(15.0)
    try:
        rc = mp.proc.wait(limit)
    except subprocess.TimeoutExpired:
        fail(step, "MAVProxy still running %.0f s after EOF on stdin" % limit)
    mp.reader.join(2.0)
    unloaded = sum(1 for line in mp.lines[start:] if line.startswith("Unloading module"))
    ok(step, "MAVProxy exited after EOF on stdin (rc %d, %d modules unloaded)" % (rc, unloaded))
    _STATE["mp"] = None
    shutil.rmtree(workdir, ignore_errors=True)
    ok("done", "all checks passed in %.1f s" % elapsed())
    sys.stdout.flush()
    os._exit(0)


if __name__ == "__main__":
    run_main(main)
