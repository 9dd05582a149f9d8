"""``avalanche simulate`` as a user runs it: a real process, tiny systems (issue 14)."""
from __future__ import annotations

import os
import signal
import subprocess
import sys
import time

import h5py
import pytest

from simcore import runfile

TINY = ["--n", "4", "--strain", "0.01", "--rate", "1e-3", "--quiet"]


def cli(*argv, env=None, timeout=300):
    return subprocess.run([sys.executable, "-m", "avalanche.cli", *map(str, argv)], capture_output=True,
                          text=True, timeout=timeout, env=env)


def one_error_line(res):
    lines = res.stderr.strip().splitlines()
    assert res.returncode == 2, res.stderr
    assert len(lines) == 1 and lines[0].startswith("error: "), res.stderr
    return lines[0]


def leftovers(directory):
    return sorted(p for p in os.listdir(directory) if ".partial-" in p)


def _default_sigint():
    """SIGINT as a terminal delivers it: a test suite started in the background (``cmd &``) runs with
    SIGINT ignored, which its children inherit, and Python then installs no handler of its own."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def test_ctrl_c_in_the_time_loop_stops_at_a_checkpoint_and_resumes(tmp_path):
    out = tmp_path / "run.h5"
    # a run long enough that the signal lands inside the time loop on a fast machine too (a short
    # one can finish before the signal is sent)
    proc = subprocess.Popen([sys.executable, "-m", "avalanche.cli", "simulate", "steady-shear", "--n", "6",
                             "--strain", "40", "--rate", "1e-4", "--quiet", "-o", str(out)],
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            preexec_fn=_default_sigint)
    deadline = time.monotonic() + 240
    while not out.exists():  # the file appears at the run's first checkpoint
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.05)
    time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 130, stderr
    assert f"interrupted; continue with: avalanche simulate --resume {out}" in stderr
    assert "Traceback" not in stderr and "SystemError" not in stderr
    assert not runfile.read_parameters(out)["complete"]
    res = cli("simulate", "--resume", out, "--quiet")
    assert res.returncode == 0, res.stderr
    assert runfile.read_parameters(out)["complete"]


def _failing_first_checkpoint(tmp_path, *argv):
    """The real command, with the first checkpoint write failing as a full disk would."""
    code = ("import sys\nfrom simcore import runfile\n"
            "def full(*a, **k):\n    raise OSError(28, 'No space left on device')\n"
            "runfile.Writer._write_checkpoint = full\n"
            "from avalanche.cli import main\nsys.exit(main(sys.argv[1:]))\n")
    return subprocess.run([sys.executable, "-c", code, *map(str, argv)], capture_output=True, text=True,
                          timeout=300, cwd=tmp_path)


def test_overwrite_keeps_the_old_file_when_the_new_run_fails(tmp_path):
    out = tmp_path / "run.h5"
    assert cli("simulate", "steady-shear", *TINY, "-o", out).returncode == 0
    old = out.read_bytes()
    res = _failing_first_checkpoint(tmp_path, "simulate", "steady-shear", *TINY, "--seed", 3, "--overwrite",
                                    "-o", out)
    assert res.returncode != 0 and "No space left" in res.stderr
    assert out.read_bytes() == old
    assert leftovers(tmp_path) == []


def test_a_failed_fresh_run_leaves_nothing_that_blocks_the_rerun(tmp_path):
    out = tmp_path / "run.h5"
    res = _failing_first_checkpoint(tmp_path, "simulate", "steady-shear", *TINY, "-o", out)
    assert res.returncode != 0
    assert not out.exists() and leftovers(tmp_path) == []
    assert cli("simulate", "steady-shear", *TINY, "-o", out).returncode == 0
    assert runfile.read_parameters(out)["complete"]


def test_overwrite_replaces_the_file_once_the_new_run_has_run(tmp_path):
    out = tmp_path / "run.h5"
    assert cli("simulate", "steady-shear", *TINY, "-o", out).returncode == 0
    assert cli("simulate", "steady-shear", *TINY, "--seed", 5, "--overwrite", "-o", out).returncode == 0
    assert runfile.read_parameters(out)["seed"] == 5 and leftovers(tmp_path) == []


def test_unphysical_phi_is_refused_before_any_work(tmp_path):
    line = one_error_line(cli("simulate", "steady-shear", *TINY, "--phi", 2, "-o", tmp_path / "r.h5"))
    assert "phi" in line
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("argv, named, owner", [
    (["step-strain", "--rate", 1, "--strain", 100, "--stress-step", 9], "--rate, --strain, --stress-step",
     "steady-shear and stress-ramp"),
    (["steady-shear", "--t-end", 5], "--t-end", "step-strain"),
    (["stress-ramp", "--dt", 0.1, "--stride", 3], "--dt, --stride", "steady-shear and step-strain"),
])
def test_options_of_another_protocol_are_refused(tmp_path, argv, named, owner):
    line = one_error_line(cli("simulate", *argv, "-o", tmp_path / "r.h5"))
    assert named in line and owner in line and argv[0] in line
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("argv, named", [
    (["--integrator", "euler", "--tol", 1e-5], "tol does not apply to integrator 'euler'"),
    (["--beta", 0.1], "--beta does not apply to drag 'mean-field'"),
    (["--integrator", "trapezoid-jacobi", "--no-local-steps"],
     "--no-local-steps does not apply to integrator 'trapezoid-jacobi'"),
    (["--integrator", "euler", "--local-steps"], "local_steps applies to the integrator 'rkc' only"),
    (["--integrator", "rkc", "--local-steps", "--frame-every", 5], "--local-steps does not combine with --frame-every"),
])
def test_settings_the_run_would_ignore_are_refused(tmp_path, argv, named):
    line = one_error_line(cli("simulate", "steady-shear", "--n", 5, *argv, "-o", tmp_path / "r.h5"))
    assert named in line
    assert os.listdir(tmp_path) == []


@pytest.mark.parametrize("gamma", ["0", "nan"])
def test_a_bad_step_strain_is_named_as_such(tmp_path, gamma):
    line = one_error_line(cli("simulate", "step-strain", "--n", 5, "--gamma", gamma, "-o", tmp_path / "s.h5"))
    assert "gamma" in line and "tol" not in line
    assert os.listdir(tmp_path) == []


def test_resume_refuses_run_defining_options(tmp_path):
    out = tmp_path / "run.h5"
    assert cli("simulate", "steady-shear", *TINY, "-o", out).returncode == 0
    before = out.read_bytes()
    line = one_error_line(cli("simulate", "--resume", out, "--dt", 0.1, "--n", 5))
    assert "--n, --dt" in line and "--resume" in line
    assert out.read_bytes() == before


def test_help_shows_the_protocol_defaults():
    res = cli("simulate", "--help")
    text = " ".join(res.stdout.split())
    for flag, default in (("--rate RATE", "default 1e-05"), ("--strain STRAIN", "default 1)"),
                          ("--seed SEED", "default 0")):
        after = text.split(flag)[-1][:120]  # the option's entry, not the usage line
        assert default in after, (flag, after)


def test_stress_ramp_prints_its_yield_stress(tmp_path):
    out = tmp_path / "ramp.h5"
    res = cli("simulate", "stress-ramp", "--n", 4, "--stress-step", "4e-3", "--strain-limit", 0.5, "--quiet",
              "-o", out)
    assert res.returncode == 0, res.stderr
    assert "yield stress, positive branch: between" in res.stdout
    assert "yield stress, negative branch: between" in res.stdout
    assert leftovers(tmp_path) == []


def test_run_files_follow_the_h5md_units_module(tmp_path):
    out = tmp_path / "run.h5"
    env = dict(os.environ, AVALANCHE_AUTHOR="A. Foam")
    env.pop("USER", None)
    assert cli("simulate", "steady-shear", *TINY, "-o", out, env=env).returncode == 0
    with h5py.File(out, "r") as f:
        assert list(f["h5md/modules/units"].attrs["version"]) == [1, 0]
        assert f["observables/elastic_energy/value"].attrs["unit"] == "F0 <R>"
        assert f["observables/elastic_energy/time"].attrs["unit"] == "tau_d"
        assert "units" not in f["particles/bubbles/radius"].attrs
        assert runfile.unit_of(f["particles/bubbles/radius"]) == "<R>"
        assert f["h5md/author"].attrs["name"] == "A. Foam"


def test_author_without_user_comes_from_the_os(monkeypatch):
    import pwd

    monkeypatch.delenv("USER", raising=False)
    monkeypatch.delenv("AVALANCHE_AUTHOR", raising=False)
    assert runfile.author() == pwd.getpwuid(os.getuid()).pw_name


def test_old_files_with_units_are_still_read(tmp_path):
    path = tmp_path / "old.h5"
    with h5py.File(path, "w") as f:
        f.create_dataset("x", data=[1.0]).attrs["units"] = "<R>"
        assert runfile.unit_of(f["x"]) == "<R>"
