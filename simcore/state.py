"""The evolving state of a run as one record with named fields, and its checkpoint form.

:data:`STATE_DTYPE` is a numpy structured dtype; a run holds it as an array of
shape (1,), which numba reads and writes field by field (``st[0].strain``).
The record, with the arrays of :data:`ARRAY_FIELDS`, is everything a run needs
to continue bit for bit; checkpoints store it by field name
(:func:`checkpoint_fields`) with :data:`SCHEMA_VERSION`, and
:func:`from_checkpoint` reads every version written so far.
"""
from __future__ import annotations

import numpy as np

#: the record's fields: (name, dtype, meaning)
FIELDS = (
    ("t", "f8", "time (tau_d)"),
    ("strain", "f8", "wall strain"),
    ("h", "f8", "step size of the next step"),
    ("prev_t", "f8", "time of the previous sample"),
    ("prev_strain", "f8", "strain of the previous sample"),
    ("prev_energy", "f8", "E of the previous sample"),
    ("prev_stress", "f8", "sigma of the previous sample"),
    ("prev_pressure", "f8", "P of the previous sample"),
    ("strain_ref", "f8", "strain at the last neighbour-list build"),
    ("step", "i8", "steps taken"),
    ("rebuilds", "i8", "neighbour-list builds"),
    ("last_emitted", "i8", "last step written to the series (-1: none)"),
    ("dir_energy", "i8", "sign of the last change of E (0: none yet)"),
    ("dir_stress", "i8", "sign of the last change of sigma"),
    ("have_prev", "i8", "1 once a previous sample exists"),
    ("grid_index", "i8", "next entry of the forced-sample time grid"),
    ("rejected", "i8", "steps rejected by the adaptive step control"),
    ("cg_iterations", "i8", "conjugate-gradient iterations so far ('rkc': force passes of its tries)"),
    ("last_frame", "i8", "last step written as a frame (-1: none)"),
    ("drops", "i8", "completed decreasing runs of E (raw events, for progress)"),
    ("prev_de", "f8", "the last change of E (the stability watch, simcore.stability.unstable)"),
    ("osc_amp", "f8", "|dE| where the current window of alternating dE began"),
    ("osc_count", "i8", "sign changes of dE in a row"),
    ("osc_start", "i8", "step where that window began"),
    ("rise_count", "i8", "rises of E in a row (zero strain rate)"),
    ("rise_start", "i8", "step where that window began"),
    ("err_prev", "f8", "the last accepted step's error over tol (the PI control of 'rosenbrock')"),
)
#: the fields each schema added (a checkpoint of an older schema starts them at zero)
ADDED = {3: ("prev_de", "osc_amp", "osc_count", "osc_start", "rise_count", "rise_start", "err_prev")}
STATE_DTYPE = np.dtype([(name, dt) for name, dt, _ in FIELDS])
#: the arrays that travel with the record in a checkpoint
ARRAY_FIELDS = ("pos", "image", "ref", "pi", "pj", "vel", "drprev")
#: version of the checkpoint layout: 1 numbered vectors fp, ip, fs, istate; 2 this record by name;
#: 3 the record with the stability watch (:data:`ADDED`) (the run file writes it: simcore.runfile.CHECKPOINT_SCHEMA)
SCHEMA_VERSION = 3


def new_state(h: float, strain0: float) -> np.ndarray:
    """The state of a run about to take its first step."""
    st = np.zeros(1, STATE_DTYPE)
    st["h"] = h
    st["strain"] = strain0
    st["strain_ref"] = strain0
    st["last_emitted"] = -1
    st["last_frame"] = -1
    st["rebuilds"] = 1
    return st


def checkpoint_fields(runner) -> dict:
    """What a checkpoint stores of a runner: its arrays and the state record, by name."""
    out = {k: getattr(runner, k) for k in ARRAY_FIELDS}
    out["state"] = runner.state.copy()
    return out


# the numbered layouts of schema 1 (fs and istate), slot by slot
_V1_FLOAT = ("t", "strain", "h", "prev_t", "prev_strain", "prev_energy", "prev_stress", "prev_pressure", "strain_ref")
_V1_INT = ("step", "rebuilds", "last_emitted", "dir_energy", "dir_stress", "have_prev", "grid_index", "rejected",
           "cg_iterations", "last_frame", "drops")


def from_v1(fs, istate) -> np.ndarray:
    """The record held by a schema-1 checkpoint's numbered vectors ``fs`` and ``istate``.

    Slots missing from a shorter vector keep :func:`new_state`'s values.
    """
    st = new_state(0.0, 0.0)
    for names, vec in ((_V1_FLOAT, fs), (_V1_INT, istate)):
        for name, v in zip(names, np.asarray(vec)):
            st[name] = v
    return st


def from_checkpoint(version: int, fields: dict) -> tuple[dict, np.ndarray]:
    """``(arrays, record)`` from a checkpoint read by :func:`simcore.runfile.read_checkpoint`."""
    arrays = {k: fields[k] for k in ARRAY_FIELDS if k in fields}
    if version == 1:
        return arrays, from_v1(fields["fs"], fields["istate"])
    if version > SCHEMA_VERSION:
        raise ValueError(f"checkpoint schema {version} is newer than this code's ({SCHEMA_VERSION}); update bubblemodel")
    rec = np.asarray(fields["state"]).reshape(1)
    later = {k for v, names in ADDED.items() if v > version for k in names}
    missing = [k for k in STATE_DTYPE.names if k not in (rec.dtype.names or ()) and k not in later]
    if missing:
        raise ValueError(f"checkpoint record lacks the fields {missing}; the file is damaged or not from bubblemodel")
    st = np.zeros(1, STATE_DTYPE)
    for name in STATE_DTYPE.names:
        if name in (rec.dtype.names or ()):
            st[name] = rec[name]
    return arrays, st
