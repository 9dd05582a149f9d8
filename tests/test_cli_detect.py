"""Run-file reading and the ``avalanche detect`` / ``avalanche fit`` commands."""
from __future__ import annotations

import json

import h5py
import numpy as np
import pandas as pd
import pytest

from avalanche.cli import main
from avalanche.fits import sample_truncated_powerlaw
from avalanche.runio import read_bubbles, read_parameters, read_series

N = 6


def synthetic_series(n_events, seed, *, e0=50.0, rate=1e-5):
    """Sawtooth E(strain) with drop sizes from tau = 0.7, x_c = 5 (in units of E_b)."""
    rng = np.random.default_rng(seed)
    de = sample_truncated_powerlaw(n_events, 0.7, 5.0, 1e-7, rng) * e0 / N**2
    e, g = [e0], [0.0]
    for d in de:
        gap = rng.exponential(0.05)
        e += [e[-1] + 0.3 * d, e[-1] + d, e[-1]]
        g += [g[-1] + 0.3 * gap, g[-1] + gap, g[-1] + gap + 1e-6]
        e[-1] = e[-2] - d
    e.append(e[-1] + 1.0)
    g.append(g[-1] + 0.05)
    g, e = np.asarray(g), np.asarray(e)
    return pd.DataFrame({"step": np.arange(g.size, dtype=np.int64) * 50, "time": g / rate,
                         "strain": g, "energy": e, "stress": 1e-3 * e,
                         "pressure": 0.1 + 0 * e}), de


def write_run(path, series, *, n=N, drop=(), pressure=True, params=None, positions=False):
    """A run file following the project's H5MD-like contract (see simcore/runfile.py)."""
    with h5py.File(path, "w") as f:
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1])
        p = f.create_group("parameters")
        attrs = dict(n=n, phi=1.0, w=0.75, dim=2, alpha=2.0, seed=1, rate=1e-5,
                     drag="mean-field", integrator="euler", protocol="steady-shear",
                     H=10.0, L=12.0)
        attrs.update(params or {})
        for k, v in attrs.items():
            p.attrs[k] = v
        obs = f.create_group("observables")
        names = {"elastic_energy": "energy", "shear_stress": "stress", "strain": "strain"}
        if pressure:
            names["pressure"] = "pressure"
        for group, col in names.items():
            if group in drop:
                continue
            g = obs.create_group(group)
            g.create_dataset("step", data=series["step"].to_numpy(np.int64), maxshape=(None,))
            g.create_dataset("time", data=series["time"].to_numpy(np.float64), maxshape=(None,))
            v = g.create_dataset("value", data=series[col].to_numpy(np.float64),
                                 maxshape=(None,))
            v.attrs["unit"] = "F0 <R>" if col == "energy" else "F0"
        b = f.create_group("particles/bubbles")
        b.create_dataset("radius", data=np.linspace(0.3, 1.7, n * n))
        role = np.zeros(n * n, np.int8)
        role[:n], role[-n:] = -1, 1
        b.create_dataset("role", data=role)
        if positions:
            pos = b.create_group("position")
            pos.create_dataset("step", data=np.array([0, 50], np.int64))
            pos.create_dataset("time", data=np.array([0.0, 1.0]))
            pos.create_dataset("value", data=np.zeros((2, n * n, 2)))


@pytest.fixture
def run_file(tmp_path):
    series, de = synthetic_series(400, seed=1)
    path = tmp_path / "run.h5"
    write_run(path, series, positions=True)
    return path, series, de


def test_read_run_file(run_file):
    path, series, _ = run_file
    got = read_series(path)
    assert list(got.columns) == ["step", "time", "strain", "energy", "stress", "pressure"]
    assert got["step"].dtype == np.int64
    pd.testing.assert_frame_equal(got, series[got.columns], check_dtype=False)
    par = read_parameters(path)
    assert par["n"] == N and isinstance(par["n"], int)
    assert par["drag"] == "mean-field" and par["phi"] == 1.0
    bub = read_bubbles(path)
    assert len(bub) == N * N and bub["role"].sum() == 0


