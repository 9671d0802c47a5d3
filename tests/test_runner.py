"""The replication runner: deterministic rows whatever the scheduling, failures recorded per
replication, rows appended as they finish, and resume without redoing finished work."""

from __future__ import annotations

import concurrent.futures as cf
import csv
import json
import math
import multiprocessing
import os
import re
import signal
import stat
import threading
import time

import numpy as np
import pytest

from analysis.runner import (RunnerError, columns, dask_executor, load_finished,
                             run_replications)

METRICS = ("J", "J1", "J2")


def toy(seed: int) -> dict[str, float]:
    """A picklable replication: seeded random metrics; seeds ending in 3 fail."""
    if seed % 10 == 3:
        raise ValueError(f"bad seed {seed}")
    values = np.random.default_rng(seed).random(len(METRICS))
    return dict(zip(METRICS, map(float, values)))


def without_wall_time(path) -> list[list[str]]:
    with open(path, newline="") as fh:
        rows = list(csv.reader(fh))
    k = rows[0].index("wall_time_s")
    return [row[:k] + row[k + 1:] for row in rows]


def test_serial_and_processes_give_identical_rows(tmp_path):
    seeds = list(range(100, 108))
    serial = run_replications(toy, seeds, tmp_path / "serial.csv", METRICS, jobs=1, progress=False)
    parallel = run_replications(toy, seeds, tmp_path / "parallel.csv", METRICS, jobs=2,
                                progress=False)
    assert without_wall_time(tmp_path / "serial.csv") == without_wall_time(
        tmp_path / "parallel.csv")
    assert list(serial["replication"]) == list(range(8))
    assert list(serial["seed"]) == seeds
    assert serial.drop(columns="wall_time_s").equals(parallel.drop(columns="wall_time_s"))


def test_any_executor_gives_the_same_rows(tmp_path):
    seeds = list(range(5))
    run_replications(toy, seeds, tmp_path / "serial.csv", METRICS, progress=False)
    with cf.ThreadPoolExecutor(max_workers=3) as pool:
        run_replications(toy, seeds, tmp_path / "pool.csv", METRICS, executor=pool, progress=False)
    assert without_wall_time(tmp_path / "serial.csv") == without_wall_time(tmp_path / "pool.csv")


def test_floats_are_written_exactly(tmp_path):
    rows = run_replications(toy, [0], tmp_path / "runs.csv", METRICS, progress=False)
    with open(tmp_path / "runs.csv", newline="") as fh:
        record = next(csv.DictReader(fh))
    assert float(record["J"]) == toy(0)["J"] == rows["J"][0]


def test_a_non_finite_metric_is_an_error_row_naming_it(tmp_path):
    """A mean over the rows would be nan or inf too, and an empty cell means a missing value."""
    rows = run_replications(lambda seed: {"J": 1.0, "J1": [math.nan, math.inf][seed], "J2": 2},
                            [0, 1], tmp_path / "runs.csv", METRICS, progress=False)
    assert list(rows["error"]) == ["ValueError: J1: not a finite number: nan",
                                   "ValueError: J1: not a finite number: inf"]


@pytest.mark.parametrize("cell", ["", "nan", "inf", "-inf", "x"])
def test_resume_redoes_a_row_whose_metric_was_emptied_or_made_non_finite(tmp_path, cell):
    """A row edited by hand (a metric emptied, or nan or inf put in) with no error is neither a
    success nor a failure: it is redone, so that the successes are the rows averaged."""
    out = tmp_path / "runs.csv"
    run_replications(toy, [0, 1, 2], out, METRICS, progress=False)
    lines = out.read_text().splitlines(keepends=True)
    cells = lines[1].split(",")
    cells[2] = cell  # row 0's J
    lines[1] = ",".join(cells)
    out.write_text("".join(lines))
    calls = []

    def counting(seed: int) -> dict[str, float]:
        calls.append(seed)
        return toy(seed)

    rows = run_replications(counting, [0, 1, 2], out, METRICS, progress=False)
    assert calls == [0]
    assert rows["J"][0] == toy(0)["J"] and (rows["error"] == "").all()


def counts(seed: int) -> dict[str, object]:
    """A replication whose metrics are counts of several integer types and one float."""
    if seed == 3:
        raise ValueError("bad seed 3")
    return {"J": seed, "J1": np.int64(10 * seed), "J2": seed / 4}


