"""Figures take a mission's name as plain text: a name that reads as matplotlib math text (a
``$`` pair, a TeX command) is drawn as written, never parsed (it raised a parse error)."""

from __future__ import annotations

from dataclasses import replace
from pathlib import Path

import pandas as pd
import pytest
from matplotlib.figure import Figure

from analysis.plots import plot_convergence, plot_queues, plot_trajectories
from analysis.plots_mrcp import draw_mrcp, plot_mrcp_trajectories
from models.mission import load_mission
from models.mrcp import run_mrcp
from models.simulate import simulate
from policies.crh import Crh

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
NAMES = ("profit $\\frac{a}$ end", "a $\\undefinedcmd$ b")


@pytest.mark.parametrize("name", NAMES)
def test_harvesting_figures_draw_a_math_like_name_as_text(name, tmp_path):
    result = simulate(replace(load_mission(EXAMPLES / "case-i.toml"), name=name), seed=0)
    plot_trajectories(result, tmp_path / "t.png")
    plot_queues(result, tmp_path / "q.png")
    plot_convergence(pd.DataFrame({"iteration": [0, 1], "J": [1.0, 0.5], "J1": [0.6, 0.4], "J2": [0.5, 0.3]}), tmp_path / "c.png", title=name)
    assert all((tmp_path / f).stat().st_size > 0 for f in ("t.png", "q.png", "c.png"))


@pytest.mark.parametrize("name", NAMES)
def test_mrcp_figures_draw_a_math_like_name_as_text(name, tmp_path):
    result = run_mrcp(replace(load_mission(EXAMPLES / "mrcp-random.toml"), name=name), Crh(lookahead=1))
    plot_mrcp_trajectories([(result, name)], tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 0
    ax = Figure().add_subplot()
    draw_mrcp(ax, result)
    assert ax.get_title() == name