def test_read_errors(tmp_path):
    series, _ = synthetic_series(20, seed=2)
    with pytest.raises(FileNotFoundError):
        read_series(tmp_path / "absent.h5")
    txt = tmp_path / "notes.h5"
    txt.write_text("not hdf5")
    with pytest.raises(ValueError, match="not an HDF5 file"):
        read_series(txt)
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f.create_dataset("x", data=[1, 2])
    with pytest.raises(ValueError, match="not a bubble-model run file"):
        read_series(foreign)
    nostress = tmp_path / "nostress.h5"
    write_run(nostress, series, drop=("shear_stress",))
    with pytest.raises(ValueError, match="shear_stress"):
        read_series(nostress)
    nop = tmp_path / "nopressure.h5"
    write_run(nop, series, pressure=False)
    assert read_series(nop)["pressure"].isna().all()
    bad_grid = tmp_path / "grid.h5"
    write_run(bad_grid, series)
    with h5py.File(bad_grid, "a") as f:
        f["observables/strain/step"][0] = -7
    with pytest.raises(ValueError, match="same step/time grid"):
        read_series(bad_grid)


def test_detect_text(run_file, capsys):
    path, _, de = run_file
    assert main(["detect", str(path), "--bootstrap", "50", "--seed", "1"]) == 0
    out = capsys.readouterr().out
    assert "R_e" in out and "median" in out and "±" in out
    assert f"  {de.size}  " in out.splitlines()[-1]


def test_detect_json_and_table(run_file, tmp_path, capsys):
    path, series, de = run_file
    csv = tmp_path / "events.csv"
    assert main(["detect", str(path), "--json", "-o", str(csv), "--bootstrap", "40",
                 "--seed", "3"]) == 0
    row = json.loads(capsys.readouterr().out)
    keys = {"n", "strain", "n_events", "rate", "mean", "std", "median", "e_b"}
    assert keys | {k + "_err" for k in ("rate", "mean", "std", "median", "e_b")} == set(row)
    assert row["n"] == N and row["n_events"] == de.size
    gamma_m = series["strain"].iloc[-1]
    assert row["rate"] == pytest.approx(de.size / ((N * N - 2 * N) * gamma_m))
    assert all(row[k + "_err"] > 0 for k in ("rate", "mean", "std", "median", "e_b"))
    ev = pd.read_csv(csv)
    assert len(ev) == de.size and {"x", "dE", "n", "step_start"} <= set(ev.columns)
    np.testing.assert_allclose(ev["dE"], de, rtol=1e-6, atol=1e-12)
    # same seed, same numbers
    assert main(["detect", str(path), "--json", "--bootstrap", "40", "--seed", "3"]) == 0
    assert json.loads(capsys.readouterr().out) == row


def test_detect_options(run_file, capsys):
    path, _, de = run_file
    assert main(["detect", str(path), "--json", "--bootstrap", "0", "--skip-strain", "5"]) == 0
    row = json.loads(capsys.readouterr().out)
    assert row["n_events"] < de.size and row["mean_err"] is None
    assert main(["detect", str(path), "--json", "--bootstrap", "20", "--method", "events"]) == 0
    assert json.loads(capsys.readouterr().out)["e_b_err"] is None
    # an absurd floor removes every event
    assert main(["detect", str(path), "--json", "--bootstrap", "0",
                 "--threshold-factor", "1e20"]) == 0
    assert json.loads(capsys.readouterr().out)["n_events"] == 0


