"""examples/follow_run.py, a client written from docs/PROTOCOL.md with zenoh and msgpack only, follows a real
`standoff launch` run: what it prints is what the agents recorded."""
from __future__ import annotations

import ast
import re
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from procs import CLI, ROOT, free_endpoint
from standoff.recording import load_recording
from standoff.trace import ROLE_CODES

EXAMPLE = ROOT / "examples" / "follow_run.py"
ROLES = ROOT / "tests" / "data" / "roles.toml"


def test_the_example_imports_nothing_of_the_project_and_is_short() -> None:
    tree = ast.parse(EXAMPLE.read_text())
    mods = {a.name.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.Import) for a in n.names}
    mods |= {n.module.split(".")[0] for n in ast.walk(tree) if isinstance(n, ast.ImportFrom) and n.module}
    assert mods <= {"__future__", "argparse", "json", "threading", "msgpack", "zenoh"}, mods
    assert len(EXAMPLE.read_text().splitlines()) <= 80


def test_the_example_client_follows_a_live_launch(tmp_path: Path) -> None:
    ep = free_endpoint()
    out = tmp_path / "run.mcap"
    launch = subprocess.Popen(CLI + ["launch", str(ROLES), "-o", str(out), "--listen", ep, "--run", "example",
                                     "--expect", "world,agents,record,view"], cwd=ROOT, stdout=subprocess.PIPE,
                              stderr=subprocess.PIPE, text=True, start_new_session=True)
    try:
        time.sleep(1.0)  # the world listening (the client's connect is retried anyway)
        client = subprocess.run([sys.executable, str(EXAMPLE), "--run", "example", "--connect", ep, "--every", "2",
                                 "--timeout", "240"], cwd=tmp_path, capture_output=True, text=True, timeout=300,
                                start_new_session=True)
        launch.wait(timeout=120)
    finally:
        if launch.poll() is None:
            launch.kill()
            launch.wait()
    assert client.returncode == 0, client.stderr[-2000:]
    assert launch.returncode == 0, launch.stderr[-2000:]
    lines = client.stdout.splitlines()
    assert len(lines) >= 45, client.stdout[-500:]  # 100 s every 2 s, from tick 0 (the world waited for the client)
    sc, tr = load_recording(out)
    row = re.compile(r"uav (\d+) t=([\d.]+) (\w+)\s+([+-][\d.]+) m")
    seen_roles: set[tuple[int, str]] = set()
    for line in lines:
        items = row.findall(line)
        assert [int(i) for i, *_ in items] == [1, 2], line
        for i, t, role, err in items:
            k, u = int(round(float(t) / sc.dt)), int(i) - 1
            assert tr.role[u, k] == ROLE_CODES[role], (line, tr.role[u, k])
            est = tr.estimate[u, k]
            if np.isfinite(est).all():
                expected = np.hypot(*(tr.pos[u, k] - est)) - sc.uavs[u].guidance.radius
                assert abs(float(err) - expected) <= 0.051, (line, expected)
            seen_roles.add((int(i), role))
    assert {(1, "master"), (1, "slave"), (2, "master"), (2, "slave")} <= seen_roles  # the role changes, as they happened
