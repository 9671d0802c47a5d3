"""The ``edmas`` command line: one-line errors with exit status 2 and nothing written for bad
input, deterministic outputs, and the registered experiments."""

from __future__ import annotations

import csv
import errno
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from analysis import experiments
from analysis.cli import main

ROOT = Path(__file__).resolve().parents[1]

TINY = """\
name = "tiny"
kind = "harvesting"
horizon = 12.0
space = [[0.0, 10.0], [0.0, 10.0]]
seed = 7

[base]
position = [5.0, 5.0]
range = 0.5

[[targets]]
position = [8.0, 7.0]
range = 0.5
collect_rate = 20.0
arrival = { kind = "constant", rate = 0.5 }

[[agents]]
speed = 1.0
deliver_rate = 100.0
motion = { kind = "waypoints", points = [[5.0, 5.0], [8.0, 7.0]], loop = true }
"""

RANDOM = TINY.replace('{ kind = "constant", rate = 0.5 }',
                      '{ kind = "poisson", rate = 2.0, size = 0.25 }')
"""TINY with Poisson packet arrivals, so that the seed matters."""

BAD_MISSIONS = {
    "missing-horizon": (TINY.replace("horizon = 12.0\n", ""), "horizon"),
    "negative-collect-rate": (TINY.replace("collect_rate = 20.0", "collect_rate = -1.0"),
                              "targets[0].collect_rate"),
    "malformed-toml": (TINY.replace("horizon = 12.0", "horizon = = 12.0"), "invalid TOML"),
    "unknown-kind": (TINY.replace('kind = "harvesting"', 'kind = "surveillance"'), "kind"),
    "unknown-arrival-kind": (TINY.replace('"constant"', '"bursty"'), "targets[0].arrival.kind"),
}


@pytest.fixture
def tiny(tmp_path: Path) -> Path:
    path = tmp_path / "tiny.toml"
    path.write_text(TINY)
    return path


@pytest.fixture
def random_mission(tmp_path: Path) -> Path:
    path = tmp_path / "random.toml"
    path.write_text(RANDOM)
    return path


def one_error_line(capsys, *needles: str) -> str:
    """The single stderr line of a user error, checked to name each of ``needles``."""
    err = capsys.readouterr().err
    lines = err.splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("edmas: error: "), err
    for needle in needles:
        assert needle in lines[0], err
    return lines[0]


@pytest.mark.parametrize("case", sorted(BAD_MISSIONS))
@pytest.mark.parametrize("command", ["simulate", "run"])
def test_bad_missions_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, case, command):
    text, field = BAD_MISSIONS[case]
    mission = tmp_path / f"{case}.toml"
    mission.write_text(text)
    out = tmp_path / "new" / "out"
    extra = ["--replications", "2", "--jobs", "1"] if command == "run" else []
    assert main([command, str(mission), "--out", str(out), *extra]) == 2
    one_error_line(capsys, field)
    assert not (tmp_path / "new").exists()


@pytest.mark.parametrize("args, field", [
    (["simulate", "{m}", "--out", "{o}", "--engine", "time"], "--dt"),
    (["simulate", "{m}", "--out", "{o}", "--engine", "time", "--dt", "0"], "--dt"),
    (["simulate", "{m}", "--out", "{o}", "--dt", "0.1"], "--dt"),
    (["simulate", "{m}", "--out", "{o}", "--engine", "time", "--dt", "1e-12"], "more than 1e+07"),
    (["run", "{m}", "--out", "{o}", "--replications", "2", "--engine", "time", "--dt", "1e-12"],
     "more than 1e+07"),
    (["simulate", "{m}", "--out", "{o}", "--engine", "time", "--dt", "12.5"],
     "--dt: 12.5 is longer than the mission's horizon 12.0"),
    (["run", "{m}", "--out", "{o}", "--replications", "2", "--engine", "time", "--dt", "1e15"],
     "--dt: 1000000000000000.0 is longer than the mission's horizon 12.0"),
    (["simulate", "{m}", "--out", "{o}", "--seed", "-1"], "--seed"),
    (["simulate", "{m}", "--out", "{o}", "--engine", "warp"], "--engine"),
    (["simulate", "{m}", "--out", "{o}", "--frobnicate"], "--frobnicate"),
    (["simulate", "{m}"], "--out: required"),
    (["simulate", "{m}", "--ou", "{o}"], "--ou: unrecognized argument"),  # not "--out: required"
    (["run", "{m}", "--out", "{o}", "--replication", "2"], "--replication: unrecognized"),
    (["--bogus"], "--bogus: unrecognized argument"),
    (["simulate", "{d}/missing.toml", "--out", "{o}"], "missing.toml"),
    (["simulate", "", "--out", "{o}"], "MISSION.toml: must not be empty"),  # was "." (the cwd)
    (["simulate", "{d}", "--out", "{o}"], "not a file"),
    (["run", "{m}", "--out", "{o}", "--replications", "-3"], "--replications"),
    (["run", "{m}", "--out", "{o}", "--replications", "2.0"], "--replications: not an integer: '2.0'"),
    (["run", "{m}", "--out", "{o}", "--replications", "2", "--jobs", "0"], "--jobs"),
    (["run", "{m}", "--out", "{o}", "--replications", "2", "--jobs", "100000"], "--jobs: at most"),
    (["simulate", "{m}", "--out", "{o}", "--engine", "time", "--dt", "1e-320"], "takes inf steps"),
    (["run", "{m}", "--out", "{o}", "--replications", "2", "--engine", "time", "--dt", "5e-324"],
     "more than 1e+07"),  # subnormal: horizon / dt overflowed int() with a traceback
    (["optimize", "{m}", "--out", "{o}", "--family", "fourier", "--step", "1e300"], "--step: at most 10"),
    (["run", "{m}", "--out", "{o}"], "--replications"),
    (["reproduce", "no-such-experiment", "--out", "{o}"], "case-i, case-ii, case-iii"),
    (["reproduce", "", "--out", "{o}"], "error: '': unknown experiment"),
    (["frobnicate"], "COMMAND"),
    ([], "COMMAND"),
])
def test_bad_arguments_exit_2_with_one_line_and_write_nothing(tmp_path, capsys, tiny, args, field):
    out = tmp_path / "new" / "out"
    argv = [a.format(m=tiny, o=out, d=tmp_path) for a in args]
    assert main(argv) == 2
    one_error_line(capsys, field)
    assert not (tmp_path / "new").exists()