@pytest.mark.parametrize("make", ["missing", "text", "foreign", "skip", "suffix", "parquet"])
def test_detect_bad_input(make, run_file, tmp_path, capsys):
    path, _, _ = run_file
    args = ["detect", str(path), "--bootstrap", "0"]
    if make == "missing":
        args[1] = str(tmp_path / "nope.h5")
    elif make == "text":
        bad = tmp_path / "bad.h5"
        bad.write_bytes(b"\x00\x01 definitely not HDF5")
        args[1] = str(bad)
    elif make == "foreign":
        bad = tmp_path / "foreign.h5"
        with h5py.File(bad, "w") as f:
            f.create_group("data")
        args[1] = str(bad)
    elif make == "skip":
        args += ["--skip-strain", "1e6"]
    elif make == "suffix":
        args += ["-o", str(tmp_path / "events.xlsx")]
    else:
        try:
            import pyarrow  # noqa: F401
            pytest.skip("pyarrow installed: parquet output works")
        except ImportError:
            pass
        args += ["-o", str(tmp_path / "events.parquet")]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.startswith("error: ") and len(err.strip().splitlines()) == 1


def test_fit_command(run_file, tmp_path, capsys):
    path, series, _ = run_file
    other = tmp_path / "run12.h5"
    s2, _ = synthetic_series(300, seed=5)
    write_run(other, s2, n=12)
    png = tmp_path / "fig9.png"
    args = ["fit", str(path), str(other), "--bootstrap", "20", "--gof", "5", "--seed", "1",
            "--figure", str(png)]
    assert main(args) == 0
    out = capsys.readouterr().out
    assert "== N = 6" in out and "== N = 12" in out and "== pooled" in out
    assert "tau = " in out and "x_c = " in out and "alpha = " in out and "Vuong" in out
    assert png.stat().st_size > 1000 and png.read_bytes()[:4] == b"\x89PNG"
    # from an event table, as JSON
    csv = tmp_path / "events.csv"
    assert main(["detect", str(path), "--bootstrap", "0", "-o", str(csv)]) == 0
    capsys.readouterr()
    assert main(["fit", str(csv), "--json", "--bootstrap", "20", "--gof", "0", "--seed", "2"]) == 0
    res = json.loads(capsys.readouterr().out)
    assert len(res) == 1 and res[0]["label"] == "N = 6"
    t = res[0]["truncated_power_law"]
    assert t["tau_ci"][0] < t["tau"] < t["tau_ci"][1]
    assert 0.5 < t["tau"] < 0.9 and 3.0 < t["x_c"] < 8.0


def test_fit_bad_input(tmp_path, capsys):
    bad = tmp_path / "events.csv"
    bad.write_text("a,b\n1,2\n")
    assert main(["fit", str(bad)]) == 2
    assert "no column 'x'" in capsys.readouterr().err
    assert main(["fit", str(tmp_path / "missing.csv")]) == 2
    assert capsys.readouterr().err.startswith("error: ")
    assert main(["fit", str(tmp_path / "missing.h5")]) == 2
    assert capsys.readouterr().err.startswith("error: ")
    few = tmp_path / "few.csv"
    few.write_text("x\n1.0\n2.0\n")
    assert main(["fit", str(few)]) == 2
    assert "fewer than 10 events" in capsys.readouterr().err
    bad = tmp_path / "bad.csv"
    bad.write_text("x\n1.0\nfoo\n-2\n3\n")  # a non-number and a negative size: refused, naming the file
    assert main(["fit", str(bad)]) == 2
    assert "bad.csv: 2 of its 4 values of x" in capsys.readouterr().err


def test_detect_and_fit_print_the_same_errors_twice(tmp_path, capsys):
    # the bootstraps are seeded by default: the same file gives the same printout
    from simcore import protocols
    from simcore.system import SystemParams
    from avalanche.cli import main as cli_main

    path = tmp_path / "run.h5"
    protocols.steady_shear(path, SystemParams(n=8, seed=1), rate=1e-3, strain=4.0)
    outs = []
    for _ in range(2):
        assert cli_main(["detect", str(path), "--json", "--bootstrap", "50"]) == 0
        assert cli_main(["fit", str(path), "--bootstrap", "20", "--gof", "0"]) == 0
        outs.append(capsys.readouterr().out)
    assert outs[0] == outs[1]


