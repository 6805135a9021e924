"""`make test`: the whole suite, in three streams at once.

The wall-clock tests (marker `serial`: real-time runs, leases, SITL autopilots) mostly wait on
the clock; the rest mostly compute. Run one after the other they took ~8 + ~9 min on 2 cores.
Here the computing tests run on two pytest workers at a lower CPU priority (nice +10) while the
wall-clock tests run beside them at normal priority, so a real-time process that wakes gets its
core at once: they see a loaded machine, which their bounds are set for (they hold with one busy
process per core at *normal* priority, docs/REALTIME.md), and nobody waits for anyone.
The wall-clock tests are two streams: the SITL autopilots, then the lockstep fault test (it
computes on both cores for a minute, so it comes after the autopilots' flight, not beside it),
then the 130 s real-time MAVLink run (not beside the flight either: there, next to the flight's
six processes, one make test stalled all four of the run's own at once for 0.75 s); and every
other wall-clock test. Each stream is one pytest process, its tests one at a time.

The wall-clock streams' output goes to log files, printed once the computing tests are done.
Ctrl-C or SIGTERM sends each stream SIGINT: pytest unwinds, and its tests' finalizers stop the
processes they started (each in a session of its own). A stream still there after GRACE is killed;
what its running test had started may then outlive it.
Exit status: 0 only if every stream passes (with ARGS, a stream they leave empty counts as passing).
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from procs import ROOT, stop_groups  # tests/ is on the path: this file runs as `python tests/suite.py`

PYTEST = [sys.executable, "-m", "pytest", "-q"]
COMPUTE = PYTEST + ["-n", "2", "--dist", "loadfile", "-m", "not serial", "--durations=25"]
# one stream, in this order: the SITL flight, the fault test, the real-time MAVLink run (test_mavlink's one serial test)
IN_TURN = ["tests/test_sitl.py", "tests/test_faults.py", "tests/test_mavlink.py"]
CLOCK = {"autopilots, faults, MAVLink": PYTEST + ["-m", "serial", "--durations=10", *IN_TURN],
         "real time": PYTEST + ["-m", "serial", "--durations=10", *(f"--ignore={f}" for f in IN_TURN)]}
NICE = 10  # [-] niceness of the computing tests (CFS weight 110 against 1024 at 0)
NO_TESTS = 5  # pytest's exit status when nothing was selected
GRACE = 30.0  # [s] for a stream to unwind on SIGINT (its tests' finalizers stop their processes) before SIGKILL
POLL = 0.2  # [s] how often the streams are looked at


def main(argv: list[str]) -> int:
    extra = argv  # passed to every stream (e.g. -x, -k EXPR)
    t0 = time.monotonic()
    outs = {name: tempfile.NamedTemporaryFile(prefix="standoff-tests-", suffix=".log", delete=False) for name in CLOCK}
    clock = {name: subprocess.Popen(argv0 + extra, cwd=ROOT, stdout=outs[name], stderr=subprocess.STDOUT,
                                    stdin=subprocess.DEVNULL, start_new_session=True) for name, argv0 in CLOCK.items()}
    compute = subprocess.Popen(COMPUTE + extra, cwd=ROOT, stdin=subprocess.DEVNULL, start_new_session=True,
                               preexec_fn=lambda: os.nice(NICE))
    procs = [compute, *clock.values()]
    # The handler only notes the signal: stopping the streams waits on them, and a wait inside a handler that
    # interrupted another wait on the same process deadlocks on Popen's own lock.
    signals: list[int] = []
    for sig in (signal.SIGINT, signal.SIGTERM):
        signal.signal(sig, lambda signum, _frame: signals.append(signum))

    def finished(p: subprocess.Popen[bytes]) -> bool:
        while p.poll() is None and not signals:
            time.sleep(POLL)
        return not signals

    rcs: dict[str, int] = {}
    try:
        if finished(compute):
            rcs["computing"] = compute.returncode
            print(f"\n== computing tests: exit {rcs['computing']} after {time.monotonic() - t0:.1f} s ==", flush=True)
        for name, p in clock.items():
            if not finished(p):
                break
            rcs[name] = p.returncode
            outs[name].close()
            print(f"\n== wall-clock tests, {name}: exit {rcs[name]} after {time.monotonic() - t0:.1f} s ==", flush=True)
            log = Path(outs[name].name)
            sys.stdout.write(log.read_text(errors="replace"))
            log.unlink()
    finally:
        stop_groups(procs, GRACE)  # SIGINT first, not SIGTERM: a terminated pytest skips the finalizers that stop its children
    if signals:
        logs = ", ".join(o.name for o in outs.values() if os.path.exists(o.name))
        print(f"== stopped by signal {signals[0]} after {time.monotonic() - t0:.1f} s; wall-clock logs: {logs or 'none'} ==",
              flush=True)
        return 128 + signals[0]
    print(f"== whole suite: {time.monotonic() - t0:.1f} s; "
          + ", ".join(f"{k} exit {v}" + (" (nothing selected)" if v == NO_TESTS else "") for k, v in rcs.items())
          + " ==", flush=True)
    if extra:  # a selection (-k, -m, a path) may leave a stream nothing to run: pytest's 5, not a failure
        rcs = {k: 0 if v == NO_TESTS else v for k, v in rcs.items()}
    return 0 if all(v == 0 for v in rcs.values()) else next(v for v in rcs.values() if v != 0)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
