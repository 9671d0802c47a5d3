"""Seeded replications of one computation, serial or in parallel, recorded row by row in a CSV.

Why: Monte Carlo estimates need many independent runs. Each replication is a pure function of its
seed, so the rows do not depend on how the runs were scheduled (serially, in local processes, or on
a Dask cluster): only ``wall_time_s`` differs. Rows are appended to the CSV as they finish, so an
interrupted batch resumes without redoing finished replications, and one failing replication is
recorded in its ``error`` cell instead of stopping the batch (as desmod does).

The file holds the columns ``replication, seed, <metrics...>, wall_time_s, error``; floats are
written with ``repr`` (shortest exact round trip), integers (counts) as integers, missing values
as empty cells. A sidecar ``<name>.json`` holds the caller's ``config`` (e.g. a digest of the
mission) so that a resume never mixes rows made from a different configuration.

A Dask cluster is an executor too: :func:`dask_executor` connects to a scheduler (``edmas run
--scheduler ADDRESS``), and :func:`using` makes an executor the default of every
:func:`run_replications` inside it (``edmas reproduce --scheduler ADDRESS``: the experiments that
run replications send them to the cluster).
"""

from __future__ import annotations

import concurrent.futures as cf
import contextlib
import csv
import io
import ipaddress
import json
import logging
import math
import multiprocessing
import multiprocessing.connection
import numbers
import os
import re
import signal
import sys
import tempfile
import threading
import time
import traceback
from collections.abc import Callable, Iterator, Mapping, Sequence
from multiprocessing import resource_tracker
from pathlib import Path
from typing import Any

import pandas as pd
from tqdm import tqdm

from analysis import provenance

ReplicationFn = Callable[[int], Mapping[str, float]]
"""A replication: seed -> metric name -> value. Must be picklable (module level) for processes."""

Row = dict[str, Any]


class RunnerError(ValueError):
    """Unusable input to the runner, e.g. an existing runs file that does not match this batch.
    Its str is one line, starting with the offending file."""


class BatchStopped(RuntimeError):
    """Not a failed replication but a reason to stop the batch: :func:`run_replications` turns
    it into a :class:`RunnerError`, keeping the rows so far."""


class WorkerCodeError(BatchStopped):
    """A worker runs other code than the process that submitted the replication (a Dask worker
    started before an edit or an upgrade, or with another installation): raised in the worker,
    it stops the batch instead of being recorded as a failed replication, since its rows would
    mix two versions of the code."""


_default_executor: cf.Executor | None = None


@contextlib.contextmanager
def using(executor: cf.Executor | None) -> Iterator[cf.Executor | None]:
    """Within the block, :func:`run_replications` calls given no ``executor`` use this one
    (instead of serial runs or local processes; None: no default)."""
    global _default_executor
    before, _default_executor = _default_executor, executor
    try:
        yield executor
    finally:
        _default_executor = before


SCHEDULER_TIMEOUT = 10.0  # seconds to reach a Dask scheduler
SCHEDULER_SCHEMES = ("tcp", "tls", "ws", "wss", "ucx")
"""Dask's network schemes (all HOST:PORT); a bare HOST:PORT is tcp. Not inproc: its scheduler
would have to run in this very process."""


def _is_host(text: str) -> bool:
    """Whether ``text`` is a host name, an IPv4 address, or an IPv6 address in brackets (as Dask
    writes it: ``tcp://[::1]:8786``)."""
    if text.startswith("[") and text.endswith("]"):
        try:
            ipaddress.IPv6Address(text[1:-1])
        except ValueError:
            return False
        return True
    return re.fullmatch(r"[A-Za-z0-9_-]+(\.[A-Za-z0-9_-]+)*\.?", text) is not None