@pytest.mark.parametrize("argv", [
    ["detect", "RUN", "-o", "missing_dir/ev.csv"],
    ["fit", "RUN", "--figure", "missing_dir/f.png"],
    ["table1", "--sizes", "6", "--out-dir", "AFILE/x"],
    ["table1", "--sizes", "6", "--scheduler", "tcp://127.0.0.1:1"],
    ["melt", "--scheduler", "127.0.0.1:1"],
    ["table1", "--sizes", "6", "--out-dir", "DONE"],  # holds a table1.csv: --overwrite replaces it
    ["melt", "--out-dir", "DONE"],
    ["flow", "--fit-max-rate", "0"],
    ["fit", "RUN", "--figure", "f.txt"],
    ["fit", "RUN", "--figure", "AFILE"],  # no suffix
    ["fit", "RUN", "--figure", "DONE/fig.png"],  # exists: --overwrite replaces it
    ["fit", "RUN", "--bins-per-decade", "0"],
    ["fit", "RUN", "--bootstrap", "-1"],
    ["fit", "RUN", "--gof", "-3"],
    ["fit", "RUN", "--xmin", "-1"],
    ["fit", "RUN", "--xmin", "nan"],
    ["fit", "RUN", "--threshold-factor", "nan"],
    ["detect", "RUN", "--threshold-factor", "nan"],
    ["detect", "RUN", "--skip-strain", "nan"],
    ["fit", "RUN", "--skip-strain", "-1"],
    ["fit", "EVENTS", "--threshold-factor", "8"],  # event tables only: the factor would do nothing
    ["detect", "RUN", "--method", "events", "--blocks", "10"],
    ["flow", "--aspect", "2"],  # without --stresses
])
def test_outputs_and_scheduler_are_checked_before_any_work(tmp_path, capsys, monkeypatch, argv):
    """One error line and exit 2, before the run file is read or any run starts (issue 14, item 3)."""
    from avalanche.cli import main

    monkeypatch.chdir(tmp_path)
    (tmp_path / "AFILE").write_text("a file, not a directory")
    (tmp_path / "DONE").mkdir()
    for name in ("table1.csv", "melt.csv", "fig.png"):
        (tmp_path / "DONE" / name).write_text("an earlier result")
    argv = [a.replace("RUN", str(tmp_path / "absent.h5")).replace("EVENTS", str(tmp_path / "absent.csv")) for a in argv]
    rc = main(argv + (["--runs-dir", str(tmp_path / "runs")] if argv[0] in ("table1", "melt") else []))
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and err[0].startswith("error:")
    assert "absent." not in err[0] and not (tmp_path / "runs").exists()


def test_fit_refuses_the_same_input_twice(tmp_path, capsys):
    from avalanche.cli import main

    x = sample_truncated_powerlaw(200, 0.7, 5.0, 0.05, rng=np.random.default_rng(0))
    pd.DataFrame({"x": x}).to_csv(tmp_path / "ev.csv", index=False)
    rc = main(["fit", str(tmp_path / "ev.csv"), str(tmp_path / ".." / tmp_path.name / "ev.csv")])
    err = capsys.readouterr().err.strip().splitlines()
    assert rc == 2 and len(err) == 1 and "twice" in err[0]


