"""The fault runner and the recoveries it exercises: an agent killed and restarted, a world restarted under
running agents. Real processes over Zenoh, each cell through `standoff faults`."""
from __future__ import annotations

import pytest

import json
import os
import subprocess
import time
from pathlib import Path
from typing import Callable

import numpy as np

from procs import CLI, ROOT, warnings_of
from standoff.recording import load_recording
from standoff.runner import run_scenario

ROLES = ROOT / "tests" / "data" / "roles.toml"
RESTART_WALL_S = 8.0  # [s] kill -> the restarted agent's first command, wall clock (measured 2.2 idle, 3.4 loaded)


def _receipt_times(path: Path, kind: str, uav: int) -> dict[int, float]:
    """tick -> when the recorder received uav's `kind` message of that tick [s, wall clock] (MCAP publish_time)."""
    from mcap.reader import make_reader

    from protocol.keys import Keys
    from standoff.recording import scenario_of

    topic = Keys(scenario_of(path)[1]["run"]).uav(uav, kind)
    with open(path, "rb") as f:
        return {json.loads(m.data)["tick"]: m.publish_time / 1e9 for _, _, m in make_reader(f).iter_messages(topics=[topic])}


def _warnings(folder: Path, cell: str) -> str:
    """The warnings and errors every process of `cell` logged."""
    return warnings_of(*sorted(folder.glob(f"{cell}.*.log")), folder / f"{cell}.logs")


def _clock(t: float) -> str:
    """A wall-clock time [s since the epoch] as the processes' logs print it."""
    return time.strftime("%Y-%m-%d %H:%M:%S", time.localtime(t)) + f",{int(t * 1000) % 1000:03d}"


def _restart_story(folder: Path) -> str:
    """When agent 2 was killed, declared gone, came up again and was readmitted (wall clock, from the logs): what a
    slow restart spent its time on."""
    def lines(path: Path, keep: Callable[[str], bool]) -> list[str]:  # a log that is not there says so (the assertion stands)
        return [ln for ln in path.read_text(errors="replace").splitlines() if keep(ln)] if path.exists() else [f"({path.name}: none)"]

    agent = lines(folder / "agent_restart.agent2_(restarted).log", lambda ln: " INFO " in ln or " WARNING " in ln)[:6]
    world = lines(folder / "agent_restart.logs" / "world.log", lambda ln: "agent 2" in ln)
    return "\n".join(["restarted agent 2:", *agent, "world:", *world])


def _faults(cell: str, duration: float, tmp_path: Path) -> dict:
    """`standoff faults` of one cell of ROLES, `duration` [s] long: its --json record."""
    r = subprocess.run(CLI + ["faults", str(ROLES), "--duration", f"{duration:g}", "--only", cell,
                              "--workdir", str(tmp_path), "--json", "-o", str(tmp_path / f"FAULTS-{cell}.md")],
                       cwd=ROOT, capture_output=True, text=True, timeout=480, start_new_session=True)
    assert r.returncode == 0, r.stderr[-3000:]
    (c,) = json.loads(r.stdout)
    return c


