"""MRCP figures are legible: a real size, axes with ticks and labels, one legend naming every
symbol, the base and start markers of the harvesting plots, no empty grid cells; the
event-vs-time figure has a title and plain-number ticks on its log axis."""

from __future__ import annotations

from pathlib import Path

import matplotlib.image
import pandas as pd
import pytest
from matplotlib.figure import Figure

import analysis.plots
import analysis.plots_mrcp
from analysis.plots_mrcp import plot_event_vs_time, plot_mrcp_trajectories
from models.mission import load_mission
from models.mrcp import run_mrcp
from policies.crh import Crh

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"
KEYS = ["base", "target, collected", "target, not collected", "agent 0", "agent 1", "start"]


@pytest.fixture(scope="module")
def result():
    return run_mrcp(load_mission(EXAMPLES / "mrcp-random.toml"), Crh(lookahead=1))


def test_one_run_is_legible(result, drawn, tmp_path):
    """``edmas simulate``'s figure: at least the harvesting plots' 720 px, ticks, labels, a
    legend of every symbol, a title with the name and total reward."""
    plot_mrcp_trajectories([(result, "mrcp-random")], tmp_path / "m.png", columns=1)
    height, width, _ = matplotlib.image.imread(tmp_path / "m.png").shape
    assert width >= 720 and height >= 600
    (ax,) = drawn[0].axes
    assert (ax.get_xlabel(), ax.get_ylabel()) == ("x", "y")
    assert all(any(t.get_text() for t in labels)
               for labels in (ax.get_xticklabels(), ax.get_yticklabels()))
    (legend,) = drawn[0].legends
    assert [t.get_text() for t in legend.get_texts()] == KEYS
    reward = result.summary["total_reward"]
    assert ax.get_title() == f"mrcp-random\ntotal reward {reward:.2f}"


def test_base_and_start_markers_match_the_harvesting_plots(result):
    """Base: a square; each start: a triangle above the base, both above the paths."""
    ax = Figure().add_subplot()
    analysis.plots_mrcp.draw_mrcp(ax, result)
    lines = ax.get_lines()
    base = next(line for line in lines if line.get_label() == "base")
    starts = [line for line in lines if line.get_marker() == "^"]
    paths = [line for line in lines if line.get_label().startswith("agent")]
    assert base.get_marker() == "s" and len(starts) == len(paths) == 2
    assert all(s.get_zorder() > base.get_zorder() > p.get_zorder() for s in starts for p in paths)


def test_a_failed_agent_s_path_ends_in_a_cross_named_in_the_legend(drawn, tmp_path):
    from models.mission import mission_from_dict
    from models.mrcp_spec import mrcp_to_dict

    data = mrcp_to_dict(load_mission(EXAMPLES / "mrcp-random.toml"))
    data["agents"][0]["fails"] = 40.0
    failed = run_mrcp(mission_from_dict(data), Crh(lookahead=1))
    plot_mrcp_trajectories([(failed, "failing")], tmp_path / "f.png", columns=1)
    (ax,) = drawn[0].axes
    (cross,) = [line for line in ax.get_lines() if line.get_label() == "failure"]
    end = failed.paths[0][-1, 1:]
    assert cross.get_marker() == "x" and tuple(cross.get_xydata()[0]) == tuple(end)
    assert cross.get_color() == next(line for line in ax.get_lines() if line.get_label() == "agent 0").get_color()
    legend = drawn[0].legends[0]
    (key,) = [h for h, t in zip(legend.legend_handles, legend.get_texts()) if t.get_text() == "failure"]
    assert key.get_marker() == "x" and key.get_color() == analysis.plots.AGENT_COLOR  # neutral, as "start"


def test_a_given_title_gets_the_reward_below_it(result):
    ax = Figure().add_subplot()
    analysis.plots_mrcp.draw_mrcp(ax, result, "mission 1, original")
    assert ax.get_title() == f"mission 1, original\ntotal reward {result.summary['total_reward']:.2f}"


@pytest.mark.parametrize(("runs", "grid"), [(3, (1, 3)), (5, (2, 3))])
def test_grid_fits_the_runs_with_one_legend(runs, grid, result, drawn, tmp_path):
    """With the default four columns, 3 runs (table-2.1 --quick) take one row of 3 (no blank
    quarter), 5 two rows of 3; every panel is drawn, one shared legend and none in the panels."""
    plot_mrcp_trajectories([(result, f"run {k}") for k in range(runs)], tmp_path / "g.png")
    fig = drawn[0]
    assert len(fig.axes) == runs
    assert {ax.get_subplotspec().get_geometry()[:2] for ax in fig.axes} == {grid}
    assert all(ax.get_lines() and ax.get_legend() is None for ax in fig.axes)
    assert len(fig.legends) == 1
    height, width, _ = matplotlib.image.imread(tmp_path / "g.png").shape
    assert width >= grid[1] * 300 and height >= grid[0] * 300


@pytest.mark.parametrize("decisions", [[26, 22, 900, 170, 47], [26, 22, 170, 47, 30]])
def test_event_vs_time_has_a_title_and_plain_log_ticks(decisions, drawn, tmp_path):
    """The decisions axis (log) is labelled in plain numbers (``60``, not ``6 x 10^1``)."""
    modes = ["event", "event h=H", "time P=1", "time P=5", "time P=20"]
    table = pd.DataFrame({"mission": 1, "mode": modes, "decisions": decisions,
                          "total_reward": [33.1, 33.1, 33.0, 32.9, 31.9]})
    plot_event_vs_time(table, tmp_path / "e.png")
    fig = drawn[0]
    assert fig.get_suptitle()
    axis = fig.axes[0].yaxis
    texts = [t.get_text() for t in axis.get_majorticklabels() + axis.get_minorticklabels()]
    shown = [text for text in texts if text]
    assert len(shown) >= 2
    assert all(text.isdigit() for text in shown), shown


def test_twelve_agents_have_twelve_distinct_path_styles():
    """tab10 has 10 colours: from the eleventh agent on the line style changes too, so that no
    two paths (and legend keys) look alike."""
    from dataclasses import replace

    mission = load_mission(EXAMPLES / "mrcp-random.toml")
    mission = replace(mission, agents=mission.agents[:1] * 12, targets=mission.targets[:2],
                      arrivals=None)  # two targets: the joint headings stay few
    ax = Figure().add_subplot()
    analysis.plots_mrcp.draw_mrcp(ax, run_mrcp(mission, Crh(lookahead=1)))
    paths = [line for line in ax.get_lines() if line.get_label().startswith("agent")]
    assert len(paths) == 12
    assert len({(line.get_color(), line.get_linestyle()) for line in paths}) == 12