def check_scheduler_address(address: str) -> tuple[str, int]:
    """Refuse an ``address`` that is not ``[SCHEME://]HOST:PORT`` with a known scheme and a port
    in 1..65535, before connecting: Dask would take its whole timeout to fail on some (a port
    out of range), and leave a half-built client that complains at exit on others. Returns
    (host, port); raises :class:`RunnerError` naming the address."""
    scheme, sep, location = address.partition("://")
    if not sep:
        scheme, location = "tcp", address
    if scheme not in SCHEDULER_SCHEMES:
        raise RunnerError(f"{address}: not a Dask scheduler address (scheme {scheme!r}; known: "
                          f"{', '.join(SCHEDULER_SCHEMES)})")
    host, colon, port = location.rpartition(":")
    if not colon or not _is_host(host):
        raise RunnerError(f"{address}: not a Dask scheduler address (expected [tcp://]HOST:PORT, "
                          f"e.g. tcp://10.0.0.5:8786; an IPv6 host in brackets)")
    if not re.fullmatch(r"[0-9]{1,5}", port) or not 1 <= int(port) <= 65535:
        raise RunnerError(f"{address}: not a Dask scheduler address (port {port!r}: needs an "
                          f"integer in 1..65535)")
    return host.strip("[]"), int(port)


@contextlib.contextmanager
def dask_executor(address: str, timeout: float | None = None) -> Iterator[cf.Executor]:
    """A :class:`concurrent.futures.Executor` on the Dask cluster whose scheduler listens at
    ``address`` (e.g. ``tcp://10.0.0.5:8786``, as ``dask scheduler`` prints it); the client is
    closed on exit. The workers must be able to import edmas: install it where they run.
    If no worker is connected when the first replication is submitted, one line on stderr says
    so (the scheduler would hold the replications silently); the batch still waits for
    workers, with no time limit, since they may start later (e.g. once a job queue grants
    them).
    Raises :class:`RunnerError` if the address is malformed (:func:`check_scheduler_address`),
    Dask is not installed or the scheduler cannot be reached within ``timeout`` seconds
    (default :data:`SCHEDULER_TIMEOUT`)."""
    host, port = check_scheduler_address(address)
    try:
        from distributed import Client
    except ImportError:
        raise RunnerError(f"{address}: needs Dask's distributed; pip install 'edmas[dask]'") from None
    timeout = SCHEDULER_TIMEOUT if timeout is None else timeout
    _resolve(address, host, port)
    _probe_scheduler(address, host, port, timeout)
    try:
        client = Client(address, timeout=timeout, set_as_default=False)
    except (OSError, TimeoutError, ValueError, TypeError) as exc:
        raise RunnerError(f"{address}: cannot reach a Dask scheduler there ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else 'no answer'})") from None
    log = logging.getLogger("distributed.client")
    level = log.level
    try:
        log.setLevel(logging.CRITICAL)  # a lost scheduler's tracebacks: the batch stops in one line
        yield _DaskExecutor(client, address)
    finally:
        try:
            client.close()  # which, without its scheduler, logs its own failure too
        finally:
            log.setLevel(level)


class _DaskExecutor(cf.Executor):
    """The Dask client's executor, which says at its first submission if no worker is connected
    (so that an experiment that submits nothing says nothing)."""

    def __init__(self, client: Any, address: str) -> None:
        self._client, self._address = client, address
        self._executor = client.get_executor()
        self._checked = False

    def submit(self, fn: Callable[..., Any], /, *args: Any, **kwargs: Any) -> cf.Future[Any]:
        if not self._checked:
            self._checked = True
            if not self._client.nthreads():
                print(f"edmas: waiting for Dask workers at {self._address} (none connected yet)",
                      file=sys.stderr, flush=True)
        return self._executor.submit(fn, *args, **kwargs)

    def shutdown(self, wait: bool = True, **kwargs: Any) -> None:
        self._executor.shutdown(wait=wait, **kwargs)


