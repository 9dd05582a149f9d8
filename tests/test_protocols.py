"""Protocols, run files and the simulate command: exact records, resume, faults and bad input."""
import hashlib
import os
import random
import signal
import subprocess
import sys
import time

import h5py
import numpy as np
import pytest

from avalanche.cli import main
from avalanche.events import detect_events
from avalanche.runio import read_series
from simcore import protocols, runfile
from simcore.protocols import Recording
from simcore.settings import IntegratorSettings
from simcore.system import SystemParams

P = SystemParams(n=8, phi=1.0, w=0.75, seed=3)


def _sha(path):
    return hashlib.sha256(open(path, "rb").read()).hexdigest()


def test_runfile_layout_follows_h5md_and_the_contract(tmp_path):
    path = tmp_path / "run.h5"
    protocols.steady_shear(path, P, rate=1e-3, strain=0.2)
    with h5py.File(path, "r") as f:
        assert list(f["h5md"].attrs["version"]) == [1, 1]
        assert f["h5md/creator"].attrs["name"] == "bubblemodel"
        b = f["particles/bubbles"]
        assert b["radius"].shape == (64,) and b["role"].dtype == np.int8
        assert set(np.unique(b["role"][...])) == {-1, 0, 1}
        assert list(b["box"].attrs["boundary"]) == ["periodic", "none"]
        assert b["box"].attrs["edges_fixed"] == pytest.approx([P.L, P.H])
        assert b["box/edges/value"][-1] == pytest.approx([P.L, P.H])
        assert b["box/edges/step"].shape == b["position/step"].shape
        assert b["position/value"].ndim == 3 and b["position/value"].shape[1:] == (64, 2)
        for name in ("elastic_energy", "shear_stress", "pressure", "strain"):
            g = f["observables"][name]
            assert g["step"].shape == g["time"].shape == g["value"].shape
            assert "unit" in g["value"].attrs and "unit" in g["time"].attrs
            assert g["value"].maxshape == (None,) and g["value"].chunks
        attrs = f["parameters"].attrs
        for key in ("n", "phi", "w", "dim", "alpha", "seed", "rate", "drag", "integrator", "dt",
                    "protocol", "H", "L", "package_version"):
            assert key in attrs
        # a fixed-step run does not record the error control's settings, nor the contact drag's beta
        assert attrs["integrator"] == "trapezoid-jacobi" and not {"tolerance", "dt_max", "beta"} & set(attrs)
        assert attrs["complete"]
        s = f["observables/strain/value"][...]
        assert s[0] == 0.0 and s[-1] == pytest.approx(0.2, rel=1e-9)


def test_stored_series_gives_exactly_the_events_of_the_full_series(tmp_path):
    full, thin = tmp_path / "full.h5", tmp_path / "thin.h5"
    protocols.steady_shear(full, P, rate=1e-3, strain=1.2, record=Recording(stride=1))
    protocols.steady_shear(thin, P, rate=1e-3, strain=1.2, record=Recording(stride=5000))
    a, b = read_series(full), read_series(thin)
    assert len(b) < len(a) / 5  # the thin record keeps little
    ea = detect_events(a, n=P.n, e_b=1.0)
    eb = detect_events(b, n=P.n, e_b=1.0)
    assert len(ea) > 3
    for col in ("step_start", "step_end", "dE", "d_sigma"):
        np.testing.assert_array_equal(ea[col].to_numpy(), eb[col].to_numpy())
    # and every stored sample is bit-identical to the full record's sample at that step
    merged = b.merge(a, on="step", suffixes=("", "_full"))
    assert len(merged) == len(b)
    assert np.array_equal(merged["energy"], merged["energy_full"])