def test_counts_stay_integers_in_the_file_the_frame_and_a_resume(tmp_path):
    """Counts are written as 2, not 2.0, read back as integers on a resume (rewritten byte for
    byte), and int64 in the frame unless a failed row leaves a gap (then float, as read_csv)."""
    out = tmp_path / "runs.csv"
    rows = run_replications(counts, [1, 2], out, METRICS, progress=False)
    with open(out, newline="") as fh:
        records = list(csv.DictReader(fh))
    assert [(r["J"], r["J1"], r["J2"]) for r in records] == [("1", "10", "0.25"), ("2", "20", "0.5")]
    assert [str(rows[m].dtype) for m in METRICS] == ["int64", "int64", "float64"]
    first = out.read_text()
    assert run_replications(counts, [1, 2], out, METRICS, progress=False)["J1"].tolist() == [10, 20]
    assert out.read_text() == first
    gapped = run_replications(counts, [1, 3], tmp_path / "gap.csv", METRICS, progress=False)
    assert str(gapped["J"].dtype) == "float64" and gapped["J"].isna().tolist() == [False, True]


@pytest.mark.parametrize("jobs", [1, 2])
def test_a_failing_replication_is_recorded_and_the_run_continues(tmp_path, jobs):
    rows = run_replications(toy, [1, 2, 3, 4], tmp_path / "runs.csv", METRICS, jobs=jobs,
                            progress=False)
    assert list(rows["error"][[0, 1, 3]]) == ["", "", ""]
    assert re.fullmatch(r"ValueError: bad seed 3 \(at test_runner\.py:\d+ in toy\)", rows["error"][2])
    assert rows.loc[2, METRICS].isna().all()
    assert rows.drop(index=2)[list(METRICS)].notna().all().all()


def test_a_result_missing_a_metric_is_an_error_row(tmp_path):
    rows = run_replications(lambda seed: {"J": 1.0}, [0], tmp_path / "runs.csv", METRICS,
                            progress=False)
    assert rows["error"][0] == "ValueError: J1: not in the replication's result (its keys: J)"
    assert rows[list(METRICS)].isna().all().all()


def test_a_result_that_is_not_a_mapping_is_an_error_row_saying_so(tmp_path):
    rows = run_replications(lambda seed: 3.0, [0], tmp_path / "runs.csv", METRICS, progress=False)
    assert rows["error"][0] == "TypeError: the replication returned float, not a mapping of its metrics"
    import pandas as pd  # anything with keys and items by name will do

    rows = run_replications(lambda seed: pd.Series(dict.fromkeys(METRICS, 1.5)), [0], tmp_path / "series.csv",
                            METRICS, progress=False)
    assert rows["error"][0] == "" and (rows[list(METRICS)] == 1.5).all().all()


def test_rows_are_appended_as_they_finish(tmp_path):
    out = tmp_path / "runs.csv"
    seen = []

    def fn(seed: int) -> dict[str, float]:
        with open(out, newline="") as fh:
            seen.append(len(list(csv.reader(fh))) - 1)
        return toy(seed)

    run_replications(fn, [0, 1, 2], out, METRICS, progress=False)
    assert seen == [0, 1, 2]


def test_resume_skips_finished_rows_and_redoes_failed_ones(tmp_path):
    out = tmp_path / "runs.csv"
    run_replications(toy, [0, 1, 2, 3], out, METRICS, progress=False)
    first = without_wall_time(out)
    calls = []

    def counting(seed: int) -> dict[str, float]:
        calls.append(seed)
        return toy(seed)

    rows = run_replications(counting, [0, 1, 2, 3, 4, 5], out, METRICS, progress=False)
    assert calls == [3, 4, 5]  # 3 failed before, 4 and 5 are new
    assert without_wall_time(out)[:5] == first[:5]
    assert list(rows["replication"]) == list(range(6))


def test_resume_redoes_rows_whose_seed_changed(tmp_path):
    out = tmp_path / "runs.csv"
    run_replications(toy, [0, 1], out, METRICS, progress=False)
    calls = []
    run_replications(lambda s: calls.append(s) or toy(s), [0, 11], out, METRICS, progress=False)
    assert calls == [11]


def test_resume_ignores_a_cut_off_last_line(tmp_path):
    out = tmp_path / "runs.csv"
    run_replications(toy, [0, 1], out, METRICS, progress=False)
    text = out.read_text()
    out.write_text(text[:-5])  # the write of row 1 was interrupted
    assert sorted(load_finished(out, [0, 1], METRICS)) == [0]


