"""Several machines: world + recorder, agent 1 and agent 2 each in their own network namespace,
joined by veth links to a bridge, talking over TCP between real addresses."""
from __future__ import annotations

import os
import shutil
import json
import subprocess
from pathlib import Path

import pytest

from procs import CLI, ROOT, Procs, launch

ROLES = ROOT / "tests" / "data" / "roles.toml"


def sh(*args: str) -> None:
    subprocess.run(args, check=True, capture_output=True, timeout=30)


def can_make_namespaces() -> str | None:
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"so-probe-{os.getpid()}"
    try:
        sh("ip", "netns", "add", probe)
        sh("ip", "netns", "del", probe)
    except (subprocess.CalledProcessError, OSError) as exc:
        return f"cannot create a network namespace here: {exc}"
    return None


@pytest.fixture
def hosts():
    """Namespaces w (10.77.x.1), a1 (.2), a2 (.3) on a bridge in a hub namespace; removed afterwards."""
    why = can_make_namespaces()
    if why:
        pytest.skip(why)
    tag = f"{os.getpid() % 100000}"
    net = f"10.{77 + os.getpid() % 100}.0"
    names = {"w": f"sow{tag}", "a1": f"soa{tag}", "a2": f"sob{tag}"}
    hub = f"soh{tag}"
    made = []
    try:
        for ns in [hub, *names.values()]:
            sh("ip", "netns", "add", ns)
            made.append(ns)
            sh("ip", "-n", ns, "link", "set", "lo", "up")
        sh("ip", "-n", hub, "link", "add", "br0", "type", "bridge")
        sh("ip", "-n", hub, "link", "set", "br0", "up")
        addrs = {}
        for n, (role, ns) in enumerate(names.items(), start=1):
            peer = f"v{role}{tag}"[:15]
            sh("ip", "link", "add", peer, "netns", hub, "type", "veth", "peer", "name", "eth0", "netns", ns)
            sh("ip", "-n", hub, "link", "set", peer, "master", "br0", "up")
            sh("ip", "-n", ns, "addr", "add", f"{net}.{n}/24", "dev", "eth0")
            sh("ip", "-n", ns, "link", "set", "eth0", "up")
            addrs[role] = f"{net}.{n}"
        yield names, addrs
    finally:
        for ns in reversed(made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)


def test_s3_like_run_across_namespaces_matches_loopback(tmp_path: Path, hosts) -> None:
    names, addrs = hosts
    world_ep = f"tcp/{addrs['w']}:7447"
    expect = "world,agents,record"
    procs = Procs(tmp_path / "logs")
    try:
        agents = [procs.start(f"agent{i}", ["-v", "agent", str(ROLES), "--id", str(i), "--run", "netns", "--expect", expect,
                                            "--connect", world_ep, "--listen", f"tcp/{addrs[f'a{i}']}:0"],
                              prefix=["ip", "netns", "exec", names[f"a{i}"]]) for i in (1, 2)]
        out = tmp_path / "netns.mcap"
        env_cmd = ["ip", "netns", "exec", names["w"]]
        p = subprocess.run(env_cmd + CLI + ["launch", str(ROLES), "--only", "world,record", "--run", "netns",
                                                   "--listen", world_ep, "--peer-listen", f"tcp/{addrs['w']}:0",
                                                   "--expect", expect, "-o", str(out), "--json"],
                           cwd=ROOT, capture_output=True, timeout=300, start_new_session=True)
        assert p.returncode == 0, p.stderr.decode()[-3000:]
        for a in agents:
            assert a.wait(timeout=30) == 0
        remote = json.loads(p.stdout)
        local = launch(ROLES, tmp_path / "loopback.mcap")
        for key in ("phase_convergence_time_s", "role_change_times_s", "tau_decision_s", "final_phase_error_deg"):
            assert remote[key] == local[key], key
        for u in ("1", "2"):
            assert remote["uav"][u]["final_range_m"] == local["uav"][u]["final_range_m"]
        # the agents really were separate hosts: each listened on its own namespace address
        assert f"listen ['tcp/{addrs['a1']}:0']" in procs.log("agent1")
        assert f"listen ['tcp/{addrs['a2']}:0']" in procs.log("agent2")
    finally:
        procs.close()