def test_step_strain_and_stress_ramp_files(tmp_path):
    s = tmp_path / "step.h5"
    protocols.step_strain(s, P, gamma=1e-5, t_end=50.0)
    ser = read_series(s)
    assert ser["time"].iloc[0] == 0 and ser["time"].iloc[-1] == pytest.approx(50.0)
    assert np.all(np.diff(ser["energy"]) <= 1e-15 * ser["energy"].iloc[0])  # relaxation: E never rises
    with h5py.File(s, "r") as f:
        before = f["particles/bubbles/equilibrium_position"][...]
        after0 = f["particles/bubbles/position/value"][0]
        dx = after0[:, 0] - before[:, 0]
        np.testing.assert_allclose(dx, 1e-5 * (before[:, 1] - P.H / 2), atol=1e-13)
    r = tmp_path / "ramp.h5"
    protocols.stress_ramp(r, SystemParams(n=6, seed=1), stress_step=2e-3)
    with h5py.File(r, "r") as f:
        sig = f["observables/applied_stress/value"][...]
        gam = f["observables/strain/value"][...]
        meas = f["observables/shear_stress/value"][...]
        assert np.all(np.sign(gam) == np.sign(sig))
        np.testing.assert_allclose(meas, sig, atol=1e-8)  # static: walls carry the applied stress
        attrs = f["parameters"].attrs
        assert attrs["yield_stress_positive_low"] < attrs["yield_stress_positive_high"]
        # the relaxation is the file's integrator; the time loop's settings, which a ramp does not use, are absent
        assert (attrs["integrator"], attrs["dt"], attrs["minimiser"]) == ("euler", 0.1, "overdamped")
        assert not {"tolerance", "dt_max", "skin", "sweeps", "kernel", "stability"} & set(attrs)


def _cli(*args):
    return subprocess.run([sys.executable, "-m", "avalanche.cli", *args], capture_output=True, text=True,
                          timeout=300)


BAD = [
    ["--phi", "0"], ["--phi", "-1"], ["--w", "1.0"], ["--w", "-0.2"], ["--n", "2"], ["--rate=-1e-5"], ["--bogus-option"],
    ["--phi", "nan"], ["--rate", "nan"],
]


@pytest.mark.parametrize("bad", BAD)
def test_bad_parameters_give_one_error_line_and_no_file(tmp_path, bad, capsys):
    out = tmp_path / "x.h5"
    try:
        code = main(["simulate", "steady-shear", *bad, "-o", str(out)])
    except SystemExit as exc:  # argparse's own refusals
        code = exc.code
    err = capsys.readouterr().err.strip().splitlines()
    assert code != 0 and len(err) == 1 and err[0].startswith("error:")
    assert not out.exists()


@pytest.mark.parametrize("value", ["-1e-5", "-1E-5", "-.5e+1", "-0.00001"])
def test_a_negative_value_in_exponent_notation_reaches_the_check(tmp_path, value, capsys):
    """'--rate -1e-5' is the value -1e-5, refused by the rate's own check, not argparse's missing argument."""
    out = tmp_path / "x.h5"
    assert main(["simulate", "steady-shear", "--rate", value, "-o", str(out)]) == 2
    assert capsys.readouterr().err.startswith("error: rate must be a finite number > 0")
    assert not out.exists()


def test_existing_file_and_unwritable_path_are_refused(tmp_path, capsys):
    out = tmp_path / "x.h5"
    out.write_bytes(b"precious")
    assert main(["simulate", "steady-shear", "-o", str(out)]) == 2
    assert "exists" in capsys.readouterr().err
    assert out.read_bytes() == b"precious"
    assert main(["simulate", "steady-shear", "-o", str(tmp_path / "no" / "such" / "dir.h5")]) == 2
    assert "cannot write" in capsys.readouterr().err


def test_resume_refuses_corrupt_and_foreign_files_without_touching_them(tmp_path, capsys):
    junk = tmp_path / "junk.h5"
    junk.write_bytes(b"\x89HDF\r\n\x1a\n" + os.urandom(2000))
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["data"] = np.arange(10)
    for path in (junk, foreign):
        before = _sha(path)
        assert main(["simulate", "--resume", str(path)]) == 2
        err = capsys.readouterr().err
        assert err.startswith("error:") and "resume" in err
        assert _sha(path) == before


def _sim_args(out, strain=5):
    return ["simulate", "steady-shear", "--n", "10", "--rate", "2e-4", "--strain", str(strain), "--seed", "5",
            "--stride", "200", "-o", str(out), "--quiet"]


def _final(path):
    from simcore.runfile import open_run

    with open_run(path) as f:
        obs = {k: (f["observables"][k]["step"][...], f["observables"][k]["value"][...]) for k in f["observables"]}
        return f["particles/bubbles/position/value"][-1], obs, bool(f["parameters"].attrs["complete"])


