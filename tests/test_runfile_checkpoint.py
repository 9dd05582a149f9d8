"""Checkpoints of run files by name (schema 2), schema-1 slots, and the run-file readers."""
from __future__ import annotations

import h5py
import numpy as np
import pytest

from simcore import runfile

SERIES = ("elastic_energy", "shear_stress", "pressure", "strain")
N, D = 6, 2


def _new(path):
    role = np.zeros(N, np.int8)
    role[:2], role[-2:] = -1, 1
    runfile.create(path, parameters={"n": 2, "protocol": "steady-shear", "gamma": None},
                   radius=np.linspace(0.5, 1.5, N), role=role, L=4.0, H=5.0, dim=D, observables=SERIES,
                   frames=True, equilibrium_position=np.arange(N * D, dtype=float).reshape(N, D))
    return runfile.Writer(path, SERIES, frames=True)


def _state(seed):
    """A structured record of float and int fields, with values whose bits matter."""
    names = [("t", "f8"), ("strain", "f8"), ("prev_energy", "f8"), ("step", "i8"), ("have_prev", "i8"),
             ("last_frame", "i8")]
    s = np.zeros(1, dtype=names)
    s["t"] = 0.1 + seed
    s["strain"] = -0.0
    s["prev_energy"] = np.nan
    s["step"] = 2**62 + seed
    s["have_prev"] = 1
    s["last_frame"] = -1
    return s


def _chunk(writer, k, checkpoint, extra=None):
    step = np.arange(3, dtype=np.int64) + 3 * k
    values = {name: np.full(3, float(i + k)) for i, name in enumerate(SERIES)}
    frames = (step[:1], step[:1] * 0.5, np.full((1, N, D), float(k)))
    writer.append(step, step * 0.5, values, frames, checkpoint, extra)


def _bits(a):
    return np.ascontiguousarray(a).view(np.uint8)


def test_checkpoint_by_name_reads_back_bitwise(tmp_path):
    path = tmp_path / "run.h5"
    w = _new(path)
    rng = np.random.default_rng(1)
    ck = {"state": _state(0), "pos": rng.normal(size=(N, D)), "pi": np.arange(7, dtype=np.int64),
          "scalar": np.float64(np.pi)}
    _chunk(w, 0, ck, {"note": "first"})
    ck2 = dict(ck, state=_state(1), pi=np.arange(11, dtype=np.int32))  # longer, and another dtype
    _chunk(w, 1, ck2, {"note": "second"})
    version, state, counts, extra = runfile.read_checkpoint(path)
    assert version == runfile.CHECKPOINT_SCHEMA == 3
    assert set(state) == set(ck2)
    for name in ck2["state"].dtype.names:
        assert np.array_equal(_bits(state["state"][name]), _bits(ck2["state"][name]))
    for k in ("pos", "pi", "scalar"):
        assert state[k].dtype == np.asarray(ck2[k]).dtype
        assert np.array_equal(_bits(state[k]), _bits(np.asarray(ck2[k])))
    assert list(counts) == [6, 2] and extra == {"note": "second"}
    with h5py.File(path, "r") as f:  # any HDF5 tool reads the fields by name
        slot = f["checkpoint/slot1"]
        assert int(f["checkpoint/current"][0]) == 1
        assert slot.attrs["checkpoint_schema"] == runfile.CHECKPOINT_SCHEMA
        assert slot["state"].dtype.names == ck2["state"].dtype.names
        assert slot["state"].fields(["step"])[0]["step"] == 2**62 + 1
        assert f["checkpoint/slot0"]["pi"].shape == (7,)