def test_out_must_not_be_a_file(tmp_path, capsys, tiny):
    (tmp_path / "taken").write_text("")
    assert main(["simulate", str(tiny), "--out", str(tmp_path / "taken")]) == 2
    one_error_line(capsys, "--out")
    assert main(["simulate", str(tiny), "--out", str(tmp_path / "taken" / "sub")]) == 2
    one_error_line(capsys, "--out")


@pytest.mark.parametrize("command", ["simulate", "run", "optimize"])
def test_paths_that_cannot_even_be_looked_up_are_one_line(tmp_path, capsys, tiny, command):
    """A name over 255 bytes (or, for a user, a folder without search permission) makes stat
    itself fail: for the mission it is a file that cannot be read, for --out one that cannot
    be written; a dangling symbolic link as --out says so."""
    extra = {"run": ["--replications", "1"], "optimize": ["--family", "ellipse"]}.get(command, [])
    long = "a" * 300
    assert main([command, str(tiny), "--out", str(tmp_path / long), *extra]) == 2
    one_error_line(capsys, "--out: cannot write", "File name too long")
    assert main([command, str(tmp_path / f"{long}.toml"), "--out", str(tmp_path / "o"), *extra]) == 2
    one_error_line(capsys, "cannot read", "File name too long")
    (tmp_path / "dangling").symlink_to(tmp_path / "missing")
    assert main([command, str(tiny), "--out", str(tmp_path / "dangling"), *extra]) == 2
    one_error_line(capsys, "--out: cannot write", "a symbolic link to nothing")
    (tmp_path / "loop").symlink_to(tmp_path / "loop")  # resolving it raised RuntimeError
    for out in ("loop", "loop/sub"):
        assert main([command, str(tiny), "--out", str(tmp_path / out), *extra]) == 2
        one_error_line(capsys, "--out: cannot write", "loop")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dangling", "loop", "tiny.toml"]


def test_a_file_name_that_is_not_utf8_names_the_mission_with_replacement_marks(tmp_path, tiny):
    """The name defaults to the file's stem; its undecodable bytes (kept by Python as
    surrogates, which JSON and matplotlib's text refuse) become U+FFFD."""
    path = os.path.join(os.fsencode(tmp_path), b"caf\xe9.toml")
    with open(path, "wb") as fh:
        fh.write(TINY.replace('name = "tiny"\n', "").encode())
    simulate_into(os.fsdecode(path), tmp_path / "out")
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["mission"] == "caf\ufffd"


def test_the_horizon_itself_is_a_valid_dt(tmp_path, tiny):
    """The largest --dt: one step over the whole horizon (a longer one is refused above)."""
    simulate_into(tiny, tmp_path / "out", "--engine", "time", "--dt", "12")
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["dt"] == 12.0 and summary["horizon"] == 12.0


@pytest.mark.parametrize("out, needle", [("", "--out: must not be empty"),
                                         ("/", "--out: must not be the filesystem root"),
                                         ("//..", "--out: must not be the filesystem root")])
def test_out_must_name_a_folder_other_than_the_root(tmp_path, capsys, monkeypatch, tiny, out, needle):
    monkeypatch.chdir(tmp_path)  # an empty --out used to write here
    assert main(["simulate", str(tiny), "--out", out]) == 2
    one_error_line(capsys, needle)
    assert [p.name for p in tmp_path.iterdir()] == ["tiny.toml"]


UNCREATABLE = Path("/proc/edmas-test/out")
"""An --out that not even root can create (/proc takes no new folders)."""


def uncreatable() -> bool:
    try:
        UNCREATABLE.parent.mkdir()
    except OSError:
        return True
    UNCREATABLE.parent.rmdir()
    return False


@pytest.mark.skipif(not uncreatable(), reason=f"{UNCREATABLE.parent} can be created here")
@pytest.mark.parametrize("command", [
    ["simulate", "{m}"], ["run", "{m}", "--replications", "2", "--jobs", "1"],
    ["optimize", "{m}", "--family", "fourier", "--iterations", "1"], ["reproduce", "case-i", "--quick"]])
