"""Every bad value names the file, the key and the problem."""
from __future__ import annotations

from pathlib import Path

import pytest

from configs.scenario import ConfigError, load_scenario, parse_scenario

GOOD = (Path(__file__).resolve().parent.parent / "configs" / "s3_occlusion.toml").read_text()


def bad(old: str, new: str) -> ConfigError:
    assert old in GOOD, old
    with pytest.raises(ConfigError) as exc:
        parse_scenario(GOOD.replace(old, new, 1), "s3.toml")
    return exc.value


@pytest.mark.parametrize(
    "old,new,key,words",
    [
        ("radius = 200.0", "radius = -5.0", "guidance.radius", "must be >"),
        ("v_min = 7.0", "v_min = 30.0", "airframe.v_min", "must not exceed v_max"),
        ("kp = 0.8", "kp = 0.8\nkpp = 1", "guidance.kpp", "unknown key"),
        ("kp = 0.8", 'kp = "fast"', "guidance.kp", "expected a number"),
        ("radius = 34.7", "radius = -34.7", "obstacle[0].radius", "must be >"),
        ('direction = "ccw"', 'direction = "up"', "guidance.direction", "must be one of"),
        ('law = "vvf"', 'law = "magic"', "guidance.law", "must be one of"),
        ("version = 1", "version = 7", "version", "unsupported config version"),
        ("duration = 800.0", "duration = nan", "run.duration", "finite"),
        ("position = [460.0, 0.0]", "position = [460.0]", "target.position", "[x, y]"),
        ("speed = 2.0\n", "speed = 12.0\n", "target.speed", "must be <= 8"),
        ("t_pub = 0.1", "t_pub = 0.01", "decision.t_pub", "run.dt"),
        ("[[uav]]\nid = 1", "[[link]]\nfrom = 1\nto = 2\ndrop = 1.5\n\n[[uav]]\nid = 1", "link[0].drop", "must be <= 1"),
        ("[[uav]]\nid = 1", "[[link]]\nfrom = 1\nto = 2\nburst = { p_enter = -0.1 }\n\n[[uav]]\nid = 1", "link[0].burst.p_enter", "must be >= 0"),
        ("[[uav]]\nid = 1", "[[link]]\nfrom = 1\nto = 5\n\n[[uav]]\nid = 1", "link[0].to", "no [[uav]] with id 5"),
        ("[[uav]]\nid = 1", "[mavlink]\nenabled = 1\n\n[[uav]]\nid = 1", "mavlink.enabled", "true or false"),
        ("[[uav]]\nid = 1", "[mavlink]\norigin = [95.0, 0.0, 0.0]\n\n[[uav]]\nid = 1", "mavlink.origin", "lat (-90..90)"),
        ("yaw_rate_max_deg = 5.0", "yaw_rate_max_deg = -5.0", "airframe.yaw_rate_max_deg", "must be >"),
        ("[decision]", '[wind]\nturbulence = "gale"\n\n[decision]', "wind.turbulence", "must be one of"),
        ("[decision]", "[wind]\nspeed = 8.0\n\n[decision]", "wind.speed", "not below airframe.v_min"),
        ("[decision]", "[wind]\nspeed = -1.0\n\n[decision]", "wind.speed", "must be >= 0"),
        ("[decision]", "[wind]\nspeed = 3.0\n\n[vehicle]\nsource = \"sitl\"\n\n[decision]", "wind", "SIM_WIND_SPD"),
        ("kp = 0.8", "kp = 0.8\nwind_tau = 0.0", "guidance.wind_tau", "must be >"),
    ],
)
def test_bad_values_name_the_key(old: str, new: str, key: str, words: str) -> None:
    e = bad(old, new)
    assert e.key == key and words in str(e) and str(e).startswith("s3.toml: ")


def test_missing_file_and_syntax_error() -> None:
    with pytest.raises(ConfigError, match="no such file"):
        load_scenario("configs/does_not_exist.toml")
    with pytest.raises(ConfigError, match="syntax"):
        parse_scenario("version = = 1", "x.toml")


def test_duplicate_uav_ids_rejected() -> None:
    e = bad("id = 2", "id = 1")
    assert e.key == "uav" and "1..n" in e.problem


def test_every_shipped_config_loads(configs_dir: Path) -> None:
    names = sorted(p.stem for p in configs_dir.glob("*.toml"))
    assert names == ["s1_jsbsim", "s1_stationary", "s2_fast", "s2_manoeuvring", "s3_jsbsim", "s3_occlusion", "s3_sitl",
                     "s3_sitl_wind", "s4_noisy", "s4_sitl", "s5_dual_occlusion", "s6_three_uavs", "s7_four_uavs_ring",
                     "s8_wind", "s8_wind_jsbsim"]
    for p in configs_dir.glob("*.toml"):
        assert load_scenario(p).ticks > 0


def test_a_bad_config_stops_launch_before_any_process_starts(tmp_path: Path) -> None:
    import subprocess
    import sys

    cfg = tmp_path / "bad.toml"
    cfg.write_text(GOOD.replace("radius = 34.7", "radius = -34.7", 1))
    out = tmp_path / "never.mcap"
    r = subprocess.run([sys.executable, "-m", "standoff.cli", "launch", str(cfg), "-o", str(out)], capture_output=True,
                       text=True, timeout=60)
    assert r.returncode == 2 and "obstacle[0].radius" in r.stderr and str(cfg) in r.stderr
    assert not out.exists() and not out.with_suffix(".logs").exists()  # nothing was started


def test_a_relative_sitl_path_is_resolved_and_a_missing_one_named(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    import argparse

    from standoff.launch import sitl_binary

    exe = tmp_path / "bin" / "arduplane"
    exe.parent.mkdir()
    exe.write_text("#!/bin/sh\n")
    exe.chmod(0o755)
    monkeypatch.chdir(tmp_path)
    got = sitl_binary(argparse.Namespace(sitl="bin/arduplane"), "c.toml")
    assert got.is_absolute() and got == exe.resolve()  # each SITL instance runs in its own folder
    with pytest.raises(ValueError, match="--sitl nope/arduplane: not an executable file"):
        sitl_binary(argparse.Namespace(sitl="nope/arduplane"), "c.toml")
    monkeypatch.delenv("STANDOFF_SITL", raising=False)
    with pytest.raises(ValueError, match="needs the ArduPilot SITL binary"):
        sitl_binary(argparse.Namespace(sitl=None), "c.toml")
