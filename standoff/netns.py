"""Separate hosts on one machine: Linux network namespaces joined by veth links to a bridge.

`launch --netns` runs the world (with the recorder) and every agent each in a namespace of its
own, with its own address, so their traffic crosses a real (virtual) network between real
addresses, as between machines; the launcher itself stays in the root namespace, on the bridge
too. Needs root and iproute2 (`ip`); there is no netem on these machines, so latency and loss
are still the link emulator's. Everything made is removed on exit, also after an error.
"""
from __future__ import annotations

import os
import shutil
import subprocess
from dataclasses import dataclass, field


def _ip(*args: str) -> None:
    subprocess.run(["ip", *args], check=True, capture_output=True, timeout=30)


def unavailable() -> str | None:
    """Why namespaces cannot be made here (None: they can)."""
    if shutil.which("ip") is None:
        return "no 'ip' command (iproute2)"
    if os.geteuid() != 0:
        return "network namespaces need root"
    probe = f"so-probe-{os.getpid()}"
    try:
        _ip("netns", "add", probe)
        _ip("netns", "del", probe)
    except (subprocess.CalledProcessError, OSError) as exc:
        return f"cannot create a network namespace here: {exc}"
    return None


@dataclass
class Hosts:
    """Namespaces named by role ("w", "a1", ...), each with one address on a /24; the root namespace is on it too."""

    roles: tuple[str, ...]
    tag: str = field(default_factory=lambda: str(os.getpid() % 100000))
    names: dict[str, str] = field(default_factory=dict)  # role -> namespace
    addrs: dict[str, str] = field(default_factory=dict)  # role -> IPv4 address ("root": the launcher's)
    made: list[str] = field(default_factory=list)
    links: list[str] = field(default_factory=list)  # root-namespace interfaces made

    def __enter__(self) -> "Hosts":
        why = unavailable()
        if why:
            raise RuntimeError(f"--netns: {why}")
        net = f"10.{77 + os.getpid() % 100}.{os.getpid() % 200}"
        hub = f"soh{self.tag}"
        try:
            _ip("netns", "add", hub)
            self.made.append(hub)
            _ip("-n", hub, "link", "add", "br0", "type", "bridge")
            _ip("-n", hub, "link", "set", "br0", "up")
            for n, role in enumerate(self.roles, start=1):
                ns = f"so{role}{self.tag}"[:15]
                _ip("netns", "add", ns)
                self.made.append(ns)
                _ip("-n", ns, "link", "set", "lo", "up")
                port = f"v{role}{self.tag}"[:15]
                _ip("link", "add", port, "netns", hub, "type", "veth", "peer", "name", "eth0", "netns", ns)
                _ip("-n", hub, "link", "set", port, "master", "br0", "up")
                _ip("-n", ns, "addr", "add", f"{net}.{n}/24", "dev", "eth0")
                _ip("-n", ns, "link", "set", "eth0", "up")
                self.names[role], self.addrs[role] = ns, f"{net}.{n}"
            root, port = f"sor{self.tag}"[:15], f"vr{self.tag}"[:15]
            _ip("link", "add", root, "type", "veth", "peer", "name", port, "netns", hub)
            self.links.append(root)
            _ip("-n", hub, "link", "set", port, "master", "br0", "up")
            _ip("addr", "add", f"{net}.254/24", "dev", root)
            _ip("link", "set", root, "up")
            self.addrs["root"] = f"{net}.254"
        except BaseException:
            self.__exit__()
            raise
        return self

    def prefix(self, role: str) -> list[str]:
        """The command prefix that runs a program on `role`'s host."""
        return ["ip", "netns", "exec", self.names[role]]

    def __exit__(self, *exc: object) -> None:
        for link in self.links:
            subprocess.run(["ip", "link", "del", link], capture_output=True, timeout=30)
        for ns in reversed(self.made):
            subprocess.run(["ip", "netns", "del", ns], capture_output=True, timeout=30)
        self.made.clear()
        self.links.clear()
