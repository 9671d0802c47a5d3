"""Output files: a run's ``events.csv`` / ``summary.json`` / figures, tables, and ``report.md``.

Why one module: the files of a simulation and of an experiment share one exact and deterministic
formatting -- floats by ``repr`` (the shortest text that reads back to the same float), missing
values as empty cells, booleans as ``true``/``false``, JSON with sorted keys; the same rules as
``runs.csv`` of :mod:`analysis.runner` -- so the same inputs give byte-identical files.
"""

from __future__ import annotations

import json
import math
from collections.abc import Mapping, Sequence
from datetime import UTC, datetime
from pathlib import Path
from typing import TYPE_CHECKING, Any

import numpy as np
import pandas as pd

from analysis import edmas_version
from analysis.plots import plot_queues, plot_trajectories

if TYPE_CHECKING:
    from analysis.experiments import Experiment, ExperimentOutput


def write_simulation(result: Any, out_dir: Path) -> None:
    """Write ``events.csv``, ``summary.json``, ``trajectories.png`` and ``queues.png`` of one
    ``models.simulate.RunResult`` into ``out_dir``."""
    write_frame_csv(result.events, out_dir / "events.csv")
    write_json(result.summary, out_dir / "summary.json")
    plot_trajectories(result, out_dir / "trajectories.png")
    plot_queues(result, out_dir / "queues.png")


def write_frame_csv(frame: pd.DataFrame, path: Path) -> None:
    """Write ``frame`` (without its index) as exact, deterministic CSV."""
    path.write_text(format_frame(frame).to_csv(index=False, lineterminator="\n"), encoding="utf-8")


def format_frame(frame: pd.DataFrame) -> pd.DataFrame:
    """``frame`` with every cell turned into its exact CSV text (see the module docstring)."""
    return pd.DataFrame({name: [_cell_text(v) for v in frame[name]] for name in frame.columns},
                        index=frame.index, columns=frame.columns, dtype=object)


def write_json(data: Mapping[str, Any], path: Path) -> None:
    """Write ``data`` as JSON with sorted keys and indent 2, ending with a newline; a number that
    is not finite is written null (JSON has no NaN or Infinity: Python's bare tokens are
    refused by strict parsers)."""
    text = json.dumps(_finite_or_null(data), sort_keys=True, indent=2, allow_nan=False)
    path.write_text(text + "\n", encoding="utf-8")


def _finite_or_null(value: Any) -> Any:
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, Mapping):
        return {key: _finite_or_null(item) for key, item in value.items()}
    if isinstance(value, (list, tuple)):
        return [_finite_or_null(item) for item in value]
    return value


def markdown_table(frame: pd.DataFrame, digits: int = 4) -> str:
    """``frame`` as a GitHub Markdown table; floats to ``digits`` significant digits, or to the
    unit when they have more integer digits than that (a tour of 37705, not 3.77e+04), missing
    values blank. (Used for reading; the CSV next to it holds the exact values.)"""

    def text(value: Any) -> str:
        if _missing(value):
            return ""
        if isinstance(value, float):
            if np.isfinite(value) and abs(value) >= 10.0**digits - 0.5:  # .4g would give 1e+04
                return f"{value:.0f}"
            return f"{value:.{digits}g}"
        return str(value).replace("|", "\\|")

    lines = ["| " + " | ".join(map(str, frame.columns)) + " |",
             "|" + "|".join(" --- " for _ in frame.columns) + "|"]
    for row in frame.itertuples(index=False):
        lines.append("| " + " | ".join(text(v) for v in row) + " |")
    return "\n".join(lines) + "\n"


def write_report(
    out_dir: Path,
    entries: Sequence[tuple[Experiment, ExperimentOutput]],
    command: str,
) -> Path:
    """Write ``out_dir/report.md``: for each experiment its table, links to its Markdown and CSV,
    and its figures embedded, under the run date, the edmas version and the wall times. Returns
    the path."""
    now = datetime.now(UTC).strftime("%Y-%m-%d %H:%M UTC")
    times = [output.wall_time_s for _, output in entries]
    total = f" in {_duration(sum(times))}" if None not in times else ""
    parts = [
        "# edmas reproduction report\n",
        f"edmas {edmas_version()}, run {now} with `{command}`{total}.\n",
        ("Every number in the `edmas` columns is computed by this run, but for the published inputs "
         "an experiment's notes name. Published results appear only as labelled reference columns "
         "whose names start with `thesis_`.\n"),
        "## Contents\n",
        "".join(f"- [{exp.name}](#{_anchor(exp)}): {exp.title}"
                f"{'' if output.wall_time_s is None else f' ({_duration(output.wall_time_s)})'}\n"
                for exp, output in entries),
    ]
    for exp, output in entries:
        parts.append(f"## {exp.name}: {exp.title}\n")
        parts.append(f"Details: [{exp.name}.md]({exp.name}.md) · data: [{exp.name}.csv]"
                     f"({exp.name}.csv)\n")
        parts.extend(f"{note}\n" for note in output.notes)
        if output.report_columns is None:
            parts.append(markdown_table(output.table))
        else:
            parts.append(f"Main columns ({len(output.report_columns)} of {output.table.shape[1]}; "
                         "all of them in the details and the data):\n")
            parts.append(markdown_table(output.table[output.report_columns]))
        parts.extend(f"![{fig}]({fig})\n" for fig in output.figures)
    path = out_dir / "report.md"
    path.write_text("\n".join(parts), encoding="utf-8")
    return path


def _duration(seconds: float) -> str:
    """A wall time as the report prints it: ``42 s``, ``3 min 05 s``."""
    whole = round(seconds)
    return f"{whole} s" if whole < 60 else f"{whole // 60} min {whole % 60:02d} s"


def _anchor(exp: Experiment) -> str:
    """GitHub's heading anchor for ``## name: title``."""
    heading = f"{exp.name}: {exp.title}".lower()
    kept = "".join(c for c in heading if c.isalnum() or c in " -_")
    return kept.replace(" ", "-")


def _cell_text(value: Any) -> str:
    if _missing(value):
        return ""
    if isinstance(value, (bool, np.bool_)):
        return "true" if value else "false"
    if isinstance(value, (float, np.floating)):
        return repr(float(value))
    return str(value)


def _missing(value: Any) -> bool:
    return pd.api.types.is_scalar(value) and bool(pd.isna(value))
