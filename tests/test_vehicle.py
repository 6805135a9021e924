"""The vehicle enforces the airframe limits whatever it is commanded (property-based)."""
from __future__ import annotations

import math

import numpy as np
from hypothesis import given, settings
from hypothesis import strategies as st

from agents.guidance.params import Limits
from simworld.vehicle import VehicleState, step_vehicle

LIM = Limits()
DT = 0.05
cmd = st.one_of(st.floats(allow_nan=True, allow_infinity=True, width=64), st.floats(-1e3, 1e3))


@settings(max_examples=300, deadline=None)
@given(v0=st.floats(LIM.v_min, LIM.v_max), psi=st.floats(-math.pi, math.pi), speeds=st.lists(cmd, min_size=1, max_size=20),
       rates=st.lists(cmd, min_size=1, max_size=20))
def test_limits_never_exceeded(v0: float, psi: float, speeds: list[float], rates: list[float]) -> None:
    s = VehicleState(np.zeros(2), np.array(psi), np.array(v0), np.array(0.0))
    for v_cmd, w_cmd in zip(speeds, rates):
        n = step_vehicle(s, np.array(v_cmd), np.array(w_cmd), LIM, DT)
        assert LIM.v_min - 1e-12 <= float(n.speed) <= LIM.v_max + 1e-12
        assert abs(float(n.speed - s.speed)) <= LIM.a_max * DT + 1e-12
        assert abs(float(n.yaw_rate)) <= LIM.omega_max + 1e-15
        step = float(np.hypot(*(n.position - s.position)))
        assert step <= max(float(s.speed), float(n.speed)) * DT + 1e-9
        assert np.all(np.isfinite(n.position)) and -math.pi < float(n.heading) <= math.pi
        s = n


def test_constant_turn_is_an_exact_arc() -> None:
    # 72 s at 5 deg/s is a full circle: the vehicle returns to its start.
    s = VehicleState(np.zeros(2), np.array(0.0), np.array(15.0), np.array(0.0))
    for _ in range(int(72 / DT)):
        s = step_vehicle(s, np.array(15.0), np.array(LIM.omega_max), LIM, DT)
    assert float(np.hypot(*s.position)) < 1e-6