def test_schema1_slot_reads_as_version_1_and_is_replaced_slot_by_slot(tmp_path):
    path = tmp_path / "old.h5"
    w = _new(path)
    _chunk(w, 0, None)
    v1 = {"pos": np.ones((N, D)), "fp": np.arange(14.0), "ip": np.arange(13, dtype=np.int64),
          "fs": np.arange(20.0), "istate": np.arange(12, dtype=np.int64)}
    with h5py.File(path, "r+") as f:
        slot = f["checkpoint"].create_group("slot0")
        for k, v in v1.items():
            slot.create_dataset(k, data=v, maxshape=(None,) * v.ndim)
        slot["counts"] = np.array([3, 1], np.int64)
        slot["extra"] = np.frombuffer(b"{}".ljust(4096), np.uint8)
        f["checkpoint/current"][0] = 0
    version, state, counts, extra = runfile.read_checkpoint(path)
    assert version == 1 and set(state) == set(v1) and list(counts) == [3, 1] and extra == {}
    assert np.array_equal(state["ip"], v1["ip"])
    new = {"state": _state(2), "pos": np.zeros((N, D))}
    _chunk(w, 1, new)  # writes slot1; the old complete slot0 stays as it was
    assert runfile.read_checkpoint(path)[0] == runfile.CHECKPOINT_SCHEMA
    with h5py.File(path, "r") as f:
        assert "fp" in f["checkpoint/slot0"] and "checkpoint_schema" not in f["checkpoint/slot0"].attrs
    _chunk(w, 2, new)
    version, state, counts, _ = runfile.read_checkpoint(path)
    assert version == runfile.CHECKPOINT_SCHEMA and set(state) == {"state", "pos"} and list(counts) == [9, 3]


def test_checkpoint_refusals(tmp_path):
    path = tmp_path / "run.h5"
    w = _new(path)
    with pytest.raises(runfile.RunFileError, match="no checkpoint yet"):
        runfile.read_checkpoint(path)
    before = path.read_bytes()
    with pytest.raises(ValueError, match="at most 4096"):
        _chunk(w, 0, {"pos": np.zeros(3)}, {"x": "y" * 5000})
    with pytest.raises(ValueError, match="reserved"):
        _chunk(w, 0, {"counts": np.zeros(3)})
    assert path.read_bytes() == before  # refused before the file is opened
    _chunk(w, 0, {"pos": np.zeros(3)})
    with h5py.File(path, "r+") as f:
        f["checkpoint/slot0"].attrs["checkpoint_schema"] = runfile.CHECKPOINT_SCHEMA + 1
    with pytest.raises(runfile.RunFileError, match=f"schema {runfile.CHECKPOINT_SCHEMA + 1}"):
        runfile.read_checkpoint(path)


def test_readers(tmp_path):
    path = tmp_path / "run.h5"
    w = _new(path)
    _chunk(w, 0, None)
    _chunk(w, 1, None)
    obs = runfile.read_observables(path)
    assert list(obs) == ["step", "time", *sorted(SERIES)]
    assert list(obs["step"]) == list(range(6)) and list(obs["strain"]) == [3.0] * 3 + [4.0] * 3
    two = runfile.read_observables(path, ["strain"], optional=["pressure", "absent"])
    assert list(two) == ["step", "time", "strain", "pressure"]
    with pytest.raises(runfile.RunFileError, match="observables/absent"):
        runfile.read_observables(path, ["absent"])
    step, time, value = runfile.read_frames(path)
    assert list(step) == [0, 3] and value.shape == (2, N, D)
    step, time, last = runfile.read_frames(path, -1)
    assert step == 3 and time == 1.5 and last.shape == (N, D) and (last == 1.0).all()
    with pytest.raises(runfile.RunFileError, match="no frame 2"):
        runfile.read_frames(path, 2)
    b = runfile.read_bubbles(path)
    assert b["role"].dtype == np.int8 and b["radius"].shape == (N,)
    assert b["equilibrium_position"].shape == (N, D)
    p = runfile.read_parameters(path)
    assert p["n"] == 2 and p["gamma"] == "none" and p["complete"] is False and p["schema"] == runfile.SCHEMA
    w.finish({"steps": 6})
    assert runfile.read_parameters(path)["complete"] is True
    foreign = tmp_path / "foreign.h5"
    with h5py.File(foreign, "w") as f:
        f["x"] = [1]
    for read in (runfile.read_parameters, runfile.read_observables, runfile.read_frames):
        with pytest.raises(runfile.RunFileError, match="not a bubble-model run file"):
            read(foreign)
