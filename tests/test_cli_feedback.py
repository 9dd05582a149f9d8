"""What the commands tell the user: progress on a terminal, what was written, numbers as printed (issue 14)."""
from __future__ import annotations

import os
import pty
import subprocess
import sys

import numpy as np
import pandas as pd

from avalanche.cmd_melt import _span_line, _tau_text
from avalanche.fits import sample_truncated_powerlaw
from avalanche.numfmt import fmt_pm
from avalanche.sweep import Task, run_task
from simcore.system import SystemParams


def cli(*argv, terminal=False, cwd=None):
    """The real command; with ``terminal`` its stderr is a pseudo-terminal, read back as text."""
    args = [sys.executable, "-m", "avalanche.cli", *map(str, argv)]
    if not terminal:
        return subprocess.run(args, capture_output=True, text=True, timeout=300, cwd=cwd)
    master, slave = pty.openpty()
    proc = subprocess.Popen(args, stdout=subprocess.PIPE, stderr=slave, text=True, cwd=cwd)
    os.close(slave)
    chunks = []
    while True:
        try:
            data = os.read(master, 4096)
        except OSError:  # the child closed the terminal
            break
        if not data:
            break
        chunks.append(data)
    stdout = proc.communicate(timeout=300)[0]
    os.close(master)
    return subprocess.CompletedProcess(args, proc.returncode, stdout, b"".join(chunks).decode(errors="replace"))


def _events_csv(tmp_path):
    x = sample_truncated_powerlaw(300, 0.7, 5.0, 1e-3, np.random.default_rng(0))
    path = tmp_path / "events.csv"
    pd.DataFrame({"x": x}).to_csv(path, index=False)
    return path


def test_fit_shows_progress_on_a_terminal_only(tmp_path):
    table = _events_csv(tmp_path)
    seen = cli("fit", table, "--bootstrap", 20, "--gof", 0, terminal=True)
    assert seen.returncode == 0, seen.stderr
    assert "fit [" in seen.stderr and "events" in seen.stderr
    piped = cli("fit", table, "--bootstrap", 20, "--gof", 0)
    assert piped.returncode == 0 and piped.stderr == ""


def test_stress_ramp_progress_says_where_the_ramp_is(tmp_path):
    res = cli("simulate", "stress-ramp", "--n", 4, "--stress-step", "4e-3", "--strain-limit", 0.5,
              "-o", tmp_path / "ramp.h5", terminal=True)
    assert res.returncode == 0, res.stderr
    assert "point 1, sigma +0.004" in res.stderr and "nan" not in res.stderr


def test_detect_output_is_not_overwritten_silently(tmp_path):
    run = tmp_path / "run.h5"
    assert cli("simulate", "steady-shear", "--n", 4, "--strain", 0.05, "--rate", "1e-3", "--quiet",
               "-o", run).returncode == 0
    events = tmp_path / "ev.csv"
    first = cli("detect", run, "--bootstrap", 0, "-o", events)
    assert first.returncode == 0, first.stderr
    assert f"events to {events}" in first.stdout
    events.write_text("x\n1.0\n")
    again = cli("detect", run, "--bootstrap", 0, "-o", events)
    assert again.returncode == 2 and again.stderr.startswith("error: ") and "--overwrite" in again.stderr
    assert events.read_text() == "x\n1.0\n"
    forced = cli("detect", run, "--bootstrap", 0, "-o", events, "--overwrite")
    assert forced.returncode == 0 and events.read_text() != "x\n1.0\n"


def test_value_and_error_print_to_the_same_decimal_place():
    assert fmt_pm(0.01283, 5.4498e-05) == "0.012830 ± 0.000054"
    assert fmt_pm(0.542, 0.0312) == "0.542 ± 0.031"
    assert fmt_pm(390.6, 543.0) == "390 ± 540"
    assert fmt_pm(1.283e-7, 5.4e-10) == "(1.2830 ± 0.0054)e-07"
    assert fmt_pm(2.5, 0.00996) == "2.500 ± 0.010"


def test_melt_words_a_grid_that_spans_everywhere_and_an_unrelaxed_tau():
    every = {"phi_span_first": 0.819, "phi_nonspan_last": np.nan, "phi_span": 0.8185, "phi_span_lo": 0.818,
             "phi_span_hi": 0.819, "errors": 0}
    assert _span_line(every) == "every point of the grid spans; the threshold is below phi = 0.8190"
    assert _tau_text({"tau_r": 390.6, "tau_r_err": 0.0004, "relaxed": False}) == ">= 390.6 (not relaxed)"
    assert _tau_text({"tau_r": 39.06, "tau_r_err": 0.42, "relaxed": True}) == "39.06 ± 0.42"


def test_a_skipped_run_keeps_its_run_wall_time(tmp_path):
    task = Task(name="tiny", path=str(tmp_path / "tiny.h5"), protocol="steady-shear",
                params=SystemParams(n=4, phi=1.0, w=0.75, seed=3), options=(("rate", 1e-4), ("strain", 0.01)))
    first = run_task(task)
    assert first.status == "run" and first.run_wall_s > 0
    again = run_task(task)
    assert again.status == "skipped" and again.run_wall_s == first.run_wall_s


def test_compile_notice_follows_where_and_when_the_sources_are(tmp_path):
    from simcore.config import _stamp_key

    for root in (tmp_path / "a", tmp_path / "b"):
        (root / "simcore").mkdir(parents=True)
        (root / "simcore" / "k.py").write_text("x = 1\n")
    a, b = _stamp_key(tmp_path / "a"), _stamp_key(tmp_path / "b")
    assert a != b  # same sources, another checkout: numba compiles again, so the notice shows
    os.utime(tmp_path / "a" / "simcore" / "k.py", ns=(0, 0))
    assert _stamp_key(tmp_path / "a") != a


def test_the_time_left_is_measured_from_the_first_update(monkeypatch):
    """A first chunk that compiles kernels must not set the estimate (a 4 s run once showed 2981 s left)."""
    from avalanche import progress

    clock = iter([0.0, 30.0, 31.0])  # made at 0; the first update after 30 s of compiling; then 1 s of steps
    monkeypatch.setattr(progress.time, "perf_counter", lambda: next(clock))
    monkeypatch.setattr(progress, "enabled", lambda quiet=False: True)
    lines = []
    monkeypatch.setattr(progress.sys.stderr, "write", lines.append)
    bar = progress.Progress(1.0, "run")
    bar(0.01)
    bar(0.11)
    assert "left      ? s" in lines[0]
    assert "left      9 s" in lines[1]  # 0.1 of the run per second, 0.89 to go
