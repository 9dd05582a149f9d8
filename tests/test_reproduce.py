"""The reproduction commands end to end on tiny runs, the sweep runner, and the transition fits.

Everything writes under ``tmp_path``.  The long comparison with the paper's melting point is
behind ``-m validate``.
"""
from __future__ import annotations

import os

import numpy as np
import pandas as pd
import pytest

from avalanche import reproduce as rp
from avalanche import cmd_melt, cmd_table1
from avalanche.cli import build_parser, main
from avalanche.sweep import Task, run_status, run_sweep, run_task
from simcore.system import SystemParams

TABLE_COLUMNS = {"n", "runs", "strain", "n_events", "rate", "rate_err", "mean", "mean_err", "std",
                 "std_err", "median", "median_err", "e_b", "e_b_err", "tau", "tau_lo", "tau_hi", "x_c",
                 "x_c_lo", "x_c_hi"}
MELT_COLUMNS = {"n", "w", "phi", "seed", "G", "G_spread", "P", "Z", "Z_nr", "rattler_fraction", "tau_r",
                "tau_r_err", "relaxed", "spanning", "rigid_largest", "status", "wall_s", "Z_cut", "Z_cut_nr"}


def test_reference_files_hold_the_papers_numbers():
    t = rp.read_reference("table1")
    assert list(t["n"]) == [6, 12, 18, 30]
    assert list(t["strain"]) == [116, 40.0, 22.8, 11.2]
    # R_e = N_e / ((N^2 - 2N) gamma_m): the paper's columns agree with each other, except
    # N = 12, where 1763 / (120 * 40.0) = 0.367, not the printed 0.376 (a typo in the paper:
    # transposed digits of 0.367, or N_e / gamma_m misprinted); kept as printed.
    rate = t["n_events"] / ((t["n"] ** 2 - 2 * t["n"]) * t["strain"])
    ok = t["n"] != 12
    np.testing.assert_allclose(rate[ok], t["rate"][ok], rtol=2e-3)
    assert rate[t["n"] == 12].iloc[0] == pytest.approx(0.367, abs=5e-4)
    m = rp.read_reference("melting")
    assert set(m["w"]) == {0.75, 0.10}


def test_table1_end_to_end_and_skip_on_rerun(tmp_path, capsys):
    argv = ["table1", "--sizes", "6", "--strain-scale", "0.01", "--scheduler", "serial",
            "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out"),
            "--bootstrap", "50", "--fit-bootstrap", "10"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "N6-seed0: run" in out
    assert "beside Durian (1997)" in out
    # our R_e beside the paper's 0.542, and the difference in units of our error
    line = next(ln for ln in out.splitlines() if "R_e" in ln and "±" in ln)
    assert "0.542" in line and line.split()[-1].lstrip("+-").replace(".", "").isdigit()
    tab = pd.read_csv(tmp_path / "out" / "table1.csv")
    assert TABLE_COLUMNS <= set(tab.columns)
    assert tab["n"].tolist() == [6]
    assert tab["strain"].iloc[0] == pytest.approx(1.16, rel=1e-6)
    assert tab["n_events"].iloc[0] > 0 and tab["rate_err"].iloc[0] > 0
    assert (tmp_path / "out" / "fig9.png").stat().st_size > 0
    assert (tmp_path / "out" / "table1_fits.csv").exists()
    run = tmp_path / "runs" / "table1" / "N06_seed0_strain1.16.h5"
    mtime = run.stat().st_mtime_ns
    written = {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").iterdir()}
    assert set(written) == set(cmd_table1.outputs(build_parser().parse_args(argv)))
    assert main(argv) == 2  # the tables are there: refused before any work
    assert "pass --overwrite" in capsys.readouterr().err
    assert {p.name: p.stat().st_mtime_ns for p in (tmp_path / "out").iterdir()} == written
    assert main(argv + ["--overwrite"]) == 0
    out2 = capsys.readouterr().out
    assert "N6-seed0: skipped" in out2
    assert run.stat().st_mtime_ns == mtime
    pd.testing.assert_frame_equal(pd.read_csv(tmp_path / "out" / "table1.csv").drop(columns="run_wall_s"),
                                  tab.drop(columns="run_wall_s"))


def test_table1_usage_errors(tmp_path, capsys):
    out = ["--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out")]
    assert main(["table1", "--sizes", "2", *out]) == 2
    assert "error: --sizes" in capsys.readouterr().err
    assert main(["table1", "--strain-scale", "0", *out]) == 2
    assert "--strain-scale" in capsys.readouterr().err
    assert main(["table1", "--skip-strain", "nan", *out]) == 2
    assert "--skip-strain" in capsys.readouterr().err
    assert not any(tmp_path.iterdir())