def test_resume_refuses_other_columns_or_config(tmp_path):
    out = tmp_path / "runs.csv"
    run_replications(toy, [0], out, METRICS, config={"mission": "a"}, progress=False)
    assert json.loads((tmp_path / "runs.json").read_text()) == {"mission": "a"}
    with pytest.raises(RunnerError, match=r"another configuration \(runs.json differs in mission\)"):
        load_finished(out, [0], METRICS, {"mission": "b"})
    with pytest.raises(RunnerError, match="differs in mission, seed_base"):
        load_finished(out, [0], METRICS, {"mission": "b", "seed_base": 1})
    with pytest.raises(RunnerError, match="columns"):
        load_finished(out, [0], ("J",), {"mission": "a"})
    assert sorted(load_finished(out, [0], METRICS, {"mission": "a"})) == [0]


def test_header(tmp_path):
    run_replications(toy, [], tmp_path / "runs.csv", METRICS, progress=False)
    assert (tmp_path / "runs.csv").read_text() == ",".join(columns(METRICS)) + "\n"
    assert columns(METRICS) == ["replication", "seed", "J", "J1", "J2", "wall_time_s", "error"]


@pytest.mark.parametrize("umask", [0o022, 0o077], ids=["022", "077"])
def test_records_get_the_permissions_of_an_ordinary_file(tmp_path, umask):
    old = os.umask(umask)
    try:
        run_replications(toy, [0, 1], tmp_path / "runs.csv", METRICS, config={"k": 1},
                         progress=False)
        (tmp_path / "plain").write_text("")
    finally:
        os.umask(old)
    expected = stat.S_IMODE((tmp_path / "plain").stat().st_mode)
    for name in ("runs.csv", "runs.json"):
        assert stat.S_IMODE((tmp_path / name).stat().st_mode) == expected == 0o666 & ~umask


def stop_signal_state(seed: int) -> dict[str, float]:
    """In a pool worker: whether SIGINT, SIGTERM and SIGHUP are ignored (J), none of them is
    blocked (J1), and 0 (J2)."""
    stops = {signal.SIGINT, signal.SIGTERM, signal.SIGHUP}
    ignored = all(signal.getsignal(s) == signal.SIG_IGN for s in stops)
    blocked = stops & signal.pthread_sigmask(signal.SIG_BLOCK, [])
    return {"J": float(ignored), "J1": float(not blocked), "J2": 0.0}


def test_pool_workers_ignore_the_stop_signals_and_the_callers_mask_is_kept(tmp_path):
    """A terminal or timeout signals the whole process group: only the parent may act on it."""
    before = signal.pthread_sigmask(signal.SIG_BLOCK, [])
    rows = run_replications(stop_signal_state, [0, 1], tmp_path / "runs.csv", METRICS, jobs=2,
                            progress=False)
    assert rows[list(METRICS)].to_numpy().tolist() == [[1.0, 1.0, 0.0]] * 2
    assert signal.pthread_sigmask(signal.SIG_BLOCK, []) == before


def first_at_once(seed: int) -> dict[str, float]:
    """Seed 0 at once, the others after a minute."""
    if seed:
        time.sleep(60)
    return toy(seed)


def test_an_interrupt_kills_the_workers_at_once_and_keeps_the_finished_rows(tmp_path,
                                                                             monkeypatch):
    """Ctrl-C (here SIGUSR1 raising KeyboardInterrupt) does not wait for running replications,
    leaves no worker behind, and no thread of the pool fails."""
    out = tmp_path / "runs.csv"
    failures: list[threading.ExceptHookArgs] = []
    monkeypatch.setattr(threading, "excepthook", failures.append)
    main, stop = threading.main_thread().ident, threading.Event()

    def interrupt_after_the_first_row() -> None:
        while not stop.wait(0.02):
            if load_finished(out, [0, 1, 2], METRICS):
                signal.pthread_kill(main, signal.SIGUSR1)
                return

    def handler(signum: int, frame: object) -> None:
        raise KeyboardInterrupt

    previous = signal.signal(signal.SIGUSR1, handler)
    watcher = threading.Thread(target=interrupt_after_the_first_row)
    start = time.monotonic()
    try:
        watcher.start()
        with pytest.raises(KeyboardInterrupt):
            run_replications(first_at_once, [0, 1, 2], out, METRICS, jobs=2, progress=False)
    finally:
        stop.set()
        watcher.join()
        signal.signal(signal.SIGUSR1, previous)
    assert time.monotonic() - start < 30
    assert sorted(load_finished(out, [0, 1, 2], METRICS)) == [0]
    assert multiprocessing.active_children() == []
    assert failures == []