def test_an_out_that_cannot_be_created_is_a_one_line_error(capsys, tiny, command):
    argv = [a.format(m=tiny) for a in command] + ["--out", str(UNCREATABLE)]
    assert main(argv) == 2
    line = one_error_line(capsys, str(UNCREATABLE))
    assert line.startswith("edmas: error: --out: cannot write ")
    assert not UNCREATABLE.parent.exists()  # nor, then, a staging folder in it


@pytest.mark.parametrize("failure, about_out", [
    (lambda staging: OSError(errno.ENOSPC, "No space left on device"), True),  # names no file
    (lambda staging: PermissionError(errno.EACCES, "Permission denied", str(staging / "queues.png")),
     True),
    (lambda staging: FileNotFoundError(errno.ENOENT, "No such file or directory", "/elsewhere/in.toml"),
     False),
])
def test_a_failed_write_is_an_out_error_and_leaves_nothing(tmp_path, capsys, monkeypatch, tiny,
                                                            failure, about_out):
    """An OSError about the outputs (a file in the staging folder, or the device full) is the
    --out error; any other OSError is not the output's fault and propagates. Either way the
    staging folder and the parents created for it are removed."""
    raised = []

    def fail_halfway(result, out_dir):
        (out_dir / "events.csv").write_text("half")
        raised.append(failure(out_dir))
        raise raised[0]

    monkeypatch.setattr("analysis.report.write_simulation", fail_halfway)
    argv = ["simulate", str(tiny), "--out", str(tmp_path / "new" / "out")]
    if about_out:
        assert main(argv) == 2
        one_error_line(capsys, "--out: cannot write", str(tmp_path / "new" / "out"), raised[0].strerror)
    else:
        with pytest.raises(FileNotFoundError, match="elsewhere"):
            main(argv)
    assert [p.name for p in tmp_path.iterdir()] == ["tiny.toml"]


def test_a_failed_move_into_out_is_an_out_error_and_changes_nothing(tmp_path, capsys, tiny):
    """The last step, moving the files into an existing --out, can fail too (here a folder
    stands where a file goes): one line, no staging folder left, and none of the earlier
    run's files replaced (events.csv would be moved before summary.json)."""
    out = tmp_path / "out"
    (out / "summary.json" / "inside").mkdir(parents=True)
    (out / "events.csv").write_text("the earlier run's")
    assert main(["simulate", str(tiny), "--out", str(out)]) == 2
    one_error_line(capsys, "--out: cannot write", str(out / "summary.json"), "nothing in")
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "tiny.toml"]
    assert sorted(p.name for p in out.iterdir()) == ["events.csv", "summary.json"]
    assert (out / "summary.json" / "inside").is_dir()
    assert (out / "events.csv").read_text() == "the earlier run's"


def test_an_existing_out_is_staged_inside_itself(tmp_path, monkeypatch, tiny):
    """Inside an existing --out (a mount point, say), the staging folder is on its file
    system, so the final moves are renames (beside it they failed across devices)."""
    out = tmp_path / "out"
    out.mkdir()
    staged = []

    def record(result, out_dir):
        staged.append(out_dir)
        (out_dir / "summary.json").write_text("{}")

    monkeypatch.setattr("analysis.report.write_simulation", record)
    assert main(["simulate", str(tiny), "--out", str(out)]) == 0
    assert staged[0].parent == out and staged[0].name.startswith(".staging.")
    assert sorted(p.name for p in out.iterdir()) == ["summary.json"]


def test_reproduce_checks_example_files_before_writing(tmp_path, capsys, monkeypatch):
    def never(out_dir, quick):
        raise AssertionError("must not run")

    monkeypatch.setitem(experiments._REGISTRY, "needs-missing",
                        experiments.Experiment("needs-missing", "t", never, ("no-such.toml",)))
    assert main(["reproduce", "needs-missing", "--out", str(tmp_path / "new" / "results")]) == 2
    one_error_line(capsys, "examples/no-such.toml")
    assert not (tmp_path / "new").exists()


def test_every_example_has_its_listed_kind():
    shipped = {path.name for path in (Path(experiments.__file__).resolve().parents[1] / "examples").glob("*.toml")}
    assert shipped == set(experiments.EXAMPLE_KINDS)
    for filename, kind in experiments.EXAMPLE_KINDS.items():
        assert experiments.load_example(filename).kind == kind


def test_an_example_of_another_kind_or_malformed_is_one_line_naming_it(tmp_path, capsys, monkeypatch):
    """The project's examples come first; a folder found elsewhere (a non-editable install,
    run from a folder of the user's) is checked: an MRCP file as case-i.toml was a traceback,
    and a malformed one named its path twice."""
    (tmp_path / "examples").mkdir()
    monkeypatch.chdir(tmp_path)
    monkeypatch.setattr(experiments, "__file__", str(tmp_path / "pkg" / "analysis" / "experiments.py"))
    source = Path(__file__).resolve().parents[1] / "examples"
    (tmp_path / "examples" / "case-i.toml").write_text((source / "mrcp-random.toml").read_text())
    assert main(["reproduce", "case-i", "--quick", "--out", str(tmp_path / "out")]) == 2
    one_error_line(capsys, "case-i.toml: kind 'mrcp', where the example is 'harvesting'")
    (tmp_path / "examples" / "case-i.toml").write_text("kind = \n")
    assert main(["reproduce", "case-i", "--quick", "--out", str(tmp_path / "out")]) == 2
    err = capsys.readouterr().err
    assert err.count("case-i.toml") == 1 and "invalid TOML" in err
    assert not (tmp_path / "out").exists()