@pytest.mark.serial  # the restart is timed by the wall clock (1 s, then start-up): at normal priority, after the SITL flight (tests/suite.py)
def test_agent_restart_and_world_restart_recover(tmp_path: Path) -> None:
    # The world restart is cut to 300 s (its kill at 90 s, after the four role changes of ROLES, as at 600 s): it
    # plays the whole scenario again, so at 600 s it flew 780 s and took 78 s of the 128 s both cells took
    res = {cell: _faults(cell, duration, tmp_path) for cell, duration in (("agent_restart", 600.0), ("world_restart", 300.0))}
    for c in res.values():  # every process ended cleanly, except those the cell killed on purpose, and by its kill
        assert all(v == 0 or ("killed" in k and v == -9) for k, v in c["rcs"].items()), (c["rcs"], c["notes"])
        assert not [n for n in c["notes"] if "by itself" in n], c["notes"]
        assert c["complete"]
    # the agents started over with the new world: the recorded run is the undisturbed one, to the last bit
    sc, tw = load_recording(tmp_path / "world_restart.mcap")
    ref = run_scenario(sc)
    assert tw.pos.shape == ref.pos.shape and np.max(np.abs(tw.pos - ref.pos)) <= 1e-9, _warnings(tmp_path, "world_restart")
    # the restarted agent commands its UAV again and brings it back to the circle. In lockstep the world goes on
    # without a dead agent, so the gap's length in sim time is the restart's wall time times the world's speed:
    # 77 s at 35x idle, 103 s at 30x in a loaded `make test` (2026-12-17), and it grows as the world gets faster.
    # So the restart is bounded in wall time, where it happens (the recorder's receipt times of agent 2's last
    # command before the kill and first after it: 2.2 s idle, 3.4 s loaded, of which 1 s is the fault runner's
    # wait), and the run is long enough (600 s, the kill at 180 s) to see the return after such a gap.
    sc2, tr = load_recording(tmp_path / "agent_restart.mcap")
    k, dt = len(tr.t), sc2.dt
    gap = np.flatnonzero(np.isnan(tr.cmd_speed[1]))
    # uncommanded from the kill (the fault at 30 %) ...
    assert gap.size and abs(gap[0] - int(0.3 * k)) <= 40, (gap[:3], _warnings(tmp_path, "agent_restart"))
    assert gap[-1] - gap[0] + 1 == gap.size  # ... in one stretch ...
    back = gap[-1] + 1
    rx = _receipt_times(tmp_path / "agent_restart.mcap", "cmd", 2)
    wall_gap = rx[back] - rx[gap[0] - 1]  # [s] from its last command before the kill to its first after the restart
    assert wall_gap <= RESTART_WALL_S, (f"agent 2 commanded again {wall_gap:.1f} s (wall) after its kill "
                                        f"(its last command before it received at {_clock(rx[gap[0] - 1])}, the first after at "
                                        f"{_clock(rx[back])}, tick {back}; it was restarted 1 s after its kill)\n"
                                        + _restart_story(tmp_path))  # ... soon
    r2 = tr.range_and_los()[0][1]
    err = np.abs(r2 - 200.0)  # [m]
    u, lim = sc2.uavs[1].guidance, sc2.uavs[1].limits
    # out at d: fly home at cruise speed against the target's, turn round once, settle
    need = (r2[back] - 200.0) / (u.v_cruise - sc2.target.speed0) + np.pi / lim.omega_max + 30.0  # [s]
    near = np.flatnonzero(err[back:] < 5.0)
    assert near.size, f"never back within 5 m of R after rejoining at {back * dt:.1f} s, {r2[back]:.0f} m out"
    t_back = near[0] * dt
    assert t_back <= need, f"back on the circle {t_back:.1f} s after rejoining {r2[back]:.0f} m out; bound {need:.1f} s"
    settled = back + near[0] + int(20.0 / dt)
    assert settled < k and err[settled:].max() < 5.0  # and it stays there
    for cell in res:
        text = (tmp_path / f"FAULTS-{cell}.md").read_text()
        assert f"| {cell} |" in text and "standoff faults" in text


def test_a_realtime_matrix_keeps_the_lockstep_table_of_an_older_file_without_sections() -> None:
    from standoff.faults import SECTIONS, _section

    legacy = "# Fault matrix\n\nGenerated by `standoff faults …` on 2026-12-14.\n\n| cell | fault |\n|---|---|\n| baseline | no fault |\n"
    kept = _section(legacy, SECTIONS[False])
    assert kept.startswith("## Lockstep\n\nGenerated by") and "| baseline | no fault |" in kept
    assert _section(legacy, SECTIONS[True]) == ""  # nothing of it was real time
    both = "# Fault matrix\n\n## Lockstep\n\nL\n\n## Real time\n\nR\n"
    assert _section(both, SECTIONS[False]).strip() == "## Lockstep\n\nL" and _section(both, SECTIONS[True]).strip() == "## Real time\n\nR"


def test_regenerating_one_section_leaves_the_file_as_it_was() -> None:
    """Each regeneration of one section keeps the other as it was, with one blank line between them (they used to
    add one blank line a run: docs/FAULTS.md had three after two real-time runs)."""
    from configs.scenario import load_scenario
    from standoff.faults import markdown

    sc = load_scenario(ROOT / "configs" / "s3_occlusion.toml")
    text = ""
    for realtime in (False, True, True, False, True):
        text = markdown([], "standoff faults", sc, 1.0, realtime, previous=text)
    assert "\n\n\n" not in text and text.count("## Lockstep") == 1 and text.count("## Real time") == 1
    assert text == markdown([], "standoff faults", sc, 1.0, True, previous=text)


def test_a_cut_that_ends_before_a_uav_reaches_its_circle_says_so_instead_of_a_max_error() -> None:
    """In the first 80 s of S3, UAV 2 flies through its circle and is ~216 m outside it when the cut ends. It has
    no approach time, so the row says `not there` for it (it read 215.9 m, 'after convergence' to wherever the cut
    ended); UAV 1 got there, and its figure is the max after convergence."""
    from dataclasses import replace

    from configs.scenario import load_scenario
    from standoff.faults import HEADERS, row
    from standoff.metrics import summarize

    sc = load_scenario(ROOT / "configs" / "s3_occlusion.toml")
    sc = replace(sc, duration=80.0)
    s = summarize(sc, run_scenario(sc))
    assert s["uav"]["2"]["approach_time_s"] is None and s["uav"]["1"]["approach_time_s"] is not None
    res = {"summary": s, "rcs": {"world": 0}, "cell": "baseline", "what": "no fault", "mode": "lockstep", "duration_s": 80.0,
           "bound": "holds", "complete": True, "notes": []}
    err = row(res)[HEADERS.index("max |r-R| [m]")]
    first, second = err.split(" / ")
    assert second == "not there" and float(first) == pytest.approx(s["uav"]["1"]["max_error_after_convergence_m"], abs=0.05)
    assert float(first) < 2.0


