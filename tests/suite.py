"""`make test`: the whole suite, its two halves at once.

The wall-clock tests (marker `serial`: real-time runs, leases, SITL autopilots) mostly wait on
the clock; the rest mostly compute. Run one after the other they took ~8 + ~9 min on 2 cores.
Here the computing half runs on two pytest workers at a lower CPU priority (nice +10) while the
clock half runs beside it at normal priority, so a real-time process that wakes gets its core
at once: the clock half sees a loaded machine, which its bounds are set for (they hold with one
busy process per core at *normal* priority, docs/REALTIME.md), and neither waits for the other.

The clock half's output goes to a log file, printed once the computing half is done. Ctrl-C or
SIGTERM stops both halves and every process they started (each half in its own session).
Exit status: 0 only if both halves pass.
"""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PYTEST = [sys.executable, "-m", "pytest", "-q"]
COMPUTE = PYTEST + ["-n", "2", "--dist", "loadfile", "-m", "not serial", "--durations=25"]
CLOCK = PYTEST + ["-m", "serial", "--durations=10"]
NICE = 10  # [-] niceness of the computing half (CFS weight 110 against 1024 at 0)


def _stop(procs: list[subprocess.Popen[bytes]]) -> None:
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, signal.SIGTERM)
            except ProcessLookupError:
                pass
    deadline = time.monotonic() + 20.0
    for p in procs:
        try:
            p.wait(max(0.1, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            p.wait()


def main(argv: list[str]) -> int:
    extra = argv  # passed to both halves (e.g. -x, -k EXPR)
    with tempfile.NamedTemporaryFile(prefix="standoff-clock-tests-", suffix=".log", delete=False) as log:
        log_path = Path(log.name)
    t0 = time.monotonic()
    with open(log_path, "wb") as out:
        clock = subprocess.Popen(CLOCK + extra, cwd=ROOT, stdout=out, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, start_new_session=True)
        compute = subprocess.Popen(COMPUTE + extra, cwd=ROOT, stdin=subprocess.DEVNULL, start_new_session=True,
                                   preexec_fn=lambda: os.nice(NICE))
        procs = [compute, clock]

        def on_signal(signum: int, _frame: object) -> None:
            _stop(procs)
            sys.exit(128 + signum)

        signal.signal(signal.SIGINT, on_signal)
        signal.signal(signal.SIGTERM, on_signal)
        try:
            rc_compute = compute.wait()
            t_compute = time.monotonic() - t0
            print(f"\n== computing half: exit {rc_compute} after {t_compute:.1f} s; the wall-clock half "
                  f"({'still running' if clock.poll() is None else 'done'}) logs to {log_path} ==", flush=True)
            rc_clock = clock.wait()
        finally:
            _stop(procs)
    sys.stdout.write(log_path.read_text(errors="replace"))
    print(f"== wall-clock half: exit {rc_clock}; whole suite {time.monotonic() - t0:.1f} s ==", flush=True)
    log_path.unlink(missing_ok=True)
    return 0 if rc_compute == 0 and rc_clock == 0 else (rc_compute or rc_clock)


if __name__ == "__main__":
    sys.exit(main(sys.argv[1:]))