def test_a_failing_experiment_leaves_nothing_behind(tmp_path, monkeypatch):
    def broken(out_dir, quick):
        (out_dir / "half.png").write_bytes(b"")
        raise RuntimeError("bug")

    monkeypatch.setitem(experiments._REGISTRY, "broken",
                        experiments.Experiment("broken", "t", broken))
    with pytest.raises(RuntimeError, match="bug"):  # a bug, not bad input: it propagates
        main(["reproduce", "broken", "--out", str(tmp_path / "new" / "results")])
    assert list(tmp_path.iterdir()) == []


def test_a_run_that_cannot_go_on_is_a_one_line_error(tmp_path, capsys, tiny, monkeypatch):
    """A mission that passes validation but whose run stops (SimulationError: Zeno behaviour, a
    guard too steep for floats) exits 2 with one line and writes nothing."""
    import models.simulate
    from des.errors import SimulationError

    def stopped(*args, **kwargs):
        raise SimulationError("Zeno behaviour: more than 10000 events at t = 0.0")

    monkeypatch.setattr(models.simulate, "simulate", stopped)
    assert main(["simulate", str(tiny), "--out", str(tmp_path / "new" / "out")]) == 2
    one_error_line(capsys, "the run cannot go on: Zeno behaviour")
    assert not (tmp_path / "new").exists()


def test_list_names_the_cases(capsys):
    assert main(["list"]) == 0
    lines = capsys.readouterr().out.splitlines()
    names = [line.split()[0] for line in lines]
    assert names[:3] == ["case-i", "case-ii", "case-iii"]
    assert all(len(line.split(maxsplit=1)) == 2 for line in lines)


def test_version(capsys):
    assert main(["--version"]) == 0
    assert capsys.readouterr().out.startswith("edmas ")


# --- with the simulator -------------------------------------------------------------------------

FILES = ["events.csv", "summary.json", "trajectories.png", "queues.png"]


def simulate_into(tiny: Path, out: Path, *extra: str) -> None:
    assert main(["simulate", str(tiny), "--out", str(out), *extra]) == 0


def test_simulate_writes_four_deterministic_files(tmp_path, random_mission):
    simulate_into(random_mission, tmp_path / "a" / "deep")
    simulate_into(random_mission, tmp_path / "b")
    a, b = tmp_path / "a" / "deep", tmp_path / "b"
    assert sorted(p.name for p in a.iterdir()) == sorted(FILES)
    assert (a / "events.csv").read_bytes() == (b / "events.csv").read_bytes()
    assert (a / "trajectories.png").read_bytes() == (b / "trajectories.png").read_bytes()
    assert (a / "queues.png").read_bytes() == (b / "queues.png").read_bytes()
    sa, sb = (json.loads((d / "summary.json").read_text()) for d in (a, b))
    sa.pop("wall_time_s"), sb.pop("wall_time_s")
    assert sa == sb
    assert sa["seed"] == 7  # the mission's seed is the default


def test_simulate_file_formats(tmp_path, tiny):
    out = tmp_path / "out"
    simulate_into(tiny, out, "--seed", "3")
    with open(out / "events.csv", newline="") as fh:
        rows = list(csv.DictReader(fh))
    assert list(rows[0])[:5] == ["time", "kind", "target", "agent", "exogenous"]
    assert {row["exogenous"] for row in rows} <= {"true", "false"}
    assert all(row["target"] == "" or row["target"].isdigit() for row in rows)
    times = [float(row["time"]) for row in rows]
    assert times == sorted(times)
    text = (out / "summary.json").read_text()
    summary = json.loads(text)
    assert text == json.dumps(summary, sort_keys=True, indent=2) + "\n"
    assert summary["seed"] == 3
    assert {"J", "J1", "J2", "J3", "J4", "Jf", "event_counts"} <= set(summary)


def test_simulate_keeps_other_files_in_an_existing_folder(tmp_path, tiny):
    out = tmp_path / "out"
    out.mkdir()
    (out / "notes.txt").write_text("mine")
    simulate_into(tiny, out)
    assert (out / "notes.txt").read_text() == "mine"
    assert sorted(p.name for p in out.iterdir()) == sorted(FILES + ["notes.txt"])
    assert sorted(p.name for p in tmp_path.iterdir()) == ["out", "tiny.toml"]  # no staging left