def _tiny_task(tmp_path, name="tiny"):
    return Task(name=name, path=str(tmp_path / f"{name}.h5"), protocol="steady-shear",
                params=SystemParams(n=4, phi=1.0, w=0.75, seed=3), options=(("rate", 1e-4), ("strain", 0.01)))


def test_a_run_stopped_at_a_failed_step_is_reported_not_rerun(tmp_path):
    from simcore.settings import IntegratorSettings

    t = Task(name="bu", path=str(tmp_path / "bu.h5"), protocol="steady-shear", params=SystemParams(n=6),
             settings=IntegratorSettings(integrator="euler", dt=3.0, stability="off"),
             options=(("rate", 1e-2), ("strain", 1.0)))
    first = run_task(t)
    assert first.status == "failed" and "BlowUpError" in first.error
    assert run_status(t.path) == "stopped"
    mtime = os.stat(t.path).st_mtime_ns
    again = run_task(t)
    assert again.status == "failed" and "stopped at a failed step" in again.error
    assert os.stat(t.path).st_mtime_ns == mtime  # not run again


def test_broken_file_is_restarted_and_complete_one_skipped(tmp_path):
    t = _tiny_task(tmp_path)
    with open(t.path, "wb") as f:
        f.write(b"not an hdf5 file")
    assert run_status(t.path) == "broken"
    r = run_task(t)
    assert r.status == "restarted", r.error
    assert run_status(t.path) == "complete"
    assert run_task(t).status == "skipped"
    bad = Task(name="bad", path=str(tmp_path / "bad.h5"), protocol="steady-shear",
               params=SystemParams(n=4, phi=1.0, w=0.75, seed=3), options=(("rate", -1.0), ("strain", 0.01)))
    rb = run_task(bad)
    assert rb.status == "failed" and "rate" in rb.error


def test_sweep_rejects_duplicate_files(tmp_path):
    t = _tiny_task(tmp_path)
    with pytest.raises(ValueError, match="same run file"):
        run_sweep([t, Task(**{**t.__dict__, "name": "other"})], scheduler="serial", progress=False)


def test_dask_local_cluster_one_worker(tmp_path):
    distributed = pytest.importorskip("distributed")
    del distributed
    t = _tiny_task(tmp_path, "dask")
    try:
        res = run_sweep([t], workers=1, progress=False)
    except (OSError, TimeoutError, RuntimeError) as exc:  # no sockets / processes in this sandbox
        pytest.skip(f"a Dask LocalCluster cannot start here: {exc}")
    assert res[0].status == "run", res[0].error
    assert res[0].worker and int(res[0].worker.rsplit(":", 1)[1]) != os.getpid()
    assert run_status(t.path) == "complete"


def test_melt_end_to_end_tiny(tmp_path, capsys):
    argv = ["melt", "--n", "6", "--widths", "0.75", "--phi", "0.6", "0.9", "1.0", "--t-end", "300",
            "--scheduler", "serial", "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out"),
            "--bootstrap", "20"]
    assert main(argv) == 0
    out = capsys.readouterr().out
    assert "Melting transition" in out
    assert sorted(p.name for p in (tmp_path / "out").iterdir()) == sorted(cmd_melt.outputs(build_parser().parse_args(argv)))
    df = pd.read_csv(tmp_path / "out" / "melt.csv")
    assert MELT_COLUMNS <= set(df.columns)
    assert len(df) == 3 and len(set(df["seed"])) == 3  # a new realisation per point
    g = dict(zip(df["phi"], df["G"]))
    assert g[1.0] > 0.05  # paper Fig. 4: G ~ 0.1 to 0.2 in the dry limit
    assert abs(g[0.6]) < 1e-3 * g[1.0]
    z = dict(zip(df["phi"], df["Z"]))
    assert z[1.0] > 4.0 and z[0.6] < 1.0
    assert df.loc[df["phi"] == 0.6, "Z_cut"].iloc[0] <= z[0.6]
    assert bool(df.loc[df["phi"] == 1.0, "spanning"].iloc[0])
    assert not bool(df.loc[df["phi"] == 0.6, "spanning"].iloc[0])
    for f in ("fig1.png", "fig4.png", "fig5.png", "melt_fits.csv"):
        assert (tmp_path / "out" / f).stat().st_size > 0


