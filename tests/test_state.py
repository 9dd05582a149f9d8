"""The named state record and its checkpoints: schema 2 by field name, schema 1 (numbered vectors) converted.

``tests/data/checkpoint_v1_steady_shear.h5`` was written by the code before the named state (numbered
``fp, ip, fs, istate`` vectors): a steady shear of a 6 x 6 foam (seed 2, rate 1e-3, strain 0.1, the default
integrator, stride 50) stopped after its first chunk.  Resuming it must end on exactly the bits of the same
run done in one go by today's code.
"""
import shutil

import h5py
import numpy as np
import pytest

from simcore import runfile, state
from simcore.integrate import IntegratorSettings
from simcore.protocols import Recording, resume, steady_shear
from simcore.system import SystemParams

LEGACY = __file__.replace("test_state.py", "data/checkpoint_v1_steady_shear.h5")


def _series(path):
    with h5py.File(path, "r") as f:
        out = {k: f[f"observables/{k}/value"][...] for k in ("elastic_energy", "shear_stress", "pressure", "strain")}
        out["step"] = f["observables/elastic_energy/step"][...]
        out["frame"] = f["particles/bubbles/position/value"][-1]
    return out


def _assert_same_bits(a, b):
    for k in a:
        assert a[k].shape == b[k].shape, k
        assert np.array_equal(a[k].view(np.uint8), b[k].view(np.uint8)), k


class _Stop(Exception):
    pass


def _stop(runner):
    raise _Stop


@pytest.fixture(scope="module")
def one_go(tmp_path_factory):
    path = tmp_path_factory.mktemp("state") / "one_go.h5"
    steady_shear(path, SystemParams(n=6, seed=2), IntegratorSettings(), rate=1e-3, strain=0.1,
                 record=Recording(stride=50))
    return _series(path)


def test_schema_versions_agree():
    assert state.SCHEMA_VERSION == runfile.CHECKPOINT_SCHEMA


def test_v1_record_is_read_slot_by_slot():
    version, fields, counts, extra = runfile.read_checkpoint(LEGACY)
    assert version == 1 and {"fp", "ip", "fs", "istate"} <= set(fields)
    arrays, st = state.from_checkpoint(version, fields)
    assert set(arrays) == set(state.ARRAY_FIELDS)
    assert st["step"][0] == fields["istate"][0] and st["rebuilds"][0] == fields["istate"][1]
    assert st["t"][0] == fields["fs"][0] and st["h"][0] == fields["fs"][2] == 0.1
    assert st["drops"][0] == fields["istate"][10]


def test_v1_checkpoint_resumes_bit_for_bit(tmp_path, one_go):
    path = tmp_path / "legacy.h5"
    shutil.copy(LEGACY, path)
    resume(path)
    _assert_same_bits(_series(path), one_go)
    version, fields, _, _ = runfile.read_checkpoint(path)
    assert version == state.SCHEMA_VERSION and fields["state"].dtype.names == state.STATE_DTYPE.names  # by name now


def test_checkpoint_by_name_resumes_bit_for_bit(tmp_path, one_go):
    path = tmp_path / "cut.h5"
    with pytest.raises(_Stop):
        steady_shear(path, SystemParams(n=6, seed=2), IntegratorSettings(), rate=1e-3, strain=0.1,
                     record=Recording(stride=50), progress=_stop)
    version, fields, _, _ = runfile.read_checkpoint(path)
    assert version == state.SCHEMA_VERSION and "fs" not in fields
    rec = fields["state"]
    assert rec.dtype.names == state.STATE_DTYPE.names and 0 < rec["step"][0] < 1000
    with h5py.File(path, "r") as f:  # other tools read the record field by field
        slot = f["checkpoint"][f"slot{int(f['checkpoint/current'][0])}"]
        assert slot["state"]["strain"][0] == rec["strain"][0]
    resume(path)
    _assert_same_bits(_series(path), one_go)


def test_newer_schema_is_refused():
    with pytest.raises(ValueError, match="newer"):
        state.from_checkpoint(state.SCHEMA_VERSION + 1, {})



@pytest.mark.parametrize("params,settings,strain,stepper", [
    (dict(n=10, seed=1), dict(integrator="trapezoid-block"), 0.06, "VectorGroup"),
    (dict(n=10, seed=1), dict(integrator="trapezoid-jacobi"), 0.06, "VectorJacobi"),
    (dict(n=6, seed=1), dict(integrator="trapezoid-jacobi", kernel="scalar"), 0.06, "MFBlock"),
    (dict(n=6, seed=1), dict(integrator="trapezoid", drag="contact"), 0.04, "Trapezoid"),
    (dict(n=6, seed=1), dict(integrator="adaptive", tol=1e-7), 0.3, "Adaptive"),
    (dict(n=4, seed=1, dim=3), dict(integrator="euler"), 0.04, "Explicit"),
    (dict(n=6, seed=1), dict(integrator="rosenbrock", tol=1e-6), 0.3, "MFROS2"),
    (dict(n=6, seed=1), dict(integrator="rosenbrock", tol=1e-6, drag="contact"), 0.3, "ROS2"),
    (dict(n=6, seed=1), dict(integrator="rosenbrock3", tol=1e-6), 0.3, "MFROS34"),
    (dict(n=6, seed=1), dict(integrator="rkc", tol=1e-6), 0.3, "MFRKC"),
    (dict(n=10, seed=1), dict(integrator="rkc", tol=1e-6, kernel="vector"), 0.3, "VectorRKC")])
def test_every_stepper_resumes_bit_for_bit(tmp_path, params, settings, strain, stepper):
    """Interrupted after its first chunk and resumed, each stepper ends on the bits of the run done in one go
    (the warm starts ``vel``/``drprev`` and the adaptive step size travel through the checkpoint)."""
    sp, st = SystemParams(**params), IntegratorSettings(**settings)
    kw = dict(rate=1e-3, strain=strain, record=Recording(stride=20))
    steady_shear(tmp_path / "one.h5", sp, st, **kw)
    with pytest.raises(_Stop):
        steady_shear(tmp_path / "cut.h5", sp, st, progress=_stop, **kw)
    assert runfile.read_parameters(tmp_path / "cut.h5")["stepper"] == stepper
    assert runfile.read_checkpoint(tmp_path / "cut.h5")[1]["state"]["step"][0] > 0
    resume(tmp_path / "cut.h5")
    _assert_same_bits(_series(tmp_path / "cut.h5"), _series(tmp_path / "one.h5"))


def test_a_damaged_record_is_refused():
    rec = np.zeros(1, [("t", "f8"), ("step", "i8")])
    with pytest.raises(ValueError, match="lacks the fields"):
        state.from_checkpoint(state.SCHEMA_VERSION, {"state": rec})
