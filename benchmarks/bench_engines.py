"""Event-driven against time-driven on one mission, measured side by side in one run.

For the mission (default: examples/case-iii.toml) find the largest dt in a 1-2-5 sequence at
which the time-driven J is within ``--tolerance`` (relative) of the event-driven J, then time
both engines alternately ``--repeats`` times and report medians, their ratio, and the event
engine's events per second. Run on demand:

    python benchmarks/bench_engines.py [MISSION.toml] [--tolerance 1e-4] [--repeats 5]
"""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))

from models.mission import load_mission  # noqa: E402
from models.simulate import simulate  # noqa: E402


def _timed(mission, **kwargs) -> tuple[float, dict]:
    start = time.perf_counter()
    result = simulate(mission, plot_samples=0, **kwargs)
    return time.perf_counter() - start, result.summary


def main(argv: list[str] | None = None) -> int:
    root = Path(__file__).resolve().parents[1]
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("mission", nargs="?", default=str(root / "examples" / "case-iii.toml"))
    parser.add_argument("--tolerance", type=float, default=1e-4)
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args(argv)
    mission = load_mission(args.mission)

    _, event = _timed(mission)
    J = event["J"]
    print(f"mission {mission.name}: event-driven J = {J:.10f}, {event['events_total']} events")
    dt = None
    for candidate in (0.1, 0.05, 0.02, 0.01, 0.005, 0.002, 0.001, 0.0005, 0.0002, 0.0001):
        _, summary = _timed(mission, engine="time", dt=candidate)
        err = abs(summary["J"] - J) / abs(J)
        print(f"  time-driven dt = {candidate:<7g} J = {summary['J']:.10f}  relative error {err:.2e}")
        if err <= args.tolerance:
            dt = candidate
            break
    if dt is None:
        print("no dt in the sequence reached the tolerance")
        return 1

    event_times, time_times = [], []
    for _ in range(args.repeats):  # alternate so that machine noise hits both alike
        event_times.append(_timed(mission)[0])
        time_times.append(_timed(mission, engine="time", dt=dt)[0])
    te, tt = statistics.median(event_times), statistics.median(time_times)
    print(f"event-driven: median {te:.4f} s over {args.repeats} runs ({event['events_total'] / te:,.0f} events/s)")
    print(f"time-driven (dt = {dt:g}): median {tt:.4f} s over {args.repeats} runs")
    print(f"speed-up (time / event): {tt / te:.1f}x")
    return 0


if __name__ == "__main__":
    sys.exit(main())
