"""avalanche.Run on tiny real run files, and the frames' wrapped flag (issue 14, items 5 and 6)."""
import dataclasses
import shutil

import h5py
import numpy as np
import pandas as pd
import pytest

from analysis import ContactNetwork, Coordination, NonaffineField, RigidClusters
from avalanche import Frame, Run
from avalanche.run import FrameIndexError
from simcore import protocols, runfile
from simcore.protocols import Recording
from simcore.system import SystemParams


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("runs")
    shear, step, ramp = d / "shear.h5", d / "step.h5", d / "ramp.h5"
    protocols.steady_shear(shear, SystemParams(n=6, seed=1), rate=1e-2, strain=1.5,
                           record=Recording(stride=10, frame_every=30))
    protocols.step_strain(step, SystemParams(n=6, seed=1), gamma=1e-3, t_end=20.0)
    protocols.stress_ramp(ramp, SystemParams(n=5, seed=1), stress_step=5e-3, max_points=2)
    return {"shear": shear, "step": step, "ramp": ramp}


def _strip_wrapped(src, dst):
    shutil.copy(src, dst)
    with h5py.File(dst, "r+") as f:
        del f["particles/bubbles/position"].attrs["wrapped"]
    return dst


def test_files_say_whether_their_frames_are_wrapped(files, tmp_path):
    assert runfile.read_box(files["shear"])["frames_wrapped"] is False
    assert runfile.read_box(files["step"])["frames_wrapped"] is False
    assert runfile.read_box(files["ramp"])["frames_wrapped"] is True
    with h5py.File(files["shear"], "r") as f:
        assert f["particles/bubbles/position"].attrs["wrapped"] == np.False_
    # files written before the attribute: unwrapped unless a stress ramp
    assert runfile.read_box(_strip_wrapped(files["shear"], tmp_path / "old_shear.h5"))["frames_wrapped"] is False
    assert runfile.read_box(_strip_wrapped(files["ramp"], tmp_path / "old_ramp.h5"))["frames_wrapped"] is True
    _, _, value = runfile.read_frames(files["ramp"])
    L = runfile.read_box(files["ramp"])["edges"][0]
    assert value[..., 0].min() >= 0 and value[..., 0].max() < L


def test_run_reads_parameters_series_and_frames(files):
    run = Run(files["shear"])
    assert run.parameters["protocol"] == run.protocol == "steady-shear" and run.complete and run.n == 6
    s = run.series
    assert isinstance(s, pd.DataFrame) and list(s.columns) == ["step", "t", "strain", "E", "sigma", "P"]
    assert s["t"].dtype == np.float64 and len(s) > 10 and s["strain"].iloc[-1] == pytest.approx(1.5)
    assert run.n_frames == runfile.read_box(files["shear"])["n_frames"] > 2
    step, time, raw = runfile.read_frames(files["shear"], -1)
    f = run.frame(-1)
    assert isinstance(f, Frame) and f.index == run.n_frames - 1 and f.step == step and f.time == time
    assert f.pos.dtype == np.float64 and f.pos.shape == (36, 2) and f.dim == 2
    assert np.all((f.pos[:, 0] >= 0) & (f.pos[:, 0] < f.L)) and np.all(f.image[:, 1] == 0)
    assert np.array_equal(f.unwrapped, raw) or np.allclose(f.unwrapped, raw, rtol=0, atol=1e-12)
    assert np.abs(f.image).max() > 0  # the stored frame is unwrapped: bubbles crossed the period
    assert f.strain == pytest.approx(1.5) and run.frame(0).strain == 0.0
    assert (f.L, f.H) == (run.L, run.H) == (run.parameters["L"], run.parameters["H"])
    assert np.array_equal(f.role, runfile.read_bubbles(files["shear"])["role"])
    r = repr(run)
    assert "steady-shear" in r and f"{run.n_frames} frames" in r and "n=6" in r
    assert "frame" in repr(f) and "strain=" in repr(f)


def test_frames_are_frozen(files):
    f = Run(files["shear"]).frame(0)
    with pytest.raises(dataclasses.FrozenInstanceError):
        f.L = 1.0
    with pytest.raises(ValueError):
        f.pos[0, 0] = 1.0