def _started(args, out):
    """Start a run and wait for its file, which appears at its first checkpoint."""
    proc = subprocess.Popen([sys.executable, "-m", "avalanche.cli", *args], stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    while not out.exists() and proc.poll() is None:
        time.sleep(0.02)
    return proc


def test_killed_runs_resume_to_the_same_bits(tmp_path):
    ref = tmp_path / "ref.h5"
    # a short first run fills the numba cache (a fresh cache directory compiles for a minute); the second
    # gives the time the run spends after its first checkpoint, where the kills below land
    assert _cli(*_sim_args(tmp_path / "warm.h5", strain=0.05)).returncode == 0
    proc = _started(_sim_args(ref), ref)
    t0 = time.perf_counter()
    assert proc.wait(timeout=300) == 0
    running = time.perf_counter() - t0
    ref_pos, ref_obs, done = _final(ref)
    assert done
    rng = random.Random(11)
    resumed = 0
    for trial in range(2):
        out = tmp_path / f"killed{trial}.h5"
        proc = _started(_sim_args(out), out)
        time.sleep(rng.uniform(0.2, 0.6) * running)  # inside the run, whatever the machine's speed and load
        proc.send_signal(signal.SIGKILL if trial == 0 else signal.SIGINT)
        proc.wait(timeout=60)
        if not out.exists():
            continue  # killed while starting up: nothing was written, nothing is lost
        if _final(out)[2]:
            continue  # finished before the kill; nothing to resume
        # the interrupted file is still readable
        with h5py.File(out, "r", swmr=True) as f:
            assert "observables" in f
        res = _cli("simulate", "--resume", str(out), "--quiet")
        if res.returncode != 0 and "no checkpoint" in res.stderr:
            continue  # killed before the first chunk landed
        assert res.returncode == 0, res.stderr
        pos, obs, done = _final(out)
        assert done
        assert np.array_equal(pos, ref_pos)
        for k in ref_obs:
            assert np.array_equal(obs[k][0], ref_obs[k][0]) and np.array_equal(obs[k][1], ref_obs[k][1])
        resumed += 1
    assert resumed >= 1, "no trial was interrupted mid-run; lengthen the run"


def test_mdanalysis_reads_a_3d_run_file(tmp_path):
    # MDAnalysis' H5MD reader handles 3-D boxes only, so the check runs on a 3-D run.  It also
    # indexes every series under observables/ by the position frame number (it assumes one common
    # sampling), so it needs at least as many samples as frames; read observables with h5py.
    mda_h5md = pytest.importorskip("MDAnalysis.coordinates.H5MD")
    path = tmp_path / "r3.h5"
    protocols.steady_shear(path, SystemParams(n=5, phi=0.9, dim=3, seed=1), rate=1e-3, strain=0.02,
                           record=Recording(stride=1, frame_every=50))
    reader = mda_h5md.H5MDReader(str(path), convert_units=False)
    with h5py.File(path, "r") as f:
        pos = f["particles/bubbles/position/value"][...]
        edges = f["particles/bubbles/box"].attrs["edges_fixed"]
    assert reader.n_atoms == 125 and reader.n_frames == pos.shape[0] > 2
    for i, ts in enumerate(reader):
        np.testing.assert_allclose(ts.positions, pos[i], rtol=1e-6)  # MDAnalysis keeps float32
        np.testing.assert_allclose(ts.dimensions[:3], edges, rtol=1e-6)


def test_unstable_step_is_refused_and_a_blowup_keeps_the_record(tmp_path, capsys):
    out = tmp_path / "bu.h5"
    code = main(["simulate", "steady-shear", "--n", "6", "--integrator", "euler", "--dt", "3", "--rate", "1e-2",
                 "--strain", "1", "--stride", "1", "-o", str(out)])
    err = [ln for ln in capsys.readouterr().err.strip().splitlines() if not ln.startswith("simcore: compiling")]
    assert code == 2 and len(err) == 1 and err[0].startswith("error:")  # (a cold cache adds compile notices)
    assert "euler" in err[0] and "largest stable step" in err[0] and not out.exists()
    # with the guard off the run blows up, and the file keeps every step before the failure
    from simcore.runner import BlowUpError

    with pytest.raises(BlowUpError) as info:
        protocols.steady_shear(out, SystemParams(n=6), IntegratorSettings(integrator="euler", dt=3.0, stability="off"),
                               rate=1e-2, strain=1.0, record=Recording(stride=1))
    assert "at step" in str(info.value) and "largest stable step" in str(info.value)
    with h5py.File(out, "r") as f:
        steps = f["observables/elastic_energy/step"][...]
        assert steps.size >= 2 and steps[0] == 0  # the steps before the failure are kept
        assert not f["parameters"].attrs["complete"]
        assert f"valid before step {info.value.valid_until}" in f["parameters"].attrs["stopped"]
    # its checkpoint holds the failed step: a resume refuses it
    with pytest.raises(runfile.RunFileError, match="stopped at a failed step"):
        protocols.resume(out)
    assert main(["detect", str(out)]) == 0 and "stopped at a failed step" in capsys.readouterr().err


def test_interrupted_step_strain_resumes_on_its_own_grid(tmp_path):
    rec = Recording(stride=0, points_per_decade=5)
    ref = tmp_path / "ref.h5"
    protocols.step_strain(ref, SystemParams(n=6, seed=2), gamma=1e-4, t_end=300.0, record=rec)
    out = tmp_path / "cut.h5"
    calls = []

    def stop_after_two(runner):
        calls.append(runner.step)
        if len(calls) == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        protocols.step_strain(out, SystemParams(n=6, seed=2), gamma=1e-4, t_end=300.0, record=rec,
                              progress=stop_after_two)
    protocols.resume(out)
    a, b = read_series(ref), read_series(out)
    assert len(a) == len(b) and np.array_equal(a["step"], b["step"]) and np.array_equal(a["energy"], b["energy"])


@pytest.mark.parametrize("t_end", [500.0, 3000.0])
def test_step_strain_ends_on_t_end_when_its_grid_ends_a_rounding_off_it(tmp_path, t_end):
    """log_grid's last time lies a few ulps below t_end (500) or above it (3000): the error-controlled relaxation
    still lands on t_end, without a sliver step after the grid's time or a last step past t_end."""
    from simcore.protocols import log_grid

    g = log_grid(t_end, Recording().points_per_decade)
    assert g[-1] != t_end  # the case this test is about
    path = tmp_path / "r.h5"
    protocols.step_strain(path, SystemParams(n=6, seed=2), gamma=1e-4, t_end=t_end)
    t = read_series(path)["time"].to_numpy()
    assert t[-1] == t_end and np.diff(t).min() > 1e-6


def test_stress_ramp_flow_and_unresolved_points_are_not_static(tmp_path):
    from simcore.stress import RampSettings

    r = tmp_path / "ramp.h5"
    protocols.stress_ramp(r, SystemParams(n=6, seed=1), stress_step=3e-3, strain_limit=0.5)
    with h5py.File(r, "r") as f:
        gam = f["observables/strain/value"][...]
        attrs = dict(f["parameters"].attrs)
    sig = None
    with h5py.File(r, "r") as f:
        sig = f["observables/applied_stress/value"][...]
    for branch in (sig > 0, sig < 0):  # no single relaxation flowed past the limit and was kept
        assert np.all(np.abs(np.diff(np.r_[0.0, gam[branch]])) <= 0.5)
    assert attrs["yield_stress_positive_stop"] == "flow"
    u = tmp_path / "unresolved.h5"
    protocols.stress_ramp(u, SystemParams(n=6, seed=1), RampSettings(ftol=1e-10, max_iter=50), stress_step=3e-3)
    with h5py.File(u, "r") as f:
        res = f["observables/residual_force/value"][...]
        attrs = dict(f["parameters"].attrs)
    assert np.all(res < 1e-10)  # only converged points are kept
    assert attrs["yield_stress_positive_stop"] == "unresolved"


def test_small_static_strains_are_reversible():
    # paper Sec. V: below a strain of about 0.03 the static response is reversible; removing the
    # stress brings the 12 x 12 foam back to zero strain (to the minimiser's tolerance)
    from simcore.minimize import FireSettings, run_relax

    s, _, _ = protocols.prepare(SystemParams(n=12, seed=1))
    p = s.params
    group = np.full(s.pos.shape[0], -1, np.int64)
    group[p.n_bulk:p.n_bulk + p.n_wall] = 0
    group[p.n_bulk + p.n_wall:] = 1
    fire = FireSettings(ftol=1e-11, max_iter=500_000)
    free = np.ones(2, bool)
    for sigma in (1e-3, 2e-3):
        pos = s.pos.copy()
        load = np.array([[-sigma, 0.0], [sigma, 0.0]])
        r1 = run_relax(pos, s.radius, p.L, p.H, p.alpha, s.role, group, free, load, fire, "load")
        r2 = run_relax(pos, s.radius, p.L, p.H, p.alpha, s.role, group, free, np.zeros((2, 2)), fire, "unload")
        loaded = (r1.shift[1, 0] - r1.shift[0, 0]) / p.H
        back = loaded + (r2.shift[1, 0] - r2.shift[0, 0]) / p.H
        assert r1.converged and r2.converged and 0.005 < loaded < 0.03
        assert abs(back) < 1e-8
