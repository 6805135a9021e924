"""What both MAVLink ends share: the dialect, the mode and mask constants, signing and its key.

MAVLink 2 with the ardupilotmega dialect (it carries ArduPlane's GUIDED_CHANGE_* commands).
The signing key is 32 bytes, read from a file or from the environment variable
STANDOFF_MAVLINK_KEY (64 hex digits) — never from a scenario config, a log or a recording.
"""
from __future__ import annotations

import hashlib
import os
import time
from pathlib import Path
from typing import Any

os.environ.setdefault("MAVLINK20", "1")  # before pymavlink picks its wire version

from pymavlink.dialects.v20 import ardupilotmega as mav  # noqa: E402

KEY_ENV = "STANDOFF_MAVLINK_KEY"
PLANE_MODE_GUIDED = mav.PLANE_MODE_GUIDED  # ArduPlane custom_mode 15
BASE_MODE = (mav.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED | mav.MAV_MODE_FLAG_SAFETY_ARMED | mav.MAV_MODE_FLAG_GUIDED_ENABLED)
# SET_POSITION_TARGET_LOCAL_NED: use vx, vy, vz and yaw_rate; ignore position, acceleration and yaw
VELOCITY_YAW_RATE_MASK = (mav.POSITION_TARGET_TYPEMASK_X_IGNORE | mav.POSITION_TARGET_TYPEMASK_Y_IGNORE
                          | mav.POSITION_TARGET_TYPEMASK_Z_IGNORE | mav.POSITION_TARGET_TYPEMASK_AX_IGNORE
                          | mav.POSITION_TARGET_TYPEMASK_AY_IGNORE | mav.POSITION_TARGET_TYPEMASK_AZ_IGNORE
                          | mav.POSITION_TARGET_TYPEMASK_YAW_IGNORE)
SIGNING_EPOCH = 1420070400  # [s] MAVLink signing timestamps count 10 us units from 2015-01-01
AUTOPILOT_COMPONENT = mav.MAV_COMP_ID_AUTOPILOT1


class SigningKeyError(ValueError):
    """The signing key is missing or malformed (the message says which and where)."""


def load_key(path: str | None) -> bytes:
    """The 32-byte signing key: from `path` (64 hex digits, or 32 raw bytes), else from $STANDOFF_MAVLINK_KEY."""
    if path:
        try:
            raw = Path(path).read_bytes()
        except OSError as exc:
            raise SigningKeyError(f"MAVLink signing key file {path}: {exc.strerror or exc}") from None
        source = f"key file {path}"
    elif os.environ.get(KEY_ENV):
        raw, source = os.environ[KEY_ENV].encode(), f"${KEY_ENV}"
    else:
        raise SigningKeyError(f"MAVLink signing is on but no key was given: use --mavlink-key FILE or set ${KEY_ENV}")
    text = raw.strip()
    if len(text) == 64:
        try:
            return bytes.fromhex(text.decode("ascii"))
        except (UnicodeDecodeError, ValueError):
            pass
    if len(raw) == 32:
        return raw
    raise SigningKeyError(f"MAVLink signing key from {source} must be 64 hex digits or 32 raw bytes")


def key_id(key: bytes) -> str:
    """A short fingerprint to log instead of the key."""
    return hashlib.sha256(key).hexdigest()[:8]


def enable_signing(m: Any, key: bytes, link_id: int = 0) -> None:
    """Sign outgoing messages and reject unsigned or badly signed incoming ones, on a pymavlink MAVLink object."""
    m.signing.secret_key = key
    m.signing.sign_outgoing = True
    m.signing.allow_unsigned_callback = None
    m.signing.link_id = link_id
    m.signing.timestamp = int((max(time.time(), SIGNING_EPOCH) - SIGNING_EPOCH) * 100_000)


def connect(url: str, timeout: float, source_system: int, source_component: int) -> Any:
    """A pymavlink connection to `url` (udpout:/udpin:/tcp:HOST:PORT); a TCP port is retried until it accepts
    (ArduPilot SITL opens SERIAL1 and 2 only once SERIAL0 has a client)."""
    from pymavlink import mavutil

    if not url.startswith(("udp:", "udpin:", "udpout:", "udpbcast:", "tcp:", "tcpin:", "/")):
        url = f"udpout:{url}"  # a bare HOST:PORT is the world's vehicle, over UDP
    deadline = time.monotonic() + timeout
    while True:
        try:
            return mavutil.mavlink_connection(url, source_system=source_system, source_component=source_component,
                                              dialect="ardupilotmega", autoreconnect=url.startswith("tcp"))
        except OSError as exc:
            if time.monotonic() > deadline:
                raise ConnectionError(f"cannot connect to the MAVLink endpoint {url}: {exc}") from None
            time.sleep(0.5)


def request_intervals(conn: Any, target: int, rates_hz: dict[int, float]) -> None:
    """MAV_CMD_SET_MESSAGE_INTERVAL for each message id (ArduPilot keeps the rates per link)."""
    for msg_id, hz in rates_hz.items():
        conn.mav.command_long_send(target, AUTOPILOT_COMPONENT, mav.MAV_CMD_SET_MESSAGE_INTERVAL, 0,
                                   msg_id, 1e6 / hz, 0, 0, 0, 0, 0)


__all__ = ["connect", "request_intervals", "mav", "KEY_ENV", "PLANE_MODE_GUIDED", "BASE_MODE", "VELOCITY_YAW_RATE_MASK", "AUTOPILOT_COMPONENT",
           "SigningKeyError", "load_key", "key_id", "enable_signing"]