def _probe_scheduler(address: str, host: str, port: int, timeout: float) -> None:
    """Ask ``address`` for its identity, all within ``timeout`` seconds, before a Client
    connects: a Client waits forever on a port that accepts and never answers (a Dask
    dashboard, any HTTP server) and crashes on one that answers something else. It connects
    with the security settings of Dask's configuration, as a Client does (``tls://``). Raises
    :class:`RunnerError` unless a Dask scheduler answers."""
    import asyncio

    from distributed.comm import connect
    from distributed.security import Security

    async def identity() -> object:
        comm = await connect(address, timeout=timeout, **Security().get_connection_args("client"))
        try:
            await comm.write({"op": "identity"})
            return await comm.read()
        finally:
            comm.abort()

    outcome: cf.Future = cf.Future()

    def probe() -> None:  # its own event loop, whatever loop the caller runs
        try:
            outcome.set_result(asyncio.run(asyncio.wait_for(identity(), timeout)))
        except BaseException as exc:  # noqa: BLE001 -- handed to the waiting thread
            outcome.set_exception(exc)

    # a daemon thread, so that Ctrl-C here does not wait for the probe to give up
    threading.Thread(target=probe, daemon=True, name="edmas-scheduler-probe").start()
    try:
        reply = outcome.result(timeout + 5.0)
    except (OSError, TimeoutError) as exc:
        if isinstance(exc, TimeoutError) and _accepts(host, port):
            reply = None  # a server that never answers as a scheduler
        else:
            raise RunnerError(f"{address}: cannot reach a Dask scheduler there (none answered "
                              f"within {timeout:g} s: {type(exc).__name__})") from None
    except (ValueError, TypeError) as exc:  # e.g. tls:// without certificates, ucx without ucx-py
        raise RunnerError(f"{address}: cannot reach a Dask scheduler there ({type(exc).__name__}: "
                          f"{str(exc).splitlines()[0] if str(exc) else 'no detail'})") from None
    except Exception:  # noqa: BLE001 -- bytes that are no Dask message (an HTTP reply, say)
        reply = None
    if not (isinstance(reply, dict) and reply.get("type") == "Scheduler"):
        raise RunnerError(f"{address}: something accepts connections there, but does not answer "
                          "as a Dask scheduler (the scheduler's port is 8786 by default; 8787 is "
                          "its dashboard)")


def _resolve(address: str, host: str, port: int) -> None:
    """Refuse a host name that does not resolve: the probe would only time out."""
    import socket

    try:
        socket.getaddrinfo(host.strip("[]"), port, type=socket.SOCK_STREAM)
    except socket.gaierror as exc:
        raise RunnerError(f"{address}: unknown host {host!r} ({exc.strerror})") from None
    except UnicodeError as exc:  # a label longer than 63 characters
        raise RunnerError(f"{address}: not a host name {host!r} ({exc})") from None


def _accepts(host: str, port: int) -> bool:
    """Whether a TCP connection to (host, port) opens within a second."""
    import socket

    try:
        socket.create_connection((host, port), timeout=1.0).close()
    except OSError:
        return False
    return True


def columns(metrics: Sequence[str]) -> list[str]:
    """The CSV header for these metric names."""
    return ["replication", "seed", *metrics, "wall_time_s", "error"]


def run_replications(
    fn: ReplicationFn,
    seeds: Sequence[int],
    out_csv: Path,
    metrics: Sequence[str],
    *,
    jobs: int = 1,
    executor: cf.Executor | None = None,
    config: Mapping[str, Any] | None = None,
    progress: bool | None = True,
) -> pd.DataFrame:
    """Run ``fn(seeds[k])`` for every replication ``k`` and return the rows sorted by ``k``.

    On the given ``executor`` (not shut down here), else on the one set by :func:`using`, else
    serially when ``jobs == 1`` (or one replication is left) and in up to ``jobs`` local
    processes otherwise (spawned, so workers start clean on every platform). ``progress``: a
    tqdm bar on stderr; None shows it only when stderr is a terminal. Successful rows already
    in ``out_csv`` with the same seed are kept, not redone; the file is rewritten at the end
    with exactly one row per replication. Raises :class:`RunnerError` if the folder of
    ``out_csv`` does not exist, if ``out_csv`` exists but was made with other columns or another
    ``config``, if a worker runs other code than this process (:class:`WorkerCodeError`) or if
    the executor cancels a replication (a Dask scheduler lost); the rows so far are kept.
    """
    out_csv = Path(out_csv)
    if not out_csv.parent.is_dir():
        raise RunnerError(f"{out_csv}: its folder {out_csv.parent} does not exist")
    executor = executor if executor is not None else _default_executor
    header = columns(metrics)
    done = load_finished(out_csv, seeds, metrics, config)
    if config is not None:
        _atomic_write(_config_path(out_csv), json.dumps(config, sort_keys=True, indent=2) + "\n")
    _write_rows(out_csv, header, [done[k] for k in sorted(done)])
    todo = [k for k in range(len(seeds)) if k not in done]
    rows = dict(done)
    bar = tqdm(total=len(seeds), initial=len(done), desc="replications", unit="run",
               file=sys.stderr, disable=None if progress is None else not progress)
    with bar, out_csv.open("a", newline="", encoding="utf-8") as fh:
        writer = csv.writer(fh, lineterminator="\n")

        def record(row: Row) -> None:
            rows[row["replication"]] = row
            writer.writerow([_format(row[c]) for c in header])
            fh.flush()
            bar.update(1)

        try:
            if executor is None and min(jobs, len(todo)) <= 1:
                for k in todo:
                    record(_row(k, seeds[k], metrics, *_timed_call(fn, seeds[k])))
            elif executor is not None:
                _run_parallel(executor, fn, seeds, todo, metrics, record)
            else:
                _run_in_processes(min(jobs, len(todo)), fn, seeds, todo, metrics, record)
        except BatchStopped as exc:
            kept = f"{len(rows)} finished row{'' if len(rows) == 1 else 's'} kept"
            raise RunnerError(f"{out_csv}: {_stale_submitter(exc)}; {kept}") from None
    final = [rows[k] for k in range(len(seeds))]
    _write_rows(out_csv, header, final)
    frame = pd.DataFrame(final, columns=header)
    for name in [*metrics, "wall_time_s"]:  # a count is int64 unless a row lacks it (as read_csv)
        frame[name] = pd.to_numeric(frame[name])
    return frame