def test_fit_refuses_a_run_and_its_own_events_table(run_file, tmp_path, capsys):
    """A run file and the table detected from it (or a copy of the run) hold the same events: refused, naming
    both; a different run beside it is pooled."""
    import shutil

    from avalanche.cli import main

    path, _, _ = run_file
    csv = tmp_path / "events.csv"
    assert main(["detect", str(path), "--bootstrap", "0", "-o", str(csv)]) == 0
    fp = pd.read_csv(csv)["run"].unique()
    assert fp.size == 1 and len(fp[0]) == 16
    copy = tmp_path / "copy.h5"
    shutil.copy(path, copy)
    for pair in ([path, csv], [csv, copy], [path, copy]):
        capsys.readouterr()
        assert main(["fit", *map(str, pair), "--bootstrap", "0", "--gof", "0"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "same run" in err[0] and "pooled twice" in err[0]
        assert str(pair[0]) in err[0] and str(pair[1]) in err[0]
    other = tmp_path / "run12.h5"
    s2, _ = synthetic_series(300, seed=5)
    write_run(other, s2, n=12)
    assert main(["fit", str(csv), str(other), "--bootstrap", "0", "--gof", "0"]) == 0


def test_a_fingerprint_of_digits_only_is_read_as_a_string(run_file, tmp_path, capsys, monkeypatch):
    """A fingerprint such as 0012345678901234 must not become the number 12345678901234 when read back."""
    from avalanche import cmd_detect
    from avalanche.cli import main

    monkeypatch.setattr(cmd_detect, "run_fingerprint", lambda series: "0012345678901234")
    path, _, _ = run_file
    csv = tmp_path / "events.csv"
    assert main(["detect", str(path), "--bootstrap", "0", "-o", str(csv)]) == 0
    capsys.readouterr()
    assert main(["fit", str(path), str(csv), "--bootstrap", "0", "--gof", "0"]) == 2
    assert "same run (fingerprint 0012345678901234)" in capsys.readouterr().err


def test_detect_warns_on_an_incomplete_run(tmp_path, capsys):
    from avalanche.cli import main
    from simcore import protocols
    from simcore.protocols import Recording
    from simcore.system import SystemParams

    class Stop(Exception):
        pass

    def stop(runner):
        raise Stop

    path = tmp_path / "cut.h5"
    with pytest.raises(Stop):
        protocols.steady_shear(path, SystemParams(n=6, seed=1), rate=1e-2, strain=2.0,
                               record=Recording(stride=10), progress=stop)
    rc = main(["detect", str(path), "--bootstrap", "10"])
    err = capsys.readouterr().err
    assert rc == 0 and "warning:" in err and "incomplete" in err and "--resume" in err


def test_debug_may_follow_the_command(tmp_path):
    from avalanche.cli import main

    for argv in (["--debug", "detect", str(tmp_path / "no.h5")], ["detect", str(tmp_path / "no.h5"), "--debug"]):
        with pytest.raises(FileNotFoundError):
            main(argv)
    assert main(["detect", str(tmp_path / "no.h5")]) == 2


def test_fit_refuses_a_run_beside_a_longer_copy_of_it(tmp_path, capsys):
    """A run and a longer copy of it (resumed, or run again to a larger strain) share their first samples:
    their common events would be pooled twice, so fit refuses them, from run files and from tables; a table
    without fingerprints is pooled with a warning."""
    from avalanche.cli import main

    s, _ = synthetic_series(600, seed=3)
    short, long_ = tmp_path / "short.h5", tmp_path / "long.h5"
    write_run(short, s.iloc[:300].reset_index(drop=True), n=12)
    write_run(long_, s, n=12)
    csv = tmp_path / "long.csv"
    assert main(["detect", str(long_), "--bootstrap", "0", "-o", str(csv)]) == 0
    assert pd.read_csv(csv, dtype=str)["run_start"].nunique() == 1
    for pair in ([short, long_], [short, csv]):
        capsys.readouterr()
        assert main(["fit", *map(str, pair), "--bootstrap", "0", "--gof", "0"]) == 2
        err = capsys.readouterr().err.strip().splitlines()
        assert len(err) == 1 and "longer copy" in err[0] and str(pair[0]) in err[0] and str(pair[1]) in err[0]
    bare = tmp_path / "bare.csv"
    pd.read_csv(csv)[["x"]].to_csv(bare, index=False)
    capsys.readouterr()
    assert main(["fit", str(short), str(bare), "--bootstrap", "0", "--gof", "0"]) == 0
    assert "has no column 'run'" in capsys.readouterr().err