def test_a_range_far_beyond_the_space_is_drawn(tmp_path):
    """A target whose range covers the whole space (1e30) simulates and plots (Agg used to stall
    on such a circle; plots draw it at twice the space's diagonal, which looks the same)."""
    text = (Path(__file__).resolve().parents[1] / "examples" / "chapter3-case1.toml").read_text()
    path = tmp_path / "wide.toml"
    path.write_text(text.replace("range = 0.2", "range = 1e30", 1))
    simulate_into(path, tmp_path / "out")
    assert (tmp_path / "out" / "trajectories.png").stat().st_size > 0


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGHUP, signal.SIGINT])
def test_a_signal_during_simulate_removes_the_staging_folder(tmp_path, signum):
    """SIGTERM and SIGHUP (e.g. from timeout) are handled as Ctrl-C: the staging folder is
    removed, the status is 128 + the signal, and no resume hint is given (that is for run)."""
    mission = tmp_path / "long.toml"
    mission.write_text(TINY.replace("horizon = 12.0", "horizon = 100000.0"))  # 1e7 steps: minutes
    command = [sys.executable, "-m", "analysis.cli", "simulate", str(mission), "--out",
               str(tmp_path / "out"), "--engine", "time", "--dt", "0.01"]
    # a shell without job control starts background jobs with SIGINT ignored, and Python then
    # keeps it ignored: give the child the default disposition, as a terminal would
    proc = subprocess.Popen(command, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL))
    try:
        deadline = time.monotonic() + 60
        while not list(tmp_path.glob(".out.*.tmp")):
            assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
            time.sleep(0.05)
        time.sleep(0.3)  # into the simulation
        proc.send_signal(signum)
        _, err = proc.communicate(timeout=60)
    finally:
        proc.kill()
    assert proc.returncode == 128 + signum, err
    assert err.splitlines() == [f"edmas: interrupted by {signal.Signals(signum).name}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["long.toml"]


@pytest.mark.parametrize("stop", ["SIGTERM", "SIGINT"])
def test_a_failure_while_a_stop_signal_unwinds_is_reported_as_the_stop(tmp_path, tiny, monkeypatch, capsys, stop):
    """A library's cleanup failing while the signal's exception passes through it (a ValueError
    from a file closed under matplotlib's writer, seen once) is the stop, not a traceback."""
    import analysis.report
    from analysis.cli import Terminated

    def interrupted_write(*args, **kwargs):
        try:
            raise Terminated(signal.SIGTERM) if stop == "SIGTERM" else KeyboardInterrupt
        finally:
            raise ValueError("I/O operation on closed file.")

    monkeypatch.setattr(analysis.report, "write_simulation", interrupted_write)
    status = main(["simulate", str(tiny), "--out", str(tmp_path / "out")])
    assert status == 128 + getattr(signal, stop)
    assert capsys.readouterr().err.splitlines() == [f"edmas: interrupted by {stop}"]
    assert sorted(p.name for p in tmp_path.iterdir()) == ["tiny.toml"]


def test_an_unrelated_failure_still_raises(tmp_path, tiny, monkeypatch):
    import analysis.report

    def failing_write(*args, **kwargs):
        raise ValueError("a bug")

    monkeypatch.setattr(analysis.report, "write_simulation", failing_write)
    with pytest.raises(ValueError, match="a bug"):
        main(["simulate", str(tiny), "--out", str(tmp_path / "out")])


def test_simulate_time_engine(tmp_path, tiny):
    simulate_into(tiny, tmp_path / "out", "--engine", "time", "--dt", "0.01")
    assert json.loads((tmp_path / "out" / "summary.json").read_text())["engine"] == "time"


def runs_without_wall_time(path: Path) -> list[dict[str, str]]:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    for row in rows:
        row.pop("wall_time_s")
    return rows


def test_run_serial_and_two_jobs_give_identical_rows(tmp_path, random_mission, capsys):
    for jobs in ("1", "2"):
        out = tmp_path / f"jobs{jobs}"
        assert main(["run", str(random_mission), "--replications", "4", "--jobs", jobs,
                     "--out", str(out), "--seed", "10"]) == 0
    serial = runs_without_wall_time(tmp_path / "jobs1" / "runs.csv")
    assert serial == runs_without_wall_time(tmp_path / "jobs2" / "runs.csv")
    assert [r["replication"] for r in serial] == ["0", "1", "2", "3"]
    assert [r["seed"] for r in serial] == ["10", "11", "12", "13"]
    assert all(r["error"] == "" for r in serial)
    assert len({r["J"] for r in serial}) == 4  # the seeds matter
    with open(tmp_path / "jobs1" / "runs.csv", newline="") as fh:
        assert next(csv.reader(fh)) == ["replication", "seed", "J", "J1", "J2", "J3", "J4", "Jf",
                                        "wall_time_s", "error"]


def test_run_summary_has_no_standard_error_of_one_and_no_mean_of_none(tmp_path, tiny, capsys,
                                                                      monkeypatch):
    out = tmp_path / "one"
    assert main(["run", str(tiny), "--replications", "1", "--jobs", "1", "--out", str(out)]) == 0
    J = float(next(csv.DictReader((out / "runs.csv").read_text().splitlines()))["J"])
    assert capsys.readouterr().out == (f"{out / 'runs.csv'}: 1 of 1 replications succeeded; "
                                       f"J mean {J:.6g} (standard error n/a with one)\n")

    def broken(seed, **kwargs):
        raise RuntimeError("broken")

    monkeypatch.setattr("analysis.cli.replication_metrics", broken)
    out = tmp_path / "none"
    assert main(["run", str(tiny), "--replications", "2", "--jobs", "1", "--out", str(out)]) == 1
    assert capsys.readouterr().out == f"{out / 'runs.csv'}: 0 of 2 replications succeeded\n"


def test_run_resumes_and_refuses_another_mission(tmp_path, tiny, capsys):
    out = tmp_path / "out"
    assert main(["run", str(tiny), "--replications", "2", "--jobs", "1", "--out", str(out)]) == 0
    before = (out / "runs.csv").read_text().splitlines()
    assert main(["run", str(tiny), "--replications", "3", "--jobs", "1", "--out", str(out)]) == 0
    after = (out / "runs.csv").read_text().splitlines()
    assert after[:3] == before  # finished rows kept verbatim, wall time included
    other = tmp_path / "other.toml"
    other.write_text(TINY.replace("horizon = 12.0", "horizon = 13.0"))
    capsys.readouterr()
    assert main(["run", str(other), "--replications", "3", "--jobs", "1", "--out", str(out)]) == 2
    one_error_line(capsys, "runs.csv")
    assert (out / "runs.csv").read_text().splitlines() == after


def test_reproduce_one_case(tmp_path, monkeypatch, capsys):
    monkeypatch.chdir(tmp_path)  # the examples are found in the source tree
    out = tmp_path / "results"
    assert main(["reproduce", "case-i", "--out", str(out), "--quick"]) == 0
    names = {p.name for p in out.iterdir()}
    assert {"case-i.csv", "case-i.md", "report.md", "case-i-trajectories.png",
            "case-i-queues.png"} <= names
    with open(out / "case-i.csv", newline="") as fh:
        table = list(csv.DictReader(fh))
    assert list(table[0]) == ["quantity", "edmas", "thesis_tpbvp", "thesis_elliptical",
                              "thesis_fourier"]
    assert table[0]["quantity"] == "J" and table[0]["thesis_fourier"] == "0.202"
    report = (out / "report.md").read_text()
    for name in ("case-i.md", "case-i.csv", "case-i-trajectories.png", "case-i-queues.png"):
        assert f"]({name})" in report
    assert "not expected to match" in (out / "case-i.md").read_text()


def test_markdown_table_keeps_large_numbers_whole():
    import pandas as pd

    from analysis.report import markdown_table

    frame = pd.DataFrame({"tour": [37705.0, 146982.4, 9999.7, 426.0], "error": [8.134956, 0.0001933, -2.9e-08, None]})
    rows = [line.split(" | ") for line in markdown_table(frame).splitlines()[2:]]
    assert [row[0].lstrip("| ") for row in rows] == ["37705", "146982", "10000", "426"]
    assert [row[1].rstrip(" |") for row in rows] == ["8.135", "0.0001933", "-2.9e-08", ""]


# --- the installed console script ---------------------------------------------------------------


@pytest.mark.skipif(shutil.which("edmas") is None, reason="the edmas script is not installed")
def test_console_script(tmp_path):
    listed = subprocess.run(["edmas", "list"], capture_output=True, text=True, check=True)
    assert "case-ii" in listed.stdout
    bad = tmp_path / "bad.toml"
    bad.write_text(BAD_MISSIONS["missing-horizon"][0])
    failed = subprocess.run(["edmas", "simulate", str(bad), "--out", str(tmp_path / "out")],
                            capture_output=True, text=True, check=False)
    assert failed.returncode == 2
    assert failed.stderr.splitlines() == [failed.stderr.strip()]
    assert "horizon" in failed.stderr
    assert not (tmp_path / "out").exists()


def _stdout_into(target: str, args: list[str]) -> subprocess.CompletedProcess:
    """Run ``edmas ARGS`` with standard output a pipe whose reader is gone (``pipe``), a full
    disk (``full``) or a closed descriptor (``closed``)."""
    command = [sys.executable, "-m", "analysis.cli", *args]
    if target == "pipe":
        read, write = os.pipe()
        os.close(read)
        try:
            return subprocess.run(command, cwd=ROOT, stdout=write, stderr=subprocess.PIPE, text=True)
        finally:
            os.close(write)
    if target == "full":
        with open("/dev/full", "w") as full:
            return subprocess.run(command, cwd=ROOT, stdout=full, stderr=subprocess.PIPE, text=True)
    return subprocess.run(command, cwd=ROOT, stderr=subprocess.PIPE, text=True,
                          preexec_fn=lambda: os.close(1))


@pytest.mark.skipif(not os.path.exists("/dev/full"), reason="needs Linux's /dev/full")
@pytest.mark.parametrize("args", [["list"], ["--help"], ["--version"]])
def test_standard_output_that_cannot_be_written_is_one_line_or_silent_sigpipe(args):
    """``edmas list | head -1`` ends as a tool killed by SIGPIPE would (status 141, nothing on
    stderr); a full disk or a closed descriptor is one line and status 2; never a traceback
    (also not from argparse's help, which drops a failed write and would exit 0)."""
    gone = _stdout_into("pipe", args)
    assert (gone.returncode, gone.stderr) == (141, "")
    for target, reason in (("full", "No space left on device"), ("closed", "Bad file descriptor")):
        failed = _stdout_into(target, args)
        assert failed.returncode == 2
        assert failed.stderr == f"edmas: error: standard output: {reason}\n"


# --- a Dask cluster (--scheduler) ----------------------------------------------------------------


@pytest.fixture
def scheduler():
    """The address of a one-worker Dask cluster on loopback (threads, so it starts fast)."""
    import distributed

    with distributed.LocalCluster(n_workers=1, threads_per_worker=2, processes=False,
                                  protocol="tcp", host="127.0.0.1", dashboard_address=None) as cluster:
        yield cluster.scheduler_address


def test_run_on_a_dask_cluster_gives_the_rows_of_a_serial_run(tmp_path, random_mission, scheduler):
    for flags in (["--jobs", "1"], ["--scheduler", scheduler]):
        out = tmp_path / flags[0].strip("-")
        assert main(["run", str(random_mission), "--replications", "4", *flags, "--out", str(out),
                     "--seed", "10"]) == 0
    serial = runs_without_wall_time(tmp_path / "jobs" / "runs.csv")
    assert serial == runs_without_wall_time(tmp_path / "scheduler" / "runs.csv")
    assert len({r["J"] for r in serial}) == 4 and all(r["error"] == "" for r in serial)


def test_reproduce_on_a_dask_cluster_gives_the_same_tables(tmp_path, monkeypatch, scheduler):
    monkeypatch.chdir(tmp_path)
    for name, flags in (("local", []), ("cluster", ["--scheduler", scheduler])):
        assert main(["reproduce", "table-2.2", "--quick", "--out", str(tmp_path / name), *flags]) == 0
    for table in ("table-2.2.csv", "table-2.2-runs.csv"):
        local, cluster = (runs_without_wall_time(tmp_path / name / table) if "runs" in table
                          else (tmp_path / name / table).read_text() for name in ("local", "cluster"))
        assert local == cluster


@pytest.mark.parametrize("flags, needle", [
    (["--scheduler", "tcp://127.0.0.1:9", "--jobs", "2"], "--jobs: does not apply with --scheduler"),
    (["--scheduler", "nonsense://x"], "nonsense://x: not a Dask scheduler address"),
    (["--scheduler", "tcp://127.0.0.1:9"], "tcp://127.0.0.1:9: cannot reach a Dask scheduler there"),
])
def test_a_bad_scheduler_is_a_one_line_error(tmp_path, tiny, capsys, monkeypatch, flags, needle):
    monkeypatch.setattr("analysis.runner.SCHEDULER_TIMEOUT", 1.0)
    out = tmp_path / "never"
    assert main(["run", str(tiny), "--replications", "2", *flags, "--out", str(out)]) == 2
    one_error_line(capsys, needle)
    assert not out.exists()


@pytest.mark.parametrize("answer", [None, b"HTTP/1.1 400 Bad Request\r\nContent-Length: 0\r\n\r\n"],
                         ids=["silent", "http-reply"])
def test_a_port_that_is_not_a_dask_scheduler_is_a_one_line_error(tmp_path, tiny, capsys,
                                                                  monkeypatch, answer):
    """A server that accepts the connection and waits for a request (a Dask dashboard, any HTTP
    server) made a Dask client wait forever; one that answers with other bytes made it crash."""
    import socket
    import threading

    monkeypatch.setattr("analysis.runner.SCHEDULER_TIMEOUT", 1.0)
    server = socket.create_server(("127.0.0.1", 0))
    held = []

    def serve():
        while True:
            try:
                conn, _ = server.accept()
            except OSError:
                return
            if answer is None:
                held.append(conn)  # accept and say nothing
            else:
                conn.sendall(answer)
                conn.close()

    threading.Thread(target=serve, daemon=True).start()
    address = f"tcp://127.0.0.1:{server.getsockname()[1]}"
    out = tmp_path / "never"
    try:
        assert main(["run", str(tiny), "--replications", "2", "--scheduler", address,
                     "--out", str(out)]) == 2
    finally:
        server.close()
        for conn in held:
            conn.close()
    one_error_line(capsys, f"--scheduler: {address}: something accepts connections there, but "
                           "does not answer as a Dask scheduler (the scheduler's port is 8786")
    assert not out.exists()


@pytest.mark.parametrize("address", ["nonsense", "127.0.0.1:abc", "tcp://", "::::", "127.0.0.1:99999",
                                     "127.0.0.1:0", "host:", ":8786", "tcp://a b:8786", "[zz]:8786",
                                     "inproc://10.0.0.5/1234/1"])
@pytest.mark.parametrize("command", [["run", "{m}", "--replications", "2"], ["reproduce", "case-i"]])
def test_a_malformed_scheduler_address_is_refused_before_connecting(tmp_path, tiny, capsys,
                                                                    monkeypatch, address, command):
    def never(*args, **kwargs):
        raise AssertionError("must not connect")

    monkeypatch.setattr("distributed.Client", never)
    out = tmp_path / "never"
    argv = [a.format(m=tiny) for a in command] + ["--scheduler", address, "--out", str(out)]
    assert main(argv) == 2
    line = one_error_line(capsys, f"--scheduler: {address}: not a Dask scheduler address")
    assert "Dask scheduler address (" in line
    assert not out.exists()


@pytest.mark.parametrize("address", ["tcp://10.0.0.5:8786", "10.0.0.5:8786", "localhost:1",
                                     "tls://sched.example.org:65535", "tcp://[::1]:8786",
                                     "ws://my_scheduler:8786"])
def test_well_formed_scheduler_addresses_pass_the_check(address):
    from analysis.runner import check_scheduler_address

    check_scheduler_address(address)


def test_the_parser_choices_are_the_library_s():
    from analysis import cli
    from policies import crh, optimize

    assert cli.FAMILIES == optimize.FAMILIES and cli.AIMS == optimize.AIMS
    assert cli.ACTIVE_SETS == tuple(crh.ACTIVE_SETS) and cli.REFINERS == tuple(crh.REFINERS)
    assert cli.TREES == crh.TREES and cli.HEADING_SETS == crh.HEADING_SETS
    assert cli.SENSED_MODES == crh.SENSED_MODES and cli.ACTION_HORIZONS == crh.ACTION_HORIZONS


def test_report_shows_an_experiments_main_columns(tmp_path):
    import pandas as pd

    from analysis.experiments import Experiment, ExperimentOutput
    from analysis.report import write_report

    table = pd.DataFrame({"instance": ["a"], "tour": [37705.0], "detail": [1.5], "thesis_tour": [38011.0]})
    whole = ExperimentOutput(table=table, markdown="")
    main = ExperimentOutput(table=table, markdown="", report_columns=["instance", "tour", "thesis_tour"],
                            notes=["**Degenerate.** A caveat."])
    report = write_report(tmp_path, [(Experiment("x", "X", lambda out, quick: whole), whole),
                                     (Experiment("y", "Y", lambda out, quick: main), main)], "test").read_text()
    x, y = report.split("## x: X")[1].split("## y: Y")
    assert "| instance | tour | detail | thesis_tour |" in x and "| a | 37705 | 1.5 | 38011 |" in x
    assert "| instance | tour | thesis_tour |" in y and "| detail" not in y and "3 of 4" in y
    assert "Caveat" not in x and y.index("**Degenerate.** A caveat.") < y.index("| instance")
    from analysis.experiments import run_experiment

    wrong = ExperimentOutput(table=table, markdown="", report_columns=["instance", "length"])
    with pytest.raises(RuntimeError, match="length"):
        run_experiment(Experiment("z", "Z", lambda out, quick: wrong), tmp_path, False)


def test_reproduce_reports_each_experiments_wall_time(tmp_path, capsys, monkeypatch):
    """Each experiment's wall time (measured around its function) is printed when it ends and
    listed in the report's contents, with the total in its opening line."""
    import pandas as pd

    def slow(out_dir, quick):
        time.sleep(0.2)
        return experiments.ExperimentOutput(table=pd.DataFrame({"a": [1]}), markdown="")

    for name in ("slow-1", "slow-2"):
        monkeypatch.setitem(experiments._REGISTRY, name, experiments.Experiment(name, "T", slow))
    assert main(["reproduce", "slow-1", "slow-2", "--out", str(tmp_path / "r")]) == 0
    err = capsys.readouterr().err
    seconds = [float(s) for s in re.findall(r"edmas: slow-\d: done in ([0-9.]+) s", err)]
    assert len(seconds) == 2 and all(0.2 <= s < 5 for s in seconds), err
    report = (tmp_path / "r" / "report.md").read_text()
    assert report.count(": T (0 s)\n") == 2 and "with `edmas reproduce slow-1 slow-2` in 0 s." in report


def test_report_durations_read_in_minutes_past_one():
    from analysis.report import _duration

    assert [_duration(s) for s in (0.4, 42.4, 59.6, 185.2, 3600.0)] == [
        "0 s", "42 s", "1 min 00 s", "3 min 05 s", "60 min 00 s"]


def test_the_parser_imports_no_simulation_code():
    """A signal while the parser is built is handled like any other (one line), and `edmas
    --help` is instant: building it loads neither pandas nor matplotlib nor the models."""
    code = ("import sys; from analysis.cli import build_parser; build_parser(); "
            "print(sorted(m for m in ('pandas', 'matplotlib', 'models.mrcp', 'simpy') "
            "if m in sys.modules))")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True,
                         check=True)
    assert run.stdout.strip() == "[]"