def test_fit_modulus_recovers_synthetic_transition():
    rng = np.random.default_rng(1)
    phi = np.linspace(0.78, 1.0, 23)
    G = 0.4 * np.clip(phi - 0.84, 0, None) ** 0.6
    G_noisy = G * (1 + 0.03 * rng.standard_normal(phi.size))
    f = rp.fit_modulus(phi, G_noisy, n_boot=30, rng=2)
    assert f["phi_c"] == pytest.approx(0.84, abs=0.006)
    assert f["theta"] == pytest.approx(0.6, abs=0.1)
    assert f["phi_c_lo"] <= f["phi_c"] <= f["phi_c_hi"]
    z = 3.8 + 10 * np.clip(phi - 0.84, 0, None)
    P = 0.05 * z * np.clip(phi - 0.84, 0, None)
    fp = rp.fit_pressure(phi, z, P, n_boot=20, rng=3)
    assert fp["phi_c"] == pytest.approx(0.84, abs=1e-4) and fp["slope"] == pytest.approx(0.05, rel=1e-3)
    rig = phi > 0.845
    fz = rp.fit_modulus_vs_z(z[rig], 0.03 * (z[rig] - 3.75), n_boot=20, rng=4)
    assert fz["Z_c"] == pytest.approx(3.75, abs=1e-6)


def test_spanning_threshold():
    phi = np.array([0.80, 0.82, 0.84, 0.85, 0.86, 0.90])
    s = rp.spanning_threshold(phi, [False, False, True, False, True, True])
    assert s["errors"] == 1
    assert s["phi_span_first"] == 0.84 and s["phi_nonspan_last"] == 0.85
    assert 0.82 < s["phi_span"] < 0.86
    clean = rp.spanning_threshold(phi, phi > 0.845)
    assert clean["errors"] == 0 and clean["phi_span"] == pytest.approx(0.845)


def test_pool_runs_joins_strain_and_events():
    def one(g0, k):
        s = pd.DataFrame({"time": np.arange(5.0) + 100 * k, "strain": g0 + 0.1 * np.arange(5), "energy": 1.0})
        e = pd.DataFrame({"start": [1], "end": [2], "strain_start": [g0 + 0.1], "strain_end": [g0 + 0.2],
                          "time_start": [1.0 + 100 * k], "time_end": [2.0 + 100 * k], "dE": [0.1]})
        return s, e

    s, e = rp.pool_runs([one(0.0, 0), one(3.0, 1)])
    assert np.all(np.diff(s["strain"]) >= -1e-12) and s["strain"].iloc[-1] == pytest.approx(0.8)
    assert e["strain_start"].tolist() == pytest.approx([0.1, 0.5])
    assert e["start"].tolist() == [1, 6]


@pytest.mark.validate
def test_melting_point_near_the_papers(tmp_path):
    """N = 20, w = 0.75, 11 phi: phi_c within 0.02 of 0.835, theta within [0.2, 1.0] (a few minutes)."""
    argv = ["melt", "--widths", "0.75", "--phi", "0.80", "0.82", "0.83", "0.84", "0.85", "0.86", "0.88", "0.90",
            "0.93", "0.96", "1.0", "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out")]
    assert main(argv) == 0
    f = pd.read_csv(tmp_path / "out" / "melt_fits.csv").iloc[0]
    assert abs(f["G_phi_c"] - 0.835) < 0.02
    assert 0.2 < f["G_theta"] < 1.0


def test_table1_takes_an_integrator_and_refuses_a_bad_one_before_any_work(tmp_path, capsys):
    from simcore.settings import IntegratorSettings

    st = IntegratorSettings(integrator="rosenbrock", tol=1e-4)
    tasks = rp.shear_tasks(tmp_path, [6], settings=st)
    assert tasks[0].settings == st
    rc = main(["table1", "--sizes", "6", "--integrator", "rosenbrock", "--tol", "0", "--runs-dir",
               str(tmp_path / "runs"), "--out-dir", str(tmp_path)])
    assert rc == 2 and "tol" in capsys.readouterr().err and not (tmp_path / "runs").exists()


