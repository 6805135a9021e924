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


def test_sitl_instances_get_absolute_parameter_files_whatever_the_output_path(tmp_path, monkeypatch) -> None:
    """Each SITL instance runs in its own folder: a recording path relative to ours (the default recordings/...)
    once gave it a parameter file it could not find ("PANIC: Failed to load defaults")."""
    import argparse
    import os
    from pathlib import Path

    from configs.scenario import load_scenario
    from standoff.launch import sitl_commands

    root = Path(__file__).resolve().parent.parent
    fake = tmp_path / "arduplane"
    fake.write_text("#!/bin/sh\n")
    fake.chmod(0o755)
    (tmp_path / "plane.parm").write_text("")
    sc = load_scenario(root / "configs" / "s3_sitl_wind.toml")
    monkeypatch.chdir(tmp_path)
    cmds = sitl_commands(sc, argparse.Namespace(sitl=str(fake), config="s3_sitl_wind.toml"), Path("recordings/x.logs"))
    for cmd, folder in cmds.values():
        files = cmd[cmd.index("--defaults") + 1].split(",")
        assert all(os.path.isabs(f) and Path(f).is_file() for f in files), files
        assert folder.is_absolute()
        assert "SIM_WIND_SPD 5" in Path(files[-1]).read_text()  # the scenario's overrides are in it


def test_a_port_another_program_holds_is_a_clear_error_naming_it(tmp_path: Path) -> None:
    """The world's Zenoh endpoint or a UAV's MAVLink port in use: one line that names the port and the setting to
    change, status 1, no traceback (a MAVLink port once went to another process's connection mid-suite)."""
    import socket

    from procs import free_endpoint, free_udp_base, with_text

    base = free_udp_base(2)
    cfg = with_text(ROOT / "configs" / "s3_occlusion.toml", tmp_path / "s3.toml", {"duration = 800.0": "duration = 1.0"},
                    append=f"\n[mavlink]\nenabled = true\nbase_port = {base}\n")
    held_tcp = socket.socket()
    held_udp = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        held_tcp.bind(("127.0.0.1", 0))
        held_tcp.listen()
        tcp = held_tcp.getsockname()[1]
        p = standoff("world", str(cfg), "--run", "held", "--listen", f"tcp/127.0.0.1:{tcp}")
        assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
        assert f"tcp/127.0.0.1:{tcp}" in p.stderr and "Address already in use" in p.stderr and "--listen" in p.stderr
        held_udp.bind(("127.0.0.1", base + 2))
        p = standoff("world", str(cfg), "--run", "held", "--listen", free_endpoint())
        assert p.returncode == 1 and "Traceback" not in p.stderr, p.stderr
        assert f"UAV 2's MAVLink vehicle cannot listen on UDP 127.0.0.1:{base + 2}" in p.stderr and "base_port" in p.stderr
    finally:
        held_tcp.close()
        held_udp.close()