def test_the_resume_hint_needs_a_finished_row(tmp_path):
    """An `edmas run` interrupted before any replication finished has nothing to resume."""
    from analysis.cli import _has_rows

    runs = tmp_path / "runs.csv"
    assert not _has_rows(runs)  # no file yet
    runs.write_text("replication,seed,J,wall_time_s,error\n")
    assert not _has_rows(runs)  # the header alone
    runs.write_text(runs.read_text() + "0,0,0.25")
    assert not _has_rows(runs)  # a line cut off by the interrupt
    runs.write_text(runs.read_text() + ",0.1,\n")
    assert _has_rows(runs)


def test_json_records_are_strict_json_with_null_for_numbers_that_are_not_finite(tmp_path):
    """Python's json writes bare NaN and Infinity, which strict parsers refuse (a NaN gradient
    made summary.json unreadable to them); edmas writes null."""
    from analysis.report import write_json

    write_json({"a": float("nan"), "b": [1.0, float("inf"), {"c": -float("inf")}], "d": 2.5}, tmp_path / "x.json")
    text = (tmp_path / "x.json").read_text()
    assert "NaN" not in text and "Infinity" not in text
    assert json.loads(text, parse_constant=lambda name: pytest.fail(name)) == {"a": None, "b": [1.0, None, {"c": None}], "d": 2.5}