def test_table1_takes_a_step_and_refuses_a_bad_one_before_any_work(tmp_path, capsys):
    import argparse

    from avalanche.cmd_table1 import TABLE1_TOL, _settings
    from simcore.settings import default_settings

    st = _settings(argparse.Namespace(integrator="euler", tol=None, dt=0.25, rate=1e-5))
    assert (st.integrator, st.dt) == ("euler", 0.25)
    # the default at the paper's rate: rkc at Table I's tolerance; at a fast rate the fixed step
    st = _settings(argparse.Namespace(integrator=None, tol=None, dt=None, rate=1e-5))
    assert (st.integrator, st.tol) == ("rkc", TABLE1_TOL)
    assert _settings(argparse.Namespace(integrator="rkc", tol=3e-4, dt=None, rate=1e-5)).tol == 3e-4
    assert _settings(argparse.Namespace(integrator="rkc", tol=None, dt=0.5, rate=1e-5)).tol == TABLE1_TOL
    assert _settings(argparse.Namespace(integrator=None, tol=None, dt=0.05, rate=1e-5)).integrator == "trapezoid-jacobi"
    st = _settings(argparse.Namespace(integrator=None, tol=None, dt=None, rate=1e-3))
    assert st == default_settings(2, rate=1e-3)
    rc = main(["table1", "--sizes", "6", "--integrator", "euler", "--dt", "-0.1", "--runs-dir",
               str(tmp_path / "runs"), "--out-dir", str(tmp_path)])
    assert rc == 2 and "dt" in capsys.readouterr().err and not (tmp_path / "runs").exists()
    rc = main(["table1", "--sizes", "6", "--integrator", "euler", "--tol", "1e-5", "--runs-dir",
               str(tmp_path / "runs"), "--out-dir", str(tmp_path)])  # a tolerance the fixed step would ignore
    assert rc == 2 and "tol does not apply" in capsys.readouterr().err and not (tmp_path / "runs").exists()


def test_table1_takes_local_steps_by_size_and_the_sweep_expects_them(tmp_path, capsys):
    import argparse

    from avalanche.cmd_table1 import _settings
    from avalanche.sweep import Task, _dynamics
    from simcore.protocols import Recording
    from simcore.system import SystemParams

    ns = dict(integrator=None, tol=None, dt=None, rate=1e-5)
    n18, n30 = SystemParams(n=18).n_bulk, SystemParams(n=30).n_bulk
    assert not _settings(argparse.Namespace(**ns, local_steps=None), n18).local_steps
    assert _settings(argparse.Namespace(**ns, local_steps=None), n30).local_steps
    assert not _settings(argparse.Namespace(**ns, local_steps=False), n30).local_steps
    assert _settings(argparse.Namespace(**ns, local_steps=True), n18).local_steps
    rc = main(["table1", "--sizes", "6", "--integrator", "euler", "--no-local-steps", "--runs-dir",
               str(tmp_path / "runs"), "--out-dir", str(tmp_path)])
    assert rc == 2 and "--no-local-steps does not apply" in capsys.readouterr().err
    assert not (tmp_path / "runs").exists()

    def expected(n, **opts):
        return _dynamics(Task(name="t", path=str(tmp_path / "t.h5"), protocol="steady-shear",
                              params=SystemParams(n=n), settings=None,
                              options=tuple({"rate": 1e-5, "strain": 1.0, **opts}.items())))["local_steps"]

    assert expected(30) and not expected(18) and not expected(30, record=Recording(frame_every=10))


