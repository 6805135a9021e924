"""Frame conversions at the MAVLink boundary, done once there and nowhere else.

Our world frame is ENU: x east, y north, z up [m]; headings CCW from east [rad].
MAVLink's local frame is NED: x north, y east, z down [m]; yaw CW from north [rad].
Geodetic positions are WGS-84 latitude/longitude [deg] and altitude [m]; a configured
origin ties the local frames to the globe (exact ECEF round trip, no flat-earth shortcut).
"""
from __future__ import annotations

import math
from dataclasses import dataclass

WGS84_A = 6378137.0  # [m] semi-major axis
WGS84_F = 1.0 / 298.257223563
WGS84_E2 = WGS84_F * (2.0 - WGS84_F)


def enu_to_ned(x: float, y: float, z: float) -> tuple[float, float, float]:
    """(east, north, up) -> (north, east, down) [m]; the same map for velocities [m/s]."""
    return y, x, -z


def ned_to_enu(n: float, e: float, d: float) -> tuple[float, float, float]:
    return e, n, -d


def heading_to_yaw(heading: float) -> float:
    """ENU heading [rad, CCW from east] -> NED yaw [rad, CW from north], wrapped to [-pi, pi)."""
    return (math.pi / 2 - heading + math.pi) % (2 * math.pi) - math.pi


def yaw_to_heading(yaw: float) -> float:
    """NED yaw -> ENU heading, wrapped to [-pi, pi)."""
    return (math.pi / 2 - yaw + math.pi) % (2 * math.pi) - math.pi


def yaw_rate_enu_to_ned(rate: float) -> float:
    """CCW-about-up [rad/s] -> CW-about-down: the same physical turn has the opposite sign."""
    return -rate


yaw_rate_ned_to_enu = yaw_rate_enu_to_ned


@dataclass(frozen=True)
class GeoOrigin:
    lat: float  # [deg]
    lon: float  # [deg]
    alt: float  # [m] WGS-84 altitude of the local frame's origin

    def _ecef(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        la, lo = math.radians(lat), math.radians(lon)
        n = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(la) ** 2)
        return ((n + alt) * math.cos(la) * math.cos(lo), (n + alt) * math.cos(la) * math.sin(lo),
                (n * (1.0 - WGS84_E2) + alt) * math.sin(la))

    def to_local(self, lat: float, lon: float, alt: float) -> tuple[float, float, float]:
        """Geodetic -> local ENU (east, north, up) [m] around the origin."""
        x0, y0, z0 = self._ecef(self.lat, self.lon, self.alt)
        x, y, z = self._ecef(lat, lon, alt)
        dx, dy, dz = x - x0, y - y0, z - z0
        la, lo = math.radians(self.lat), math.radians(self.lon)
        e = -math.sin(lo) * dx + math.cos(lo) * dy
        n = -math.sin(la) * math.cos(lo) * dx - math.sin(la) * math.sin(lo) * dy + math.cos(la) * dz
        u = math.cos(la) * math.cos(lo) * dx + math.cos(la) * math.sin(lo) * dy + math.sin(la) * dz
        return e, n, u

    def to_geodetic(self, e: float, n: float, u: float) -> tuple[float, float, float]:
        """Local ENU [m] -> geodetic (lat [deg], lon [deg], alt [m]); Bowring's iteration, sub-mm."""
        x0, y0, z0 = self._ecef(self.lat, self.lon, self.alt)
        la, lo = math.radians(self.lat), math.radians(self.lon)
        x = x0 - math.sin(lo) * e - math.sin(la) * math.cos(lo) * n + math.cos(la) * math.cos(lo) * u
        y = y0 + math.cos(lo) * e - math.sin(la) * math.sin(lo) * n + math.cos(la) * math.sin(lo) * u
        z = z0 + math.cos(la) * n + math.sin(la) * u
        lon = math.atan2(y, x)
        p = math.hypot(x, y)
        lat = math.atan2(z, p * (1.0 - WGS84_E2))
        for _ in range(6):
            nn = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
            alt = p / math.cos(lat) - nn
            lat = math.atan2(z, p * (1.0 - WGS84_E2 * nn / (nn + alt)))
        nn = WGS84_A / math.sqrt(1.0 - WGS84_E2 * math.sin(lat) ** 2)
        return math.degrees(lat), math.degrees(lon), p / math.cos(lat) - nn
