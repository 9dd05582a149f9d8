"""Run files whose writer died while it held them open: in SWMR mode and outside it (attributes)."""
from __future__ import annotations

import os

import h5py
import numpy as np
import pytest

from simcore import h5flags, runfile
from test_runfile_checkpoint import SERIES, _chunk, _new, _state

WRITE, SWMR_WRITE = 0x1, 0x4  # the superblock's status-flag bits (HDF5 file format, superblock v3)


_HELD = []


def _die_inside(action):
    """Run ``action`` in a child process that exits holding what it returns open (as a SIGKILL would leave it)."""
    pid = os.fork()
    if pid == 0:  # pragma: no cover - the child
        try:
            _HELD.append(action())  # a file dropped here would be closed before the exit
            os._exit(0)
        finally:
            os._exit(1)
    assert os.waitpid(pid, 0)[1] == 0


def _two_checkpoints(path):
    w = _new(path)
    for k in range(2):
        _chunk(w, k, {"state": _state(k), "pos": np.full((6, 2), float(k))}, {"k": k})
    return w


@pytest.mark.parametrize("data, expected", [(b"", 0xDEADBEEF), (b"Four score and seven years ago", 0x17770551)])
def test_lookup3_matches_jenkins_published_values(data, expected):
    assert h5flags.lookup3(data) == expected
    assert h5flags.lookup3(b"Four score and seven years ago", 1) == 0xCD628161


def test_lookup3_reproduces_the_checksum_hdf5_wrote(tmp_path):
    path = tmp_path / "x.h5"
    with h5py.File(path, "w", libver="latest") as f:
        f["x"] = np.arange(3.0)
    head = path.read_bytes()[:48]
    assert head[8] == 3 and h5flags.lookup3(head[:44]) == int.from_bytes(head[44:48], "little")


def test_appends_after_the_first_open_straight_into_swmr(tmp_path):
    path = tmp_path / "run.h5"
    w = _two_checkpoints(path)
    ck = {"state": _state(2), "pos": np.zeros((6, 2))}
    _die_inside(lambda: w._open_for_append(ck))
    assert h5flags.status_flags(path) == WRITE | SWMR_WRITE
    with h5py.File(path, "r", swmr=True) as f:  # what any HDF5 tool can do
        assert f["observables/strain/value"].shape == (6,)
    assert runfile.read_checkpoint(path)[3] == {"k": 1}


def test_a_writer_killed_adding_attributes_leaves_a_readable_resumable_file(tmp_path, capsys):
    path = tmp_path / "run.h5"
    _two_checkpoints(path)

    def annotate_and_die():
        f = runfile._open(path, "r+")
        f["parameters"].attrs["half_written"] = 1.0
        f.flush()
        return f

    _die_inside(annotate_and_die)
    assert h5flags.status_flags(path) == WRITE
    before = path.read_bytes()
    with pytest.raises(OSError):
        h5py.File(path, "r", swmr=True)
    version, state, counts, extra = runfile.read_checkpoint(path)
    assert extra == {"k": 1} and list(counts) == [6, 2]
    assert np.array_equal(state["pos"], np.full((6, 2), 1.0))
    assert "open-for-writing flag cleared" in capsys.readouterr().err
    assert path.read_bytes() == before  # reading leaves the file as it was
    runfile.truncate_to_checkpoint(path, counts, SERIES, frames=True)  # what --resume does first
    assert h5flags.status_flags(path) == 0
    w2 = runfile.Writer(path, SERIES, frames=True)
    _chunk(w2, 2, {"state": _state(2), "pos": np.zeros((6, 2))}, {"k": 2})
    assert runfile.read_checkpoint(path)[3] == {"k": 2}


def test_clearing_refuses_a_superblock_whose_checksum_is_wrong(tmp_path):
    path = tmp_path / "x.h5"
    with h5py.File(path, "w", libver="latest") as f:
        f["x"] = np.arange(3.0)
    raw = bytearray(path.read_bytes())
    raw[20] ^= 0xFF
    path.write_bytes(bytes(raw))
    with pytest.raises(ValueError, match="checksum"):
        h5flags.clear_status_flags(path)
    assert path.read_bytes() == bytes(raw)
