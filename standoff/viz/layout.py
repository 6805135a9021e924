"""The Foxglove layout that opens any standoff recording or live run (configs/foxglove/standoff.json).

Built with foxglove-sdk's programmatic layouts, from the topic names of `derive`, so the
two cannot drift apart (a test regenerates the committed file and compares).
Regenerate: `python -m standoff.viz.layout > configs/foxglove/standoff.json`.
"""
from __future__ import annotations

import sys
from typing import Sequence

import foxglove.layouts as L

from standoff.viz.derive import TOPIC_LOG, TOPIC_SCENE, plot_topic

SERIES_COLORS = ["#1f77b4", "#ff7f0e", "#2ca02c", "#9467bd"]
LIGHT_COLORS = ["#aec7e8", "#ffbb78", "#98df8a", "#c5b0d5"]  # a second series of the same UAVs in one plot
DARK_COLORS = ["#17415f", "#8c4504", "#175e17", "#4b3566"]  # ... and a third


def _series(uavs: Sequence[int], field: str, label: str, colors: Sequence[str] = SERIES_COLORS) -> list[L.PlotSeries]:
    return [L.PlotSeries(value=f"{plot_topic(u)}.{field}", label=f"UAV {u} {label}", enabled=True,
                         color=colors[n % len(colors)]) for n, u in enumerate(uavs)]


def build_layout(uavs: Sequence[int] = (1, 2)) -> L.Layout:
    scene = L.ThreeDeePanel(title="Scene (top view, follows the target)", config=L.ThreeDeeConfig(
        topics={TOPIC_SCENE: L.BaseRendererSceneUpdateTopicSettings(visible=True)},
        fixed_frame="world", follow_tf="target", follow_mode="follow-position",
        camera_state=L.ThreeDeeCameraState(perspective=False, distance=1400.0, phi=0.0, theta_offset=0.0),
    ))
    range_plot = L.PlotPanel(title="Range error r - R [m]", config=L.PlotConfig(
        paths=_series(uavs, "range_error", "r - R"), show_legend=True, y_axis_label="m"))
    phase_plot = L.PlotPanel(title="Wrapped phase error [deg]", config=L.PlotConfig(
        paths=_series(uavs[:1], "phase_error_deg", "phase error"), show_legend=True, y_axis_label="deg"))
    cmd_plot = L.PlotPanel(title="Commanded speed [m/s]", config=L.PlotConfig(
        paths=_series(uavs, "cmd_speed", "speed"), show_legend=True, y_axis_label="m/s"))
    timing_plot = L.PlotPanel(title="Timing health [ms]: loop period, peer tuple age", config=L.PlotConfig(
        paths=_series(uavs, "period_ms", "period") + _series(uavs, "tuple_age_ms", "tuple age", LIGHT_COLORS), show_legend=True,
        y_axis_label="ms"))
    autopilot_plot = L.PlotPanel(title="Flight controller: airspeed vs ground speed [m/s], bank [deg]", config=L.PlotConfig(
        paths=_series(uavs, "airspeed", "airspeed") + _series(uavs, "groundspeed", "ground speed", LIGHT_COLORS)
        + _series(uavs, "roll_deg", "bank", DARK_COLORS), show_legend=True))
    wind_plot = L.PlotPanel(title="Wind [m/s]: at the UAV (flight controller / truth), the agent's estimate, its error",
                            config=L.PlotConfig(paths=_series(uavs, "wind_speed", "wind") + _series(
                                uavs, "wind_estimate_speed", "estimate", LIGHT_COLORS) + _series(
                                uavs, "wind_estimate_error", "estimate error", DARK_COLORS), show_legend=True,
                                y_axis_label="m/s"))
    roles = L.StateTransitionsPanel(title="Roles, modes and LOS", config=L.StateTransitionsConfig(
        paths=[L.StateTransitionsSeries(value=f"{plot_topic(u)}.{f}", label=f"UAV {u} {f}", enabled=True)
               for u in uavs for f in ("role", "mode", "visible")], show_legend=True))
    events = L.LogPanel(title="Events", config=L.LogConfig(topic_to_render=TOPIC_LOG, min_log_level=1))
    right = L.SplitContainer(direction="column", items=[
        L.SplitItem(content=range_plot), L.SplitItem(content=phase_plot), L.SplitItem(content=cmd_plot),
        L.SplitItem(content=timing_plot), L.SplitItem(content=autopilot_plot), L.SplitItem(content=wind_plot),
        L.SplitItem(proportion=1.3, content=roles), L.SplitItem(content=events)])
    return L.Layout(content=L.SplitContainer(direction="row", items=[
        L.SplitItem(proportion=1.4, content=scene), L.SplitItem(content=right)]))


def layout_json(uavs: Sequence[int] = (1, 2)) -> str:
    return build_layout(uavs).to_json() + "\n"


if __name__ == "__main__":
    sys.stdout.write(layout_json())
