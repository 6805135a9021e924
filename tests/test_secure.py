"""Access control from the outside: a real Zenoh router with the run's ACL, TLS and per-process passwords.

What is shown here: a wrong password cannot join; with agent 2's valid credentials nothing can be
published on agent 1's command key; an agent cannot read the ground truth; the world's poses and
the agents' commands flow where the ACL says; a whole `launch --secure` run equals the open run and
leaves no password in its recording or logs.
"""
from __future__ import annotations

import json
import os
import stat
import time
from pathlib import Path

import pytest
import zenoh

from runtime.secure import acl_for, make_secure_dir
from runtime.secure import secure_client_config, secure_router_config
from runtime.transport import free_tcp_port

RUN = "sec"
P = f"standoff/{RUN}"


@pytest.fixture(scope="module")
def router(tmp_path_factory: pytest.TempPathFactory):
    d = make_secure_dir(tmp_path_factory.mktemp("secure") / "run", RUN, (1, 2))
    ep = f"tls/localhost:{free_tcp_port()}"
    r = zenoh.open(secure_router_config(d, [ep]))
    opened: list[zenoh.Session] = []

    def client(user: str) -> zenoh.Session:
        s = zenoh.open(secure_client_config(d, user, [ep]))
        opened.append(s)
        return s

    yield d, ep, client
    for s in opened:
        s.close()
    r.close()


def collect(session: zenoh.Session, key: str) -> list[str]:
    got: list[str] = []
    session.declare_subscriber(key, lambda s: got.append(str(s.key_expr)))
    return got


def test_the_secure_folder_is_private_and_holds_no_secret_twice(router) -> None:
    d, _ep, _client = router
    assert stat.S_IMODE(os.stat(d).st_mode) == 0o700
    for f in d.glob("*.cred"):
        assert stat.S_IMODE(os.stat(f).st_mode) == 0o600
    acl = json.loads((d / "acl.json").read_text())
    assert "password" not in json.dumps(acl) and acl["default_permission"] == "deny"
    assert acl == acl_for(RUN, (1, 2))


def test_a_wrong_password_cannot_join(router, tmp_path: Path) -> None:
    d, ep, _client = router
    bad = tmp_path / "bad"
    bad.mkdir()
    (bad / "agent1.cred").write_text("agent1:not-the-password\n")
    (bad / "ca.pem").write_bytes((d / "ca.pem").read_bytes())
    with pytest.raises(zenoh.ZError):
        zenoh.open(secure_client_config(bad, "agent1", [ep]))


def test_acl_keeps_each_process_to_its_keys(router) -> None:
    _d, _ep, client = router
    world, a1, a2, rec = client("world"), client("agent1"), client("agent2"), client("record")
    world_cmds = collect(world, f"{P}/uav/*/cmd")
    a1_truth = collect(a1, f"{P}/world/truth")
    a1_pose = collect(a1, f"{P}/uav/1/pose")
    a2_tuples = collect(a2, f"{P}/uav/1/tuple")
    rec_all = collect(rec, f"{P}/**")
    time.sleep(1.0)
    opts = dict(congestion_control=zenoh.CongestionControl.BLOCK, express=True)
    pubs = {
        "truth": world.declare_publisher(f"{P}/world/truth", **opts),
        "pose": world.declare_publisher(f"{P}/uav/1/pose", **opts),
        "cmd1": a1.declare_publisher(f"{P}/uav/1/cmd", **opts),
        "tuple1": a1.declare_publisher(f"{P}/uav/1/tuple", **opts),
        "rogue": a2.declare_publisher(f"{P}/uav/1/cmd", **opts),  # agent 2's valid credentials, agent 1's key
        "rogue_pose": a2.declare_publisher(f"{P}/uav/1/pose", **opts),
    }
    time.sleep(1.0)
    for p in pubs.values():
        p.put(b"x")
    time.sleep(1.0)
    assert world_cmds == [f"{P}/uav/1/cmd"]  # agent 1's own command arrived; the forged one did not
    assert a1_pose == [f"{P}/uav/1/pose"]  # only the world's pose, not agent 2's forgery
    assert a1_truth == []  # an agent cannot read the truth
    assert a2_tuples == [f"{P}/uav/1/tuple"]  # peers' tuples flow
    assert sorted(set(rec_all)) == sorted({f"{P}/world/truth", f"{P}/uav/1/pose", f"{P}/uav/1/cmd", f"{P}/uav/1/tuple"})
    assert rec_all.count(f"{P}/uav/1/cmd") == 1 and rec_all.count(f"{P}/uav/1/pose") == 1


def test_a_secure_run_equals_the_open_run_and_leaks_no_secret(tmp_path: Path) -> None:
    import subprocess

    from procs import CLI, ROOT, launch, with_text

    cfg = with_text(ROOT / "configs" / "s3_occlusion.toml", tmp_path / "s3s.toml", {"duration = 800.0": "duration = 40.0"})
    secret_dir = tmp_path / "secrets"
    s = launch(cfg, tmp_path / "secure.mcap", "--secure", "--secure-dir", str(secret_dir), "--check-sim")
    assert s["max_position_difference_vs_sim_m"] == 0.0  # the ACL'd run through the router is the open run exactly
    passwords = [f.read_text().strip().split(":", 1)[1] for f in secret_dir.glob("*.cred")]
    assert len(passwords) >= 7
    for f in [tmp_path / "secure.mcap", *(tmp_path / "secure.logs").glob("*.log")]:
        data = f.read_bytes()
        assert not any(p.encode() in data for p in passwords), f  # neither in the recording nor in any log
    # an agent that is not the one its credentials say cannot log in as another
    r = subprocess.run(CLI + ["agent", str(cfg), "--id", "1", "--secure-dir", str(tmp_path / "nowhere"), "--connect",
                              "tls/localhost:1"], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2 and "no credentials for 'agent1'" in r.stderr
