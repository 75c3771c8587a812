"""Shared fixtures: the shipped mission files and cached offline runs of them."""
from __future__ import annotations

import functools
from pathlib import Path

import pytest

from sling_ros.core.config import load_mission
from sling_ros.core.simulate import simulate

ROOT = Path(__file__).resolve().parents[1]
CONFIG = ROOT / "config"
SHIPPED = tuple(sorted(p.stem for p in CONFIG.glob("*.yaml")))  # the shipped missions


def mission(name: str, **overrides):
    return load_mission(CONFIG / f"{name}.yaml", overrides)


@functools.lru_cache(maxsize=None)
def closed_loop(name: str, extend: float = 0.0, **overrides):
    """One offline run per (case, extend, overrides) for the whole session."""
    return simulate(mission(name, **overrides), extend=extend)


@pytest.fixture(scope="session")
def fig2_run():
    return closed_loop("paper_fig2", 4400.0)  # Fig. 2 shows the libration to ~6000 s