def test_run_errors_are_clear(files, tmp_path):
    with pytest.raises(FileNotFoundError, match="no such run file"):
        Run(tmp_path / "missing.h5")
    (tmp_path / "text.h5").write_text("not hdf5")
    with pytest.raises(ValueError, match="not an HDF5 file"):
        Run(tmp_path / "text.h5")
    with h5py.File(tmp_path / "other.h5", "w") as f:
        f["x"] = 1
    with pytest.raises(ValueError, match="not a bubble-model run file"):
        Run(tmp_path / "other.h5")
    run = Run(files["shear"])
    for k in (run.n_frames, -run.n_frames - 1):
        with pytest.raises(ValueError, match=f"holds {run.n_frames} frames.*no frame {k}"):
            run.frame(k)
    with pytest.raises(FrameIndexError):
        run.contacts(run.n_frames)
    with pytest.raises(TypeError, match="integer"):
        run.frame(1.0)
    ramp = Run(files["ramp"])  # a ramp's branches start from its equilibrium
    np.testing.assert_array_equal(ramp.reference().pos.shape, ramp.frame(0).pos.shape)
    with pytest.raises(ValueError, match="skip_strain"):
        run.events(skip_strain=100.0)


def test_analysis_classes_take_a_frame(files):
    run = Run(files["shear"])
    f = run.frame(-1)
    arrays = (f.unwrapped, f.radius, f.role, f.L)
    assert ContactNetwork().compute(f).n_contacts == ContactNetwork().compute(*arrays).n_contacts
    c1, c2 = Coordination().compute(f), Coordination().compute(*arrays)
    assert (c1.Z, c1.Z_nr) == (c2.Z, c2.Z_nr)
    r1, r2 = RigidClusters().compute(f), RigidClusters().compute(*arrays)
    assert (r1.n_clusters, r1.n_floppy, r1.spanning) == (r2.n_clusters, r2.n_floppy, r2.spanning)
    assert np.array_equal(r1.bond_cluster, r2.bond_cluster)
    contacts = run.contacts(-1)
    assert len(contacts) == ContactNetwork().compute(f).n_contacts
    assert {"i", "j", "overlap", "force", "rx", "ry"} <= set(contacts.columns) and (contacts["i"] < contacts["j"]).all()
    ref = run.system()
    assert np.array_equal(ref.pos, run.reference().pos) and ref.params.n == 6
    s = run.system(-1)
    assert np.array_equal(s.pos, f.pos) and s.L == pytest.approx(f.L) and s.H == pytest.approx(f.H)
    assert Coordination().compute(s).Z == c1.Z
    with pytest.raises(ValueError, match="alone"):
        Coordination().compute(f, f.radius)


def test_step_strain_reference_is_the_configuration_before_the_step(files):
    run = Run(files["step"])
    ref, after, end = run.reference(), run.frame(0), run.frame(-1)
    gamma = run.parameters["gamma"]
    assert ref.strain == 0.0 and ref.index is None and after.step == 0 and end.strain == pytest.approx(gamma)
    # frame 0 is right after the affine step, not before it
    y = ref.unwrapped[:, 1]
    assert np.allclose(after.unwrapped[:, 0] - ref.unwrapped[:, 0], gamma * (y - 0.5 * run.H), atol=1e-12)
    good = NonaffineField().compute(ref, end)
    assert good.gamma == pytest.approx(gamma)
    wrong = NonaffineField().compute(after.pos, end.pos, end.radius, end.role, end.L, end.H, gamma)
    assert good.nonaffinity < 0.7 < wrong.nonaffinity


def test_events_of_a_run(files):
    run = Run(files["shear"])
    ev = run.events()
    assert isinstance(ev, pd.DataFrame) and {"dE", "x"} <= set(ev.columns) and ev.attrs["e_b"] > 0
    assert len(run.events(skip_strain=0.5)) <= len(ev)


def test_stress_ramp_series_carry_the_ramp_observables(files):
    run = Run(files["ramp"])
    s = run.series
    assert {"applied_stress", "slip", "iterations"} <= set(s.columns) and len(s) == run.n_frames
    f = run.frame(0)
    assert run.frames_wrapped and not f.image.any() and f.strain == s["strain"].iloc[0]
    s["E"] = 0.0
    assert (run.series["E"] != 0).any()  # a fresh copy at every access
