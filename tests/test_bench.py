"""The benchmark's generated configurations (issue 16: 16 agents on a ring graph) are what they claim to be."""
from __future__ import annotations

from pathlib import Path

import pytest

from configs.scenario import load_scenario
from standoff.bench import DEFAULT_RESULTS, _n_uav_text, _with_graph, results_file
from standoff.formations import with_n_uavs

ROOT = Path(__file__).resolve().parents[1]


def test_the_16_agent_bench_config_flies_16_uavs_on_a_ring(tmp_path: Path) -> None:
    sc = load_scenario(ROOT / "configs" / "s3_occlusion.toml")
    cfg = tmp_path / "b.toml"
    cfg.write_text(_with_graph(_n_uav_text(with_n_uavs(sc, 16), sc.text), "ring"))
    b = load_scenario(cfg)
    assert b.uav_ids == tuple(range(1, 17))
    assert b.graph == {i: tuple(sorted({(i - 2) % 16 + 1, i % 16 + 1})) for i in b.uav_ids}  # a ring: its two neighbours
    assert b.obstacles == sc.obstacles and b.target == sc.target


def test_a_bench_config_with_its_own_formation_table_is_refused() -> None:
    with pytest.raises(ValueError, match=r"\[formation\]"):
        _with_graph('[formation]\ngraph = "complete"\n', "ring")


def test_bench_json_alone_leaves_the_committed_results_alone() -> None:
    assert results_file(None, as_json=True) is None  # stdout only
    assert results_file(None, as_json=False) == DEFAULT_RESULTS == Path("docs/BENCHMARKS.md")  # make bench's file
    assert results_file("b.md", as_json=True) == Path("b.md")  # both, when asked
