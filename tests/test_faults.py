"""The fault runner and the recoveries it exercises: an agent killed and restarted, a world restarted under
running agents. Real processes over Zenoh, each cell through `standoff faults`."""
from __future__ import annotations

import pytest

import json
import subprocess
from pathlib import Path

import numpy as np

from procs import CLI, ROOT
from standoff.recording import load_recording
from standoff.runner import run_scenario

ROLES = ROOT / "tests" / "data" / "roles.toml"


@pytest.mark.serial  # faults injected at wall-clock moments: run alone, after the parallel phase
def test_agent_restart_and_world_restart_recover(tmp_path: Path) -> None:
    r = subprocess.run(CLI + ["faults", str(ROLES), "--duration", "200", "--only", "agent_restart,world_restart",
                              "--workdir", str(tmp_path), "--json", "-o", str(tmp_path / "FAULTS.md")],
                       cwd=ROOT, capture_output=True, text=True, timeout=480, start_new_session=True)
    assert r.returncode == 0, r.stderr[-3000:]
    res = {c["cell"]: c for c in json.loads(r.stdout)}
    for c in res.values():  # every process ended cleanly, except those the cell killed on purpose
        assert all(v == 0 or "killed" in k for k, v in c["rcs"].items()), c["rcs"]
        assert c["complete"]
    # the agents started over with the new world: the recorded run is the undisturbed one, to the last bit
    sc, tw = load_recording(tmp_path / "world_restart.mcap")
    ref = run_scenario(sc)
    assert tw.pos.shape == ref.pos.shape and np.max(np.abs(tw.pos - ref.pos)) <= 1e-9
    # the restarted agent commands its UAV again and brings it back to the circle
    _, tr = load_recording(tmp_path / "agent_restart.mcap")
    k = len(tr.t)
    assert np.isnan(tr.cmd_speed[1, int(0.35 * k):int(0.4 * k)]).any()  # the gap while it was dead
    assert not np.isnan(tr.cmd_speed[1, int(0.6 * k):]).any()  # commanding again, every tick
    r2 = tr.range_and_los()[0][1]
    assert abs(r2[-1] - 200.0) < 5.0
    text = (tmp_path / "FAULTS.md").read_text()
    assert "| agent_restart |" in text and "| world_restart |" in text and "standoff faults" in text