def load_finished(
    out_csv: Path,
    seeds: Sequence[int],
    metrics: Sequence[str],
    config: Mapping[str, Any] | None = None,
) -> dict[int, Row]:
    """Successful rows of an existing ``out_csv`` that this batch can keep, by replication index.

    A row is kept if its index is in range, its seed equals ``seeds[index]``, its ``error`` is
    empty and its metrics are finite numbers. A trailing line without a newline (a write cut
    short) is ignored. Raises
    :class:`RunnerError` on a header or ``config`` mismatch (no ``config`` for rows made with
    one is a mismatch).
    """
    out_csv = Path(out_csv)
    if not out_csv.exists():
        return {}
    header = columns(metrics)
    try:
        text = out_csv.read_text(encoding="utf-8")
    except (OSError, UnicodeDecodeError) as exc:
        raise RunnerError(f"{out_csv}: cannot read: {exc}") from None
    if config is not None:
        _check_config(out_csv, config)
    elif _config_path(out_csv).exists():
        raise RunnerError(f"{out_csv}: was made with a configuration ({_config_path(out_csv).name}); "
                          "pass the same config, or use another output folder (or delete that file "
                          "if it is not the runner's)")
    if not text.endswith("\n"):
        text = text[: text.rfind("\n") + 1]
    reader = csv.reader(text.splitlines())
    found = next(reader, None)
    if found is None:
        return {}
    if found != header:
        raise RunnerError(f"{out_csv}: has columns {','.join(found)}, expected {','.join(header)}"
                          "; use another output folder")
    done: dict[int, Row] = {}
    for cells in reader:
        row = _parse(header, metrics, cells)
        if row is None or row["error"]:
            continue
        k = row["replication"]
        if 0 <= k < len(seeds) and row["seed"] == seeds[k] and k not in done:
            done[k] = row
    return done


def _stale_submitter(exc: BatchStopped) -> BatchStopped | str:
    """What to say of ``exc``: if this process's own code changed on disk since it read it (a
    long-lived session whose edmas or policy was edited between two batches), it is the one
    out of date, not the workers that were started for this batch."""
    changed = provenance.changed_since_read() if isinstance(exc, WorkerCodeError) else []
    if not changed:
        return exc
    return (f"this process runs code as it was before an edit ({changed[0]} changed since it read "
            "it): restart it; its workers run the files as they are now")


def _timed_call(fn: ReplicationFn, seed: int, code: str | None = None
                ) -> tuple[Mapping[str, float] | None, float, str]:
    """Call ``fn(seed)``; return (values, wall time in s, error). Runs inside workers, which
    first check that their edmas sources are the submitter's (``code``, its
    :func:`analysis.provenance.edmas_source_digest`)."""
    if code is not None and provenance.edmas_source_digest() != code:
        raise WorkerCodeError("a worker runs other edmas code than this process (its sources "
                              "differ: restart the workers after changing or upgrading edmas)")
    start = time.perf_counter()
    try:
        values, error = fn(seed), ""
    except WorkerCodeError:
        raise
    except (Exception, SystemExit) as exc:  # noqa: BLE001 -- one failed replication goes on
        values, error = None, describe_failure(exc)
    return values, time.perf_counter() - start, error


