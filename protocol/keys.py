"""Key expressions, built in one place (ARCHITECTURE.md): prefix `standoff/<run>/`."""
from __future__ import annotations

import re
from dataclasses import dataclass

_RUN = re.compile(r"^[A-Za-z0-9_\-]+$")
_PROCESS = re.compile(r"^[A-Za-z0-9]+$")

# message kind carried by each per-UAV key suffix
UAV_KINDS = ("pose", "sensor", "cmd", "tuple", "target", "status", "vehicle")


@dataclass(frozen=True)
class Keys:
    run: str

    def __post_init__(self) -> None:
        if not _RUN.match(self.run):
            raise ValueError(f"run name {self.run!r} must be letters, digits, '_' or '-' (it is a key chunk)")

    @property
    def prefix(self) -> str:
        return f"standoff/{self.run}"

    @property
    def all(self) -> str:
        return f"{self.prefix}/**"

    @property
    def clock(self) -> str:
        return f"{self.prefix}/world/clock"

    @property
    def truth(self) -> str:
        return f"{self.prefix}/world/truth"

    @property
    def rejected(self) -> str:
        """Where a recording keeps the payloads its recorder refused (a recording's topic, never put on the bus)."""
        return f"{self.prefix}/_rejected"

    @property
    def event(self) -> str:
        return f"{self.prefix}/launch/event"

    def health(self, process: str) -> str:
        if not _PROCESS.match(process):
            raise ValueError(f"process name {process!r} must be letters and digits (a key chunk)")
        return f"{self.prefix}/health/{process}"

    def uav(self, i: int, kind: str) -> str:
        if kind not in UAV_KINDS:
            raise ValueError(f"unknown per-UAV key {kind!r}")
        return f"{self.prefix}/uav/{i}/{kind}"

    def uav_any(self, kind: str) -> str:
        return f"{self.prefix}/uav/*/{kind}"

    def alive(self, role: str) -> str:
        return f"{self.prefix}/alive/{role}"

    def parse(self, key: str) -> tuple[str, int | None]:
        """(kind, uav id or None) of a key under this run; ValueError if it is not one of ours."""
        if not key.startswith(self.prefix + "/"):
            raise ValueError(f"key {key!r} is not under {self.prefix}/")
        rest = key[len(self.prefix) + 1:].split("/")
        if rest == ["world", "clock"]:
            return "clock", None
        if rest == ["world", "truth"]:
            return "truth", None
        if rest == ["launch", "event"]:
            return "event", None
        if len(rest) == 2 and rest[0] == "health" and _PROCESS.match(rest[1]):
            return "health", None
        if len(rest) == 3 and rest[0] == "uav" and rest[1].isdigit() and rest[2] in UAV_KINDS:
            return rest[2], int(rest[1])
        raise ValueError(f"key {key!r} is not a standoff message key")
