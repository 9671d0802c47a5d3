"""Compare two ``edmas reproduce`` output directories CSV by CSV: for each file, the largest
relative difference over its numeric columns (wall-time columns aside) and the column where
it is, and any text column that differs. What a change did to the published numbers.

    python benchmarks/compare_results.py OLD_DIR NEW_DIR
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np
import pandas as pd

TIMING = ("wall", "runtime")  # columns whose name holds one of these are machine time


def largest_difference(old: pd.DataFrame, new: pd.DataFrame) -> tuple[float, str, list[str]]:
    """(largest relative difference, its column, the text columns that differ)."""
    worst, where, text = 0.0, "", []
    for column in old.columns:
        if any(word in column for word in TIMING):
            continue
        a, b = old[column], new[column]
        if pd.api.types.is_numeric_dtype(a) and pd.api.types.is_numeric_dtype(b):
            u, v = a.to_numpy(float), b.to_numpy(float)
            same = (u == v) | (np.isnan(u) & np.isnan(v))
            scale = np.maximum(np.maximum(np.abs(u), np.abs(v)), 1e-300)
            rel = np.where(same, 0.0, np.abs(u - v) / scale)
            if rel.size and np.nanmax(rel) > worst:
                worst, where = float(np.nanmax(rel)), column
        elif not (a.isna() & b.isna() | (a.astype(str) == b.astype(str))).all():  # NaN != NaN
            text.append(column)
    return worst, where, text


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("old", type=Path)
    parser.add_argument("new", type=Path)
    args = parser.parse_args(argv)
    old, new = ({p.name for p in d.glob("*.csv")} for d in (args.old, args.new))
    for name in sorted(old ^ new):
        print(f"{name:28s} only in {args.old if name in old else args.new}")
    for name in sorted(old & new):
        a, b = pd.read_csv(args.old / name), pd.read_csv(args.new / name)
        if list(a.columns) != list(b.columns) or a.shape != b.shape:
            print(f"{name:28s} columns or shape differ: {a.shape} {b.shape}")
            continue
        worst, where, text = largest_difference(a, b)
        note = "identical" if worst == 0.0 else f"largest relative difference {worst:.2e} ({where})"
        print(f"{name:28s} {note}" + (f"; text differs in {', '.join(text)}" if text else ""))
    return 0


if __name__ == "__main__":
    sys.exit(main())