def test_table1_builder_same_tables_whatever_the_order_of_the_sizes(tmp_path):
    """Each size draws its bootstraps from streams of its own: adding the sizes in another order (as the
    command line does, as their runs finish) gives the same tables to the bit, and so does table1()."""
    argv = ["table1", "--sizes", "6", "12", "--strain-scale", "0.005", "--scheduler", "serial", "--no-figure",
            "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out"),
            "--bootstrap", "40", "--fit-bootstrap", "8", "--seed", "7"]
    assert main(argv) == 0
    paths = {n: sorted(str(p) for p in (tmp_path / "runs" / "table1").glob(f"N{n:02d}_*.h5")) for n in (6, 12)}
    kw = dict(n_boot=40, fit_boot=8, rng=7)
    out = []
    for order in ((6, 12), (12, 6)):
        b = rp.Table1Builder(**kw)
        for n in order:
            b.add(n, paths[n])
        out.append(b.result())
    out.append(rp.table1(paths, **kw))
    for rows, fits, groups, _ in out[1:]:
        pd.testing.assert_frame_equal(rows, out[0][0])
        pd.testing.assert_frame_equal(fits, out[0][1])
        assert [g[0] for g in groups] == ["N = 6", "N = 12"]
    written = pd.read_csv(tmp_path / "out" / "table1.csv")
    np.testing.assert_array_equal(written["mean_err"], out[0][0]["mean_err"])
    with pytest.raises(ValueError, match="added twice"):
        b.add(6, paths[6])


def test_table1_analyses_a_size_once_its_runs_are_written_and_a_core_is_free(monkeypatch):
    """cmd_table1._Analyse hands a size over when all its runs are done and fewer runs are going on than
    cores; a size with a failed run waits for the end (its other runs only)."""
    from types import SimpleNamespace

    monkeypatch.setattr(cmd_table1.os, "cpu_count", lambda: 2)

    from avalanche.sweep import TaskResult

    class Builder:
        def __init__(self):
            self.added = []

        def add(self, n, paths):
            self.added.append((n, list(paths)))

    tasks = [SimpleNamespace(path=f"N{n}-s{k}.h5", params=SimpleNamespace(n=n)) for n in (30, 18, 6) for k in (0, 1)]
    b = Builder()
    a = cmd_table1._Analyse(tasks, b, None, 2)
    finish = [("N6-s0.h5", "run"), ("N6-s1.h5", "run"), ("N18-s0.h5", "failed"), ("N18-s1.h5", "run"),
              ("N30-s0.h5", "run")]
    seen = []
    for k, (path, status) in enumerate(finish, 1):
        a(k, len(tasks), TaskResult(path, path, status, 1.0))
        seen.append([n for n, _ in b.added])
    assert seen == [[], [], [], [], [6]]  # one run left of six, on two workers: a core is free
    a(6, len(tasks), TaskResult("N30-s1.h5", "N30-s1.h5", "run", 1.0))
    assert [n for n, _ in b.added] == [6, 30]
    a.rest({6: ["N6-s0.h5", "N6-s1.h5"], 18: ["N18-s1.h5"], 30: ["N30-s0.h5", "N30-s1.h5"]})
    assert b.added[-1] == (18, ["N18-s1.h5"]) and len(b.added) == 3
    serial = cmd_table1._Analyse(tasks[4:], Builder(), "serial", None)
    serial(1, 2, TaskResult("N6-s0.h5", "N6-s0.h5", "run", 1.0))
    serial(2, 2, TaskResult("N6-s1.h5", "N6-s1.h5", "run", 1.0))
    assert [n for n, _ in serial.builder.added] == [6]
    one = cmd_table1._Analyse(tasks, Builder(), None, 1)  # one worker on two cores: at once
    one(1, len(tasks), TaskResult("N6-s0.h5", "N6-s0.h5", "run", 1.0))
    one(2, len(tasks), TaskResult("N6-s1.h5", "N6-s1.h5", "run", 1.0))
    assert [n for n, _ in one.builder.added] == [6]


def test_table1_an_analysis_that_fails_stops_no_run(tmp_path, capsys):
    """A size whose analysis fails (here: nothing left after --skip-strain) does not stop the sweep: every
    run is written, and the error comes after them, as a usage error."""
    argv = ["table1", "--sizes", "6", "12", "--strain-scale", "0.002", "--scheduler", "serial", "--no-figure",
            "--skip-strain", "100", "--runs-dir", str(tmp_path / "runs"), "--out-dir", str(tmp_path / "out"),
            "--bootstrap", "10", "--fit-bootstrap", "0"]
    assert main(argv) == 2
    cap = capsys.readouterr()
    assert sorted(p.name[:3] for p in (tmp_path / "runs" / "table1").glob("*.h5")) == ["N06", "N12"]
    assert "2 tasks: 2 run" in cap.out and "skipping" in cap.err
