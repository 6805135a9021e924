"""Estimation: the target (a constant-velocity Kalman filter per agent, fused with peers by covariance
intersection) and the wind (ground minus air velocity, low-pass filtered)."""
from agents.estimation.cv import FilterParams, cv_predict, initial_state, kf_update_position, position_sigma
from agents.estimation.fusion import covariance_intersection, pack_cov, unpack_cov
from agents.estimation.tracker import FilteredTarget
from agents.estimation.wind import wind_measurement, wind_update

__all__ = ["FilterParams", "cv_predict", "initial_state", "kf_update_position", "position_sigma",
           "covariance_intersection", "pack_cov", "unpack_cov", "FilteredTarget", "wind_measurement", "wind_update"]