LIBRARIES = (*provenance.EDMAS_PACKAGES, "simpy", "numpy", "scipy", "pandas", "matplotlib", "mpl_toolkits",
             "tqdm", "dask", "distributed", "tornado")
"""The top-level packages whose frames :func:`describe_failure` does not take for the caller's."""


def describe_failure(exc: BaseException) -> str:
    """``Type: message (at FILE:LINE in FUNCTION)`` on one line: the error and the innermost
    frame of its traceback, so that an error row points at the failing code. SimPy re-raises
    an error of a process as a copy whose ``__cause__`` is the original: the original's frame
    is the one named. When that frame is in edmas or a library it calls (a plug-in passed a
    bad value to ``set_alarm``, say), the innermost frame of the caller's own code follows as
    ``, called from FILE:LINE in FUNCTION``: the line to fix."""
    while (exc.__cause__ is not None and type(exc.__cause__) is type(exc)
           and exc.__cause__.args == exc.args):
        exc = exc.__cause__
    frames = traceback.extract_tb(exc.__traceback__)
    if not frames:
        return _describe(exc)
    where = f"at {_frame(frames[-1])}"
    in_library = _library_files()
    if in_library(frames[-1].filename):
        callers = [f for f in frames if not in_library(f.filename)]
        if callers:
            where += f", called from {_frame(callers[-1])}"
    return f"{_describe(exc)} ({where})"


def _frame(frame: traceback.FrameSummary) -> str:
    return f"{Path(frame.filename).name}:{frame.lineno} in {frame.name}"


def _library_files() -> Callable[[str], bool]:
    """A test of whether a frame's file is in edmas's own packages, a library its runs go
    through, or the standard library (its installed packages excepted): code there is not the
    caller's."""
    import sysconfig

    paths = sysconfig.get_paths()
    packages = [sys.modules[name] for name in LIBRARIES if name in sys.modules]
    roots = [Path(root).resolve() for module in packages for root in getattr(module, "__path__", ())]
    stdlib = Path(paths["stdlib"]).resolve()
    installed = (Path(paths["purelib"]).resolve(), Path(paths["platlib"]).resolve())

    def in_library(filename: str) -> bool:
        if filename.startswith("<frozen "):  # the import machinery
            return True
        path = Path(filename).resolve()
        if any(path.is_relative_to(root) for root in roots):
            return True
        return path.is_relative_to(stdlib) and not any(path.is_relative_to(r) for r in installed)

    return in_library


def _run_parallel(
    executor: cf.Executor,
    fn: ReplicationFn,
    seeds: Sequence[int],
    todo: Sequence[int],
    metrics: Sequence[str],
    record: Callable[[Row], None],
) -> None:
    """Submit the replications in ``todo`` and record each as it completes; on an interrupt,
    cancel those not started."""
    futures = _submit(executor, fn, seeds, todo)
    try:
        _collect(futures, seeds, metrics, record)
    except BaseException:
        for future in futures:
            future.cancel()
        raise


def _submit(executor: cf.Executor, fn: ReplicationFn, seeds: Sequence[int],
            todo: Sequence[int]) -> dict[cf.Future[Any], int]:
    """The future of each replication in ``todo``, mapped to its index."""
    code = provenance.edmas_source_digest()
    return {executor.submit(_timed_call, fn, seeds[k], code): k for k in todo}


def _collect(futures: Mapping[cf.Future[Any], int], seeds: Sequence[int], metrics: Sequence[str],
             record: Callable[[Row], None]) -> None:
    """Record each replication as its future completes; a lost result is an error row."""
    for future in cf.as_completed(futures):
        k = futures[future]
        try:
            outcome = future.result()
        except WorkerCodeError:
            raise
        except cf.CancelledError:  # by the executor: what a Dask client does when its scheduler goes
            raise BatchStopped(f"the executor cancelled replication {k} (a Dask scheduler lost or "
                               "shut down?); rerun to resume") from None
        except Exception as exc:  # noqa: BLE001 -- a worker died or its result was lost
            outcome = (None, math.nan, _describe(exc))
        record(_row(k, seeds[k], metrics, *outcome))


STOP_SIGNALS = tuple(getattr(signal, name) for name in ("SIGINT", "SIGTERM", "SIGHUP")
                     if hasattr(signal, name))
"""The signals that stop a batch (``edmas`` handles them, see ``docs/cli.md``); pool workers
ignore them."""


