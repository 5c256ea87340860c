"""What the Python test drivers of tests/python/ share: reporting, timing, failure, map frame.

mavsdk_fleet.py and mavproxy_fleet.py import this module after putting their own folder
first on sys.path, so they run as `.venv/bin/python tests/python/<script> ...` from any
working directory.

Every check prints one line "[  t.ts] ok <step>: ..." to stdout (ok()); notes print
"[  t.ts] .. <step>: ..." (info()).  The first failed check prints one line
"error: <step>: ..." to stderr (fail()) and the process leaves at once with EXIT_FAIL, or
EXIT_TIMEOUT when the overall --timeout runs out (start_watchdog()).  A script may add
lines printed before that error line (add_fail_report()) and work done after it
(add_cleanup()).
"""

import math
import os
import sys
import threading
import time

R_EARTH = 6378137.0

# Exit codes.
EXIT_FAIL = 1
EXIT_TIMEOUT = 2

_T0 = time.monotonic()
_DEADLINE = [None]  # monotonic deadline of the whole run, set by start_watchdog()
OUT_LOCK = threading.Lock()  # held while writing one line (or a failure report)
_FAIL_LOCK = threading.Lock()  # taken by the first failure and never given back
_FAIL_REPORTS = []  # callables -> lines written to stderr before the error line
_CLEANUPS = []  # callables run after the error line, before os._exit


# --------------------------------------------------------------------------- output


def elapsed():
    """Seconds since this module was imported (the start of the run)."""
    return time.monotonic() - _T0


def _stamp():
    """The "[  t.ts]" prefix of every report line: seconds since the start of the run."""
    return "[%6.1fs]" % elapsed()


def ok(step, text):
    """Report one passed check: "<stamp> ok <step>: <text>" on stdout."""
    with OUT_LOCK:
        sys.stdout.write("%s ok %s: %s\n" % (_stamp(), step, text))
        sys.stdout.flush()


def info(step, text):
    """Report a note that is not a check: "<stamp> .. <step>: <text>" on stdout."""
    with OUT_LOCK:
        sys.stdout.write("%s .. %s: %s\n" % (_stamp(), step, text))
        sys.stdout.flush()


def fail(step, text, code=EXIT_FAIL):
    """Report a failed check and leave; never returns.

    A plain failure less than 1.5 s before the overall deadline is reported as the
    overall --timeout running out (EXIT_TIMEOUT): the step's own timeout was cut short.
    """
    deadline = _DEADLINE[0]
    if code == EXIT_FAIL and deadline is not None and deadline - time.monotonic() < 1.5:
        # The step's own timeout was cut short by the overall --timeout.
        text += " (the overall --timeout is used up)"
        code = EXIT_TIMEOUT
    _fail(step, text, code)


def _fail(step, text, code):
    """Report the first failed check and leave at once.

    Writes the lines of the registered fail reports and then "error: <step>: <text>" to
    stderr, runs the registered cleanups and ends with os._exit(code).  os._exit and not
    sys.exit: the client library's threads (and a helper thread stuck in a C call) must
    not keep the process alive, and their teardown at exit could block.  A report or
    cleanup that raises is skipped, so the process always leaves.
    """
    _FAIL_LOCK.acquire()  # a second failure (e.g. the watchdog) waits here until _exit
    with OUT_LOCK:
        sys.stdout.flush()
        for report in _FAIL_REPORTS:
            try:
                lines = list(report())
            except Exception:  # noqa: BLE001 - the error line must still come
                lines = []
            for line in lines:
                sys.stderr.write("%s\n" % line)
        sys.stderr.write("error: %s: %s\n" % (step, text))
        sys.stderr.flush()
    for cleanup in _CLEANUPS:
        try:
            cleanup()
        except Exception:  # noqa: BLE001 - os._exit must still come
            pass
    os._exit(code)


def add_fail_report(report):
    """Register report() -> lines, written to stderr (one per line) just before the error line.

    Called by the first failure while it holds OUT_LOCK, so report() must not take
    OUT_LOCK or block for long.
    """
    _FAIL_REPORTS.append(report)


def add_cleanup(cleanup):
    """Register cleanup(), run by the first failure after its error line, before os._exit.

    Cleanups run in the order they were registered.
    """
    _CLEANUPS.append(cleanup)


def run_main(main):
    """Run main(); any exception but SystemExit ends as one "error: internal: ..." line."""
    try:
        main()
    except SystemExit:
        raise
    except BaseException as e:  # noqa: BLE001 - a bug here must still end in one error line
        import traceback
        traceback.print_exc()
        fail("internal", "%s: %s" % (type(e).__name__, e))


# --------------------------------------------------------------------------- timing


def _watchdog(total_s):
    """Fail with EXIT_TIMEOUT once total_s seconds have passed (runs in its own thread)."""
    time.sleep(total_s)
    fail("timeout", "the whole run did not finish within --timeout %.0f s" % total_s, EXIT_TIMEOUT)


def start_watchdog(total_s):
    """Set the overall deadline to total_s seconds after the start and start the watchdog."""
    _DEADLINE[0] = _T0 + total_s
    threading.Thread(target=_watchdog, args=(total_s,), name="watchdog", daemon=True).start()


def remaining():
    """Seconds left until the overall deadline (0 when it has passed)."""
    return max(0.0, _DEADLINE[0] - time.monotonic())


def budget(step_timeout):
    """A step's timeout, cut to what is left of the overall --timeout (minus a margin)."""
    return max(0.5, min(step_timeout, remaining() - 1.0))


def add_timing_args(parser):
    """Add the --timeout and --step-timeout options that every driver takes."""
    parser.add_argument("--timeout", type=float, default=150.0,
                        help="the whole run must end within this many seconds (default 150)")
    parser.add_argument("--step-timeout", type=float, default=20.0,
                        help="timeout of each ordinary step in seconds (default 20)")


# --------------------------------------------------------------------------- geometry


class Frame:
    """Map frame: x east, y north (metres), flat earth around the origin."""

    def __init__(self, lat0, lon0):
        """The frame around the origin (lat0, lon0) in degrees."""
        self.lat0 = lat0
        self.lon0 = lon0
        self.coslat = math.cos(math.radians(lat0))

    def to_global(self, x, y):
        """Map metres (x east, y north) -> (lat, lon) in degrees."""
        lat = self.lat0 + math.degrees(y / R_EARTH)
        lon = self.lon0 + math.degrees(x / (R_EARTH * self.coslat))
        return lat, lon

    def to_map(self, lat, lon):
        """(lat, lon) in degrees -> map metres (x east, y north)."""
        y = math.radians(lat - self.lat0) * R_EARTH
        x = math.radians(lon - self.lon0) * R_EARTH * self.coslat
        return x, y
