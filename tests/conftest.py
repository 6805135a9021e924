"""Shared fixtures: scenario runs are cached per session (each full run costs seconds)."""
from __future__ import annotations

import functools
from pathlib import Path
from typing import Any

import pytest
from procs import Procs

from configs.scenario import Scenario, load_scenario
from standoff.metrics import summarize
from standoff.runner import run_scenario
from standoff.trace import Trace

CONFIGS = Path(__file__).resolve().parent.parent / "configs"


@functools.lru_cache(maxsize=None)
def scenario(name: str, law: str | None = None, target_filter: str | None = None,
             wind_compensation: bool | None = None) -> Scenario:
    sc = load_scenario(CONFIGS / f"{name}.toml")
    sc = sc.with_law(law) if law else sc
    sc = sc.with_wind_compensation(wind_compensation) if wind_compensation is not None else sc
    return sc.with_filter(target_filter) if target_filter else sc


@functools.lru_cache(maxsize=None)
def run(name: str, law: str | None = None, target_filter: str | None = None,
        wind_compensation: bool | None = None) -> tuple[Trace, dict[str, Any]]:
    sc = scenario(name, law, target_filter, wind_compensation)
    tr = run_scenario(sc)
    return tr, summarize(sc, tr)


@pytest.fixture
def configs_dir() -> Path:
    return CONFIGS


@pytest.fixture
def procs(tmp_path: Path):
    """Processes a test starts; all stopped (process groups, SIGINT then SIGKILL) even when it fails."""
    p = Procs(tmp_path / "logs")
    yield p
    p.close()