def _run_in_processes(
    workers: int,
    fn: ReplicationFn,
    seeds: Sequence[int],
    todo: Sequence[int],
    metrics: Sequence[str],
    record: Callable[[Row], None],
) -> None:
    """Run the replications in ``todo`` in ``workers`` spawned processes and record each as it
    completes.

    Only this process acts on :data:`STOP_SIGNALS`, which a terminal (Ctrl-C, hangup) and
    ``timeout`` send to the whole process group: workers killed by them break the pool, whose
    thread then fails on the futures cancelled here, printing a traceback. So the workers
    ignore them (:func:`_shielded_spawns`, :func:`_ignore_stop_signals`); on an interrupt (or
    any other exception) this process kills them instead of waiting for the running
    replications, and leaves cancelling the others to the pool's own thread."""
    pool: cf.ProcessPoolExecutor | None = None
    try:
        with _shielded_spawns():
            pool = cf.ProcessPoolExecutor(workers, mp_context=multiprocessing.get_context("spawn"),
                                          initializer=_ignore_stop_signals)
            futures = _submit(pool, fn, seeds, todo)
        _collect(futures, seeds, metrics, record)
    except BaseException:
        if pool is not None:
            _kill_workers(pool)
        raise
    finally:
        if pool is not None:
            pool.shutdown(cancel_futures=True)


@contextlib.contextmanager
def _shielded_spawns() -> Iterator[None]:
    """Block :data:`STOP_SIGNALS` in this thread while the block runs, so that the processes
    started in it inherit them blocked: a pool worker until its initializer ignores them, and
    multiprocessing's resource tracker for good (it ignores SIGINT and SIGTERM itself, not
    SIGHUP: killed by a hangup, it printed a KeyError per semaphore at exit). The tracker is
    started here, before the workers, because it unblocks SIGINT and SIGTERM after it starts.
    A signal that arrives meanwhile still reaches this process (through another thread, or
    when the block ends).
    No-op without POSIX signal masks (Windows, where no process group gets the signals)."""
    if not hasattr(signal, "pthread_sigmask"):
        yield
        return
    before = signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)
    try:
        resource_tracker.ensure_running()
        signal.pthread_sigmask(signal.SIG_BLOCK, STOP_SIGNALS)  # it unblocked SIGINT, SIGTERM here
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_SETMASK, before)


def _ignore_stop_signals() -> None:
    """Initializer of the pool's workers: ignore :data:`STOP_SIGNALS` (a signal to the process
    group is for the parent, which stops the workers itself) and unblock them again. As the
    parent cannot stop them if it is killed outright (SIGKILL, the out-of-memory killer), each
    worker also exits when its parent does (:func:`_exit_with_parent`)."""
    for signum in STOP_SIGNALS:
        signal.signal(signum, signal.SIG_IGN)
    if hasattr(signal, "pthread_sigmask"):
        signal.pthread_sigmask(signal.SIG_UNBLOCK, STOP_SIGNALS)
    parent = multiprocessing.parent_process()
    if parent is not None:
        threading.Thread(target=_exit_with_parent, args=(parent.sentinel,), daemon=True,
                         name="edmas-parent-watch").start()


def _exit_with_parent(sentinel: int) -> None:
    """Wait until the parent process has ended, then end this worker at once (its replication's
    row could no longer be recorded; the rerun redoes it)."""
    multiprocessing.connection.wait([sentinel])
    os._exit(1)


def _kill_workers(pool: cf.ProcessPoolExecutor) -> None:
    """SIGKILL the pool's workers (they ignore the stop signals, and a replication may run for
    minutes) and wait until they have exited. Python 3.14's ``pool.kill_workers()`` does this;
    before it, the workers are only in the private ``_processes``."""
    workers = list((pool._processes or {}).values())  # noqa: SLF001 -- None once shut down
    for worker in workers:
        worker.kill()
    for worker in workers:
        multiprocessing.connection.wait([worker.sentinel])


def _row(k: int, seed: int, metrics: Sequence[str], values: Mapping[str, float] | None,
         wall: float, error: str) -> Row:
    """One record; a result missing a metric (or one not a finite number) becomes an error
    row."""
    row: Row = {"replication": k, "seed": seed, "wall_time_s": wall, "error": error}
    measured: dict[str, int | float | None] = dict.fromkeys(metrics)
    if values is not None and not error:
        try:
            measured = {m: _metric(values, m) for m in metrics}
        except (KeyError, TypeError, ValueError) as exc:
            row["error"] = _describe(exc)
    return row | measured


