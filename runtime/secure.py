"""Access control for a run: a Zenoh router with user/password authentication, TLS and an ACL from the config.

`make_secure_dir` writes, into a fresh private folder (mode 0700, outside the repository),
everything a secure run needs: a CA and a router certificate (openssl), one password per
process (random, in `<user>.cred`, 0600), the router's password dictionary, and `acl.json`
generated from the scenario:

- agent i puts only on uav/i/{cmd,tuple,target,status} (and health/agent<i>) and subscribes only to its own pose
  and sensor, its peers' tuples and target shares, and the clock;
- only the world puts poses, sensor readings, truth and the clock, and it subscribes to the
  commands; nobody but the recorder (and the viewer, which draws the truth) reads truth;
- each process declares only its own liveliness tokens and may watch everyone's.

Every process then runs as a Zenoh client of the router (`--secure-dir DIR --user NAME`):
no peer-to-peer links, so every message passes the router's ACL. The same folder can be
copied to other machines (`standoff secure CONFIG DIR`) for a multi-host run.
"""
from __future__ import annotations

import json
import logging
import os
import secrets
import subprocess
from pathlib import Path
from typing import Any, Sequence

import zenoh

from protocol.keys import Keys
from runtime.lifecycle import stop_event
from runtime.session_config import zenoh_config

CA, CERT, KEY = "ca.pem", "router.pem", "router.key"
USERS, ACL = "users.txt", "acl.json"
FIXED_USERS = ("world", "record", "view", "launch", "replay")


def users_for(uav_ids: tuple[int, ...]) -> list[str]:
    return [*FIXED_USERS, *(f"agent{i}" for i in uav_ids)]


def acl_for(run: str, uav_ids: tuple[int, ...]) -> dict[str, Any]:
    """The router's access_control section: deny by default, allow each role exactly its keys."""
    p = Keys(run).prefix
    rules: list[dict[str, Any]] = []
    policies: list[dict[str, Any]] = []

    def rule(rid: str, flows: list[str], messages: list[str], key_exprs: list[str]) -> str:
        rules.append({"id": rid, "permission": "allow", "flows": flows, "messages": messages, "key_exprs": key_exprs})
        return rid

    def publishes(name: str, keys: list[str]) -> list[str]:
        # a declared publisher sends only once it knows a subscriber matches, so it must be told of the subscriptions,
        # which are often wider than its keys (the world's uav/*/cmd, the recorder's **): allow their declarations
        return [rule(f"{name}-put", ["ingress"], ["put"], keys),
                rule(f"{name}-matching", ["egress"], ["declare_subscriber"], [f"{p}/**"])]

    def subscribes(name: str, keys: list[str]) -> list[str]:
        return [rule(f"{name}-sub", ["ingress"], ["declare_subscriber"], keys), rule(f"{name}-get", ["egress"], ["put"], keys)]

    def liveliness(name: str, role: str) -> list[str]:
        return [rule(f"{name}-token", ["ingress"], ["liveliness_token"], [f"{p}/alive/{role}", f"{p}/ready/{role}"]),
                rule(f"{name}-watch", ["ingress", "egress"],
                     ["declare_liveliness_subscriber", "liveliness_token", "liveliness_query", "reply"], [f"{p}/**"])]

    def policy(user: str, rids: list[str]) -> None:
        policies.append({"subjects": [user], "rules": rids})

    world_keys = [f"{p}/world/clock", f"{p}/world/truth", f"{p}/uav/*/pose", f"{p}/uav/*/sensor", f"{p}/uav/*/vehicle",
                  f"{p}/health/world"]
    policy("world", [*publishes("world", world_keys), *subscribes("world", [f"{p}/uav/*/cmd"]), *liveliness("world", "world")])
    policy("record", [*subscribes("record", [f"{p}/**"]), *publishes("record", [f"{p}/health/record"]),
                      *liveliness("record", "record")])
    policy("view", [*subscribes("view", [f"{p}/**"]), *liveliness("view", "view")])
    policy("replay", [*publishes("replay", [f"{p}/**"]), *liveliness("replay", "replay")])
    policy("launch", [*subscribes("launch", [f"{p}/world/clock"]), *publishes("launch", [f"{p}/launch/event"]),
                      *liveliness("launch", "launch")])
    for i in uav_ids:
        peers = [f"{p}/uav/{j}/{k}" for j in uav_ids if j != i for k in ("tuple", "target")]
        mine = [f"{p}/uav/{i}/{k}" for k in ("cmd", "tuple", "target", "status")] + [f"{p}/health/agent{i}"]
        policy(f"agent{i}", [*publishes(f"agent{i}", mine),
                             *subscribes(f"agent{i}", [f"{p}/world/clock", f"{p}/uav/{i}/pose", f"{p}/uav/{i}/sensor", *peers]),
                             *liveliness(f"agent{i}", f"agent/{i}")])
    subjects = [{"id": u, "usernames": [u]} for u in users_for(uav_ids)]
    return {"enabled": True, "default_permission": "deny", "rules": rules, "subjects": subjects, "policies": policies}


