"""Foxglove well-known messages as plain JSON dicts (the official JSON Schemas, every listed field present).

Pure builders, no I/O: the recorder, the live server and the tests share them. Foxglove's
3-D panel is right-handed with z up; our world frame (x east, y north) maps onto it as is,
with everything drawn in the ground plane (the LOS test is 2-D, SPEC sect. 1).
"""
from __future__ import annotations

import json
import math
from functools import lru_cache
from importlib import resources
from typing import Any, Sequence

Doc = dict[str, Any]
SCENE, TRANSFORMS, LOG = "foxglove.SceneUpdate", "foxglove.FrameTransforms", "foxglove.Log"
DEBUG, INFO, WARNING, ERROR = 1, 2, 3, 4  # foxglove.LogLevel
LINE_STRIP, LINE_LOOP, LINE_LIST = 0, 1, 2  # foxglove.LineType


@lru_cache(maxsize=None)
def official_schema(name: str) -> Doc:
    """The official JSON Schema of a Foxglove message (shipped in standoff/viz/schemas, MIT)."""
    text = resources.files("standoff.viz").joinpath("schemas", f"{name}.json").read_text()
    return json.loads(text)


def stamp(ns: int) -> Doc:
    """foxglove time {sec, nsec} from integer nanoseconds."""
    return {"sec": ns // 1_000_000_000, "nsec": ns % 1_000_000_000}


def vec(x: float, y: float, z: float = 0.0) -> Doc:
    return {"x": float(x), "y": float(y), "z": float(z)}


def yaw_quat(yaw: float) -> Doc:
    """Rotation about +z by `yaw` [rad, CCW from +x] as a unit quaternion."""
    return {"x": 0.0, "y": 0.0, "z": math.sin(yaw / 2), "w": math.cos(yaw / 2)}


def pose(x: float = 0.0, y: float = 0.0, z: float = 0.0, yaw: float = 0.0) -> Doc:
    return {"position": vec(x, y, z), "orientation": yaw_quat(yaw)}


def color(r: float, g: float, b: float, a: float = 1.0) -> Doc:
    return {"r": r, "g": g, "b": b, "a": a}


ZERO_DURATION = {"sec": 0, "nsec": 0}


def entity(ns: int, frame: str, eid: str, **primitives: list[Doc]) -> Doc:
    """A SceneEntity; `primitives` fills any of arrows, cubes, spheres, cylinders, lines, texts (the rest empty)."""
    e: Doc = {"timestamp": stamp(ns), "frame_id": frame, "id": eid, "lifetime": ZERO_DURATION, "frame_locked": True,
              "metadata": [], "arrows": [], "cubes": [], "spheres": [], "cylinders": [], "lines": [], "triangles": [],
              "texts": [], "models": []}
    for kind, items in primitives.items():
        if kind not in e or not isinstance(e[kind], list):
            raise ValueError(f"SceneEntity has no primitive list {kind!r}")
        e[kind] = items
    return e


def arrow(length: float, diameter: float, c: Doc, at: Doc | None = None) -> Doc:
    return {"pose": at or pose(), "shaft_length": 0.7 * length, "shaft_diameter": diameter,
            "head_length": 0.3 * length, "head_diameter": 2.5 * diameter, "color": c}


def sphere(diameter: float, c: Doc, at: Doc | None = None) -> Doc:
    return {"pose": at or pose(), "size": vec(diameter, diameter, diameter), "color": c}


def cylinder(x: float, y: float, radius: float, height: float, c: Doc) -> Doc:
    return {"pose": pose(x, y, height / 2), "size": vec(2 * radius, 2 * radius, height),
            "bottom_scale": 1.0, "top_scale": 1.0, "color": c}


def line(points: Sequence[tuple[float, float, float]], c: Doc, thickness: float = 2.0, kind: int = LINE_STRIP) -> Doc:
    """A line in pixels (scale invariant), so it reads at any zoom."""
    return {"type": kind, "pose": pose(), "thickness": thickness, "scale_invariant": True,
            "points": [vec(*p) for p in points], "color": c, "colors": [], "indices": []}


def text(s: str, c: Doc, at: Doc | None = None, size: float = 14.0) -> Doc:
    return {"pose": at or pose(), "billboard": True, "font_size": size, "scale_invariant": True, "color": c, "text": s}


def scene_update(entities: list[Doc]) -> Doc:
    return {"deletions": [], "entities": entities}


def frame_transform(ns: int, parent: str, child: str, x: float, y: float, yaw: float) -> Doc:
    return {"timestamp": stamp(ns), "parent_frame_id": parent, "child_frame_id": child,
            "translation": vec(x, y), "rotation": yaw_quat(yaw)}


def log_entry(ns: int, level: int, message: str, name: str) -> Doc:
    return {"timestamp": stamp(ns), "level": level, "message": message, "name": name, "file": "", "line": 0}