def _parse(header: Sequence[str], metrics: Sequence[str], cells: Sequence[str]) -> Row | None:
    """A row read back from the CSV, or None if it is malformed (a cell that is not a finite
    number, or a row without an error whose metrics are not all there: a file edited by hand
    or cut short)."""
    if len(cells) != len(header):
        return None
    raw = dict(zip(header, cells))
    try:
        row: Row = {"replication": int(raw["replication"]), "seed": int(raw["seed"])}
        for name in [*metrics, "wall_time_s"]:
            row[name] = _number(raw[name]) if raw[name] else None
    except ValueError:
        return None
    row["error"] = raw["error"]
    if not row["error"] and any(row[m] is None for m in metrics):
        return None
    return row


def _metric(values: Mapping[str, Any], name: str) -> int | float:
    """``values[name]`` as :func:`_number` reads it; its error names the metric, or says what
    the replication returned instead of a mapping that has it."""
    if not hasattr(values, "keys"):  # a dict, a pandas Series, ...
        raise TypeError(f"the replication returned {type(values).__name__}, not a mapping of its metrics")
    if name not in values:
        have = ", ".join(map(str, values)) or "none"
        raise ValueError(f"{name}: not in the replication's result (its keys: {have})")
    value = values[name]
    try:
        return _number(value)
    except (TypeError, ValueError) as exc:
        raise type(exc)(f"{name}: {exc}") from None


def _number(value: Any) -> int | float:
    """A metric's value: an integer (a count, a bool, numpy's integers, an integer cell) stays
    an integer, so that ``runs.csv`` says 12, not 12.0; anything else is a float. Raises
    TypeError or ValueError if it is not a number, ValueError if it is nan or infinite (a mean
    over the rows would be too, and an empty cell means a missing value)."""
    if isinstance(value, numbers.Integral):
        return int(value)
    if isinstance(value, str):
        try:
            return int(value)
        except ValueError:
            pass
    number = float(value)
    if not math.isfinite(number):
        raise ValueError(f"not a finite number: {number!r}")
    return number


def _format(value: Any) -> str:
    """Exact, deterministic cell text: floats by repr, missing values empty."""
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    if isinstance(value, float):
        return repr(value)
    return str(value)


def _describe(exc: BaseException) -> str:
    """``Type: message`` on one line."""
    return " ".join(f"{type(exc).__name__}: {exc}".split())


def _write_rows(path: Path, header: Sequence[str], rows: Sequence[Row]) -> None:
    """Replace ``path`` by a CSV of ``rows``, atomically."""
    buf = io.StringIO()
    writer = csv.writer(buf, lineterminator="\n")
    writer.writerow(header)
    writer.writerows([_format(row[c]) for c in header] for row in rows)
    _atomic_write(path, buf.getvalue())


def _atomic_write(path: Path, text: str) -> None:
    """Write ``text`` to a temporary file beside ``path``, then rename it into place, with the
    permissions an ordinary ``open`` would give (mkstemp's own are 0600)."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", dir=path.parent)
    try:
        os.fchmod(fd, _new_file_mode())
        with os.fdopen(fd, "w", newline="", encoding="utf-8") as fh:
            fh.write(text)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def _new_file_mode() -> int:
    """0666 less the process's umask (which can only be read by setting it)."""
    umask = os.umask(0o022)
    os.umask(umask)
    return 0o666 & ~umask


def _config_path(out_csv: Path) -> Path:
    return out_csv.with_suffix(".json")


def _check_config(out_csv: Path, config: Mapping[str, Any]) -> None:
    """Refuse to resume from rows made with another configuration."""
    path = _config_path(out_csv)
    try:
        stored = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, ValueError):
        stored = None
    wanted = json.loads(json.dumps(config))
    if stored != wanted:
        if isinstance(stored, dict):
            keys = sorted(k for k in stored.keys() | wanted.keys()
                          if stored.get(k) != wanted.get(k))
            what = f"{path.name} differs in {', '.join(keys)}"
        else:
            what = f"{path.name} is missing or unreadable"
        raise RunnerError(f"{out_csv}: was made with another configuration ({what}); use another "
                          "output folder or delete it")