def _openssl(*args: str, cwd: Path) -> None:
    r = subprocess.run(["openssl", *args], cwd=cwd, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"openssl {args[0]} failed: {r.stderr.strip()[-500:]}")


def make_certificates(folder: Path, hosts: tuple[str, ...] = ("localhost", "127.0.0.1")) -> None:
    """A throw-away CA and a router certificate for `hosts` (subjectAltName), valid for 30 days."""
    sans = ",".join(("IP:" if h.replace(".", "").isdigit() else "DNS:") + h for h in hosts)
    _openssl("req", "-x509", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", "ca.key",
             "-out", CA, "-days", "30", "-subj", "/CN=standoff run CA", cwd=folder)
    _openssl("req", "-newkey", "ec", "-pkeyopt", "ec_paramgen_curve:prime256v1", "-nodes", "-keyout", KEY, "-out", "router.csr",
             "-subj", "/CN=standoff router", cwd=folder)
    (folder / "san.ext").write_text(f"subjectAltName={sans}\nbasicConstraints=CA:FALSE\n")
    _openssl("x509", "-req", "-in", "router.csr", "-CA", CA, "-CAkey", "ca.key", "-CAcreateserial", "-out", CERT, "-days", "30",
             "-extfile", "san.ext", cwd=folder)
    for f in ("ca.key", "router.csr", "san.ext", "ca.srl"):
        (folder / f).unlink(missing_ok=True)  # the CA key is not needed once the router's certificate is signed
    os.chmod(folder / KEY, 0o600)


def make_secure_dir(folder: Path, run: str, uav_ids: tuple[int, ...], hosts: tuple[str, ...] = ("localhost", "127.0.0.1")) -> Path:
    """Certificates, one random password per process, the router's dictionary and ACL, in `folder` (created 0700)."""
    folder.mkdir(mode=0o700, parents=True, exist_ok=True)
    os.chmod(folder, 0o700)
    make_certificates(folder, hosts)
    lines = []
    for u in users_for(uav_ids):
        pw = secrets.token_urlsafe(24)
        cred = folder / f"{u}.cred"
        cred.write_text(f"{u}:{pw}\n")
        os.chmod(cred, 0o600)
        lines.append(f"{u}:{pw}")
    (folder / USERS).write_text("\n".join(lines) + "\n")
    os.chmod(folder / USERS, 0o600)
    (folder / ACL).write_text(json.dumps(acl_for(run, uav_ids), indent=1))
    return folder


def read_credentials(folder: Path, user: str) -> tuple[str, str]:
    path = folder / f"{user}.cred"
    try:
        name, _, pw = path.read_text().strip().partition(":")
    except OSError as exc:
        raise ValueError(f"--secure-dir {folder}: no credentials for {user!r} ({exc.strerror})") from None
    if name != user or not pw:
        raise ValueError(f"--secure-dir {folder}: {path.name} is not a '<user>:<password>' line for {user!r}")
    return name, pw


def serve_router(args: Any) -> int:
    """`standoff router`: hold a router session open until SIGINT/SIGTERM."""
    log = logging.getLogger("standoff.router")
    if not args.listen:
        raise ValueError("router: give --listen tls/<host>:<port>")
    stop = stop_event()
    with zenoh.open(secure_router_config(Path(args.secure_dir), args.listen)):
        log.info("secure router on %s", args.listen)
        while not stop.wait(0.5):
            pass
    return 0


def secure_client_config(folder: Path, user: str, connect: Sequence[str]) -> zenoh.Config:
    name, pw = read_credentials(folder, user)
    c = zenoh_config("client", [], connect)
    c.insert_json5("transport/auth/usrpwd", json.dumps({"user": name, "password": pw}))
    c.insert_json5("transport/link/tls/root_ca_certificate", json.dumps(str(folder / CA)))
    c.insert_json5("connect/timeout_ms", "5000")  # a refused login fails the process instead of retrying for ever
    c.insert_json5("connect/exit_on_failure", "true")
    return c


def secure_router_config(folder: Path, listen: Sequence[str]) -> zenoh.Config:
    c = zenoh_config("router", listen, [])
    c.insert_json5("transport/auth/usrpwd", json.dumps({"dictionary_file": str(folder / USERS)}))
    c.insert_json5("transport/link/tls/listen_private_key", json.dumps(str(folder / KEY)))
    c.insert_json5("transport/link/tls/listen_certificate", json.dumps(str(folder / CERT)))
    c.insert_json5("access_control", (folder / ACL).read_text())
    return c
