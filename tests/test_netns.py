"""Several machines: `launch --netns` puts world + recorder, agent 1 and agent 2 each in their own network
namespace, joined by veth links to a bridge, talking over TCP between real addresses."""
from __future__ import annotations

import subprocess
from pathlib import Path

import pytest

from procs import ROOT, launch, launch_with_log
from standoff.netns import unavailable

ROLES = ROOT / "tests" / "data" / "roles.toml"


def test_s3_like_run_across_namespaces_matches_loopback(tmp_path: Path) -> None:
    why = unavailable()
    if why:
        pytest.skip(why)
    out = tmp_path / "netns.mcap"
    remote, launcher = launch_with_log(ROLES, out, "--netns", "--run", "netns", flags=("-v",))
    local = launch(ROLES, tmp_path / "loopback.mcap")
    for key in ("phase_convergence_time_s", "role_change_times_s", "tau_decision_s", "final_phase_error_deg"):
        assert remote[key] == local[key], key
    for u in ("1", "2"):
        assert remote["uav"][u]["final_range_m"] == local["uav"][u]["final_range_m"]
    # the processes really were separate hosts: each ran in its own namespace and listened on its address there
    logs = {n: (out.with_suffix(".logs") / f"{n}.log").read_text() for n in ("world", "agent1", "agent2")}
    addrs = {}
    for n, text in logs.items():
        line = next(ln for ln in text.splitlines() if "zenoh peer session: listen" in ln)
        addrs[n] = line.split("listen ['tcp/")[1].split(":")[0]
    assert len(set(addrs.values())) == 3 and all(a.startswith("10.") for a in addrs.values()), addrs
    assert all(f"ip netns exec so{h}" in launcher for h in ("w", "a1", "a2"))
    left = [ln for ln in subprocess.run(["ip", "netns", "list"], capture_output=True, text=True).stdout.splitlines()
            if ln.startswith(("sow", "soa", "soh"))]
    assert not left, left  # nothing left behind
