"""Figures take a mission's name as plain text: a name that reads as matplotlib math text (a
``$`` pair, a TeX command) is drawn as written, never parsed (it raised a parse error)."""

from __future__ import annotations

import warnings
from dataclasses import replace
from pathlib import Path

import matplotlib.image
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
    history = pd.DataFrame({"iteration": [0, 1], "J": [1.0, 0.5], "J1": [0.6, 0.4],
                            "J2": [0.5, 0.3]})
    plot_convergence(history, tmp_path / "c.png", title=name)
    assert all((tmp_path / f).stat().st_size > 0 for f in ("t.png", "q.png", "c.png"))


@pytest.mark.parametrize("name", ["\u65e5\u672c \u0001 mission"])
def test_a_name_with_characters_the_font_lacks_draws_without_warnings(name, tmp_path):
    """CJK and control characters are boxes in the title, without matplotlib's warning per
    character on stderr (a successful simulate printed them)."""
    result = simulate(replace(load_mission(EXAMPLES / "case-i.toml"), name=name), seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_trajectories(result, tmp_path / "t.png")
    assert (tmp_path / "t.png").stat().st_size > 0


@pytest.mark.parametrize("name", NAMES)
def test_mrcp_figures_draw_a_math_like_name_as_text(name, tmp_path):
    mission = replace(load_mission(EXAMPLES / "mrcp-random.toml"), name=name)
    result = run_mrcp(mission, Crh(lookahead=1))
    plot_mrcp_trajectories([(result, name)], tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 0
    ax = Figure().add_subplot()
    draw_mrcp(ax, result)
    assert ax.get_title().splitlines()[0] == name


def test_starts_and_base_are_drawn_above_the_paths(drawn, tmp_path):
    """case-ii's agents start at the base: the paths passing there hid the base and the first
    agent's start; the base and the starts lie above every path, the starts above the base."""
    result = simulate(load_mission(EXAMPLES / "case-ii.toml"), seed=0)
    plot_trajectories(result, tmp_path / "t.png")
    (ax,) = drawn[0].axes
    lines = ax.get_lines()
    base = next(line for line in lines if line.get_label() == "base")
    starts = [line for line in lines if line.get_marker() == "^"]
    paths = [line for line in lines if line.get_label().startswith("agent")]
    assert len(starts) == len(paths) == 2 and base.get_marker() == "s"
    assert all(s.get_zorder() > base.get_zorder() > p.get_zorder() for s in starts for p in paths)
    assert base.get_markersize() > max(s.get_markersize() for s in starts)  # its rim shows
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert {"base", "agent 0", "agent 1", "start"} <= set(labels)


def test_convergence_has_integer_iteration_ticks(drawn, tmp_path):
    history = pd.DataFrame({"iteration": range(5), "J": [0.4, 0.3, 0.28, 0.27, 0.24],
                            "J1": [0.15] * 5, "J2": [0.2] * 5})
    plot_convergence(history, tmp_path / "c.png", title="case-i")
    (ax,) = drawn[0].axes
    low, high = ax.get_xlim()
    ticks = [t for t in ax.get_xticks() if low <= t <= high]
    assert ticks == [0, 1, 2, 3, 4]
    assert matplotlib.image.imread(tmp_path / "c.png").shape[1] >= 720


@pytest.mark.parametrize("agents, keys", [(12, 12), (100, 1)])
def test_many_agents_share_one_legend_entry_and_the_axes_keep_their_size(agents, keys, drawn, tmp_path):
    """Up to MAX_LEGEND_AGENTS agents the legend names each; 100 names squeezed the axes to
    nothing (matplotlib warned that constrained_layout was not applied), so past it one entry
    stands for them all, and the trajectories keep a real plotting area."""
    mission = load_mission(EXAMPLES / "case-i.toml")
    mission = replace(mission, agents=mission.agents[:1] * agents)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        plot_trajectories(simulate(mission, seed=0), tmp_path / "t.png")
    (ax,) = drawn[0].axes
    labels = [t.get_text() for t in ax.get_legend().get_texts()]
    assert len([label for label in labels if label.startswith("agent")]) == keys
    width = ax.get_position().width * drawn[0].get_figwidth()
    assert width > 2.5  # inches, of the 6-inch figure