def test_a_scheduler_without_workers_says_so_and_the_batch_waits_for_them(tmp_path, capsys):
    """Dask would hold the replications silently; a worker may still come, so the batch waits."""
    distributed = pytest.importorskip("distributed")
    # exits in reverse order: the client is closed (and a stuck batch released) before the
    # caller's thread is joined
    with (cf.ThreadPoolExecutor(max_workers=1) as caller,
          distributed.LocalCluster(n_workers=0, processes=False, protocol="tcp", host="127.0.0.1",
                                   dashboard_address=None) as cluster,
          dask_executor(cluster.scheduler_address) as executor):
        address = cluster.scheduler_address
        assert capsys.readouterr().err == ""  # nothing submitted yet (an experiment may submit nothing)
        batch = caller.submit(run_replications, toy, [0, 1], tmp_path / "runs.csv", METRICS,
                              executor=executor, progress=False)
        time.sleep(0.5)
        assert capsys.readouterr().err == (f"edmas: waiting for Dask workers at {address} "
                                           "(none connected yet)\n")
        assert not batch.done()
        cluster.scale(1)
        assert list(batch.result(timeout=60)["error"]) == ["", ""]
        with dask_executor(address):
            assert capsys.readouterr().err == ""


def failing_process(seed: int) -> dict[str, float]:
    """A replication whose SimPy process raises: SimPy re-raises a copy from its own code."""
    import simpy

    def process(env):
        yield env.timeout(1.0)
        raise ValueError(f"bad seed {seed}")  # the line the error cell must name

    env = simpy.Environment()
    env.process(process(env))
    env.run()
    return toy(seed)


def test_an_error_cell_names_the_line_that_raised_it_not_simpys(tmp_path):
    rows = run_replications(failing_process, [5], tmp_path / "runs.csv", METRICS, progress=False)
    assert re.fullmatch(r"ValueError: bad seed 5 \(at test_runner\.py:\d+ in process\)",
                        rows["error"][0]), rows["error"][0]


def singular(seed: int) -> dict[str, float]:
    """A replication whose own bad call fails inside numpy."""
    return {"J": float(np.linalg.inv(np.zeros((2, 2)))[0, 0]), "J1": 0.0, "J2": 0.0}


def test_an_error_raised_in_a_library_names_the_replications_line_that_called_it(tmp_path):
    rows = run_replications(singular, [1], tmp_path / "runs.csv", METRICS, progress=False)
    assert re.fullmatch(r"LinAlgError: Singular matrix \(at \w+\.py:\d+ in \w+, called from "
                        r"test_runner\.py:\d+ in singular\)", rows["error"][0]), rows["error"][0]


def exits(seed: int) -> dict[str, float]:
    """A replication that calls sys.exit (a user's code may): a failed row, not the batch's end."""
    if seed == 1:
        raise SystemExit(3)
    return toy(seed)


def test_a_replication_that_exits_is_a_failed_row(tmp_path):
    rows = run_replications(exits, [0, 1, 2], tmp_path / "runs.csv", METRICS, progress=False)
    assert rows["error"][0] == rows["error"][2] == ""
    assert rows["error"][1].startswith("SystemExit: 3 (at test_runner.py:")


def test_a_worker_running_other_edmas_code_stops_the_batch_and_keeps_the_rows(tmp_path, monkeypatch):
    """A long-lived Dask worker started before an edit keeps the modules it imported: its rows
    would mix two versions of the code, so the batch stops (here the worker threads see another
    digest of edmas's sources than the submitting thread)."""
    import analysis.provenance as provenance

    monkeypatch.setattr(provenance, "_first_read", {})  # no file of this process changed
    submitter = threading.get_ident()
    monkeypatch.setattr(provenance, "edmas_source_digest",
                        lambda: "ours" if threading.get_ident() == submitter else "older")
    out = tmp_path / "runs.csv"
    run_replications(toy, [0, 1], out, METRICS, progress=False)
    with cf.ThreadPoolExecutor(max_workers=2) as pool, pytest.raises(RunnerError) as raised:
        run_replications(toy, [0, 1, 2, 4], out, METRICS, executor=pool, progress=False)
    assert str(raised.value) == (f"{out}: a worker runs other edmas code than this process (its "
                                 "sources differ: restart the workers after changing or upgrading "
                                 "edmas); 2 finished rows kept")
    assert [row[:2] for row in without_wall_time(out)[1:]] == [["0", "0"], ["1", "1"]]


