"""The command line as a user runs it (a real subprocess)."""
from __future__ import annotations

import json
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent


def standoff(*args: str) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", "standoff.cli", *args], cwd=ROOT, capture_output=True, text=True, timeout=300)


def test_sim_json_has_the_documented_fields() -> None:
    p = standoff("sim", "configs/s1_stationary.toml", "--json")
    assert p.returncode == 0, p.stderr
    s = json.loads(p.stdout)
    m = s["uav"]["1"]
    for key in ("convergence_time_s", "steady_state_error_m", "manoeuvre_error_m", "continuity"):
        assert key in m
    assert m["convergence_time_s"] <= 25.0


def test_sim_table_and_guidance_override() -> None:
    p = standoff("sim", "configs/s1_stationary.toml", "--guidance", "lvf")
    assert p.returncode == 0 and "lvf" in p.stdout and "converge [s]" in p.stdout


def test_bad_config_is_a_clear_error(tmp_path: Path) -> None:
    bad = tmp_path / "bad.toml"
    bad.write_text((ROOT / "configs" / "s1_stationary.toml").read_text().replace("radius = 200.0", "radius = -1.0"))
    p = standoff("sim", str(bad))
    assert p.returncode == 2
    assert "guidance.radius" in p.stderr and "bad.toml" in p.stderr and "Traceback" not in p.stderr