def test_link_cells_run_side_by_side_give_the_results_they_give_alone(tmp_path: Path) -> None:
    """`--jobs`: lockstep link cells run at once give what each gives alone, to the bit (their own ports, runs
    and files: nothing crosses between them), and the table says how they ran."""
    def matrix(jobs: int) -> tuple[dict[str, dict], Path]:
        d = tmp_path / f"jobs{jobs}"
        r = subprocess.run(CLI + ["faults", str(ROLES), "--duration", "20", "--only", "baseline,drop_0.3,delay_double",
                                  "--jobs", str(jobs), "--workdir", str(d), "--json", "-o", str(d / "FAULTS.md")],
                           cwd=ROOT, capture_output=True, text=True, timeout=300, start_new_session=True)
        assert r.returncode == 0, r.stderr[-3000:]
        return {c["cell"]: c for c in json.loads(r.stdout)}, d

    alone, d1 = matrix(1)
    together, d3 = matrix(3)
    assert list(together) == ["baseline", "delay_double", "drop_0.3"]  # the matrix's order, whatever finished first
    spans = [(c["started_at"], c["started_at"] + c["wall_s"]) for c in together.values()]
    assert max(a for a, _ in spans) < min(b for _, b in spans)  # and they did run at once: all three at one moment
    spans = sorted((c["started_at"], c["started_at"] + c["wall_s"]) for c in alone.values())
    assert all(b <= a2 for (_, b), (a2, _) in zip(spans, spans[1:]))  # ... and one after the other with --jobs 1
    for name, c in together.items():
        assert c["rcs"] == alone[name]["rcs"] and all(v == 0 for v in c["rcs"].values())
        assert c["summary"] == alone[name]["summary"], name
        _, a = load_recording(d1 / f"{name}.mcap")
        _, b = load_recording(d3 / f"{name}.mcap")
        assert np.array_equal(a.pos, b.pos) and np.array_equal(a.cmd_speed, b.cmd_speed, equal_nan=True), name
    assert together["drop_0.3"]["summary"]["uav"]["1"]["counters"]["link_dropped"] > 0  # the faults were there
    assert together["delay_double"]["summary"]["uav"]["1"]["counters"]["tuples_discarded"] > 0
    assert "the lockstep link cells 3 at a time" in (d3 / "FAULTS.md").read_text()
    assert "at a time" not in (d1 / "FAULTS.md").read_text()


@pytest.mark.serial  # a real-time cell: the wall clock
def test_with_jobs_the_clock_offset_cells_run_beside_the_lockstep_cells_which_give_way(tmp_path: Path) -> None:
    """`--jobs 2`: a real-time clock-offset cell runs beside the lockstep link cells (the matrix in less wall time),
    whose processes run at nice +10 so that the real-time one gets its cores when it wakes; it still hands the role
    over within the bound, and the table says how the cells ran."""
    r = subprocess.run(CLI + ["faults", str(ROLES), "--duration", "30", "--only", "baseline,drop_0.3,clock_offset_small",
                              "--jobs", "2", "--workdir", str(tmp_path), "--json", "-o", str(tmp_path / "FAULTS.md")],
                       cwd=ROOT, capture_output=True, text=True, timeout=300, start_new_session=True)
    assert r.returncode == 0, r.stderr[-3000:]
    cells = {c["cell"]: c for c in json.loads(r.stdout)}
    rt, lockstep = cells["clock_offset_small"], [cells["baseline"], cells["drop_0.3"]]
    assert rt["mode"] == "real time" and all(c["mode"] == "lockstep" for c in lockstep)
    assert rt["started_at"] < min(c["started_at"] + c["wall_s"] for c in lockstep)  # at once
    base = os.getpriority(os.PRIO_PROCESS, 0)
    assert all(set(c["niceness"].values()) == {min(19, base + 10)} for c in lockstep), [c["niceness"] for c in lockstep]
    assert set(rt["niceness"].values()) == {base}
    s = rt["summary"]
    assert s["role_changes"] >= 1 and s["tau_within_bound"], (s["role_changes"], s["tau_decision_s"], s["tau_bound_s"])
    assert all(v == 0 for c in cells.values() for v in c["rcs"].values())
    assert "the clock-offset cells one by one beside the lockstep link cells (2 at a time, at nice +10)" in \
        (tmp_path / "FAULTS.md").read_text()