def test_the_edmas_source_digest_follows_the_code_not_where_it_is(tmp_path):
    """A copy of edmas elsewhere (another checkout, an installation on a worker) gives the same
    digest; an edit of any file of it gives another."""
    import shutil
    import subprocess
    import sys
    from pathlib import Path

    from analysis.provenance import EDMAS_PACKAGES, edmas_source_digest

    root = Path(__file__).resolve().parents[1]
    for package in EDMAS_PACKAGES:
        shutil.copytree(root / package, tmp_path / package, ignore=shutil.ignore_patterns("__pycache__"))
    probe = "from analysis.provenance import edmas_source_digest; print(edmas_source_digest())"

    def digest_of_copy() -> str:
        env = {**os.environ, "PYTHONPATH": str(tmp_path)}
        out = subprocess.run([sys.executable, "-c", probe], cwd=tmp_path, env=env, check=True,
                             capture_output=True, text=True).stdout.strip()
        return out

    assert re.fullmatch("[0-9a-f]{64}", edmas_source_digest())
    assert edmas_source_digest() is edmas_source_digest()  # kept: the code loaded, not the files now
    assert digest_of_copy() == edmas_source_digest()
    with open(tmp_path / "des" / "roots.py", "a") as fh:
        fh.write("# edited\n")
    assert digest_of_copy() != edmas_source_digest()


def test_a_missing_output_folder_is_named(tmp_path):
    out = tmp_path / "nofolder" / "x.csv"
    with pytest.raises(RunnerError, match=re.escape(f"{out}: its folder {out.parent} does not exist")):
        run_replications(toy, [0], out, METRICS, progress=False)


def test_a_resume_without_the_config_the_rows_were_made_with_is_refused(tmp_path):
    out = tmp_path / "cfg.csv"
    run_replications(toy, [0, 1], out, METRICS, config={"mission": "a"}, progress=False)
    assert (tmp_path / "cfg.json").is_file()
    with pytest.raises(RunnerError, match=re.escape(f"{out}: was made with a configuration (cfg.json)")):
        run_replications(toy, [0, 1], out, METRICS, progress=False)


class _Losing(cf.Executor):
    """An executor that cancels every task, as a Dask client does when its scheduler is lost."""

    def submit(self, fn, /, *args, **kwargs):
        future = cf.Future()
        future.cancel()
        future.set_running_or_notify_cancel()
        return future


def test_replications_cancelled_by_the_executor_stop_the_batch_in_one_line(tmp_path):
    # they were recorded as failed rows, "CancelledError:" with no message, one per replication left
    out = tmp_path / "runs.csv"
    run_replications(toy, [0], out, METRICS, progress=False)
    with pytest.raises(RunnerError) as raised:
        run_replications(toy, [0, 1, 2], out, METRICS, executor=_Losing(), progress=False)
    assert re.fullmatch(re.escape(f"{out}: the executor cancelled replication ") + "[12]" + re.escape(
        " (a Dask scheduler lost or shut down?); rerun to resume; 1 finished row kept"), str(raised.value))
    assert [row[0] for row in without_wall_time(out)[1:]] == ["0"]


def test_an_unknown_scheduler_host_is_named_at_once(tmp_path):
    # it used to wait out the probe's timeout and say that none answered within 10 s
    pytest.importorskip("distributed")
    with pytest.raises(RunnerError, match=re.escape("tcp://no-such-host.invalid:8786: unknown host "
                                                    "'no-such-host.invalid' (")):
        with dask_executor("tcp://no-such-host.invalid:8786"):
            pass


def test_a_submitter_whose_own_code_changed_is_told_so(tmp_path, monkeypatch):
    """In a long-lived session edited between two batches, the fresh workers read the new files
    and this process still runs the old ones: the message names this process, not the workers."""
    import analysis.provenance as provenance

    source = tmp_path / "edited.py"
    source.write_text("A = 1\n")
    monkeypatch.setattr(provenance, "_first_read", {})
    provenance._file_hash(source.resolve())
    source.write_text("A = 2\n")
    submitter = threading.get_ident()
    monkeypatch.setattr(provenance, "edmas_source_digest",
                        lambda: "ours" if threading.get_ident() == submitter else "newer")
    with cf.ThreadPoolExecutor(max_workers=1) as pool, pytest.raises(RunnerError) as raised:
        run_replications(toy, [0], tmp_path / "runs.csv", METRICS, executor=pool, progress=False)
    assert str(raised.value) == (f"{tmp_path / 'runs.csv'}: this process runs code as it was before an edit "
                                 f"({source.resolve()} changed since it read it): restart it; its workers run "
                                 "the files as they are now; 0 finished rows kept")
