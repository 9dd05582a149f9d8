"""Read bubble-model run files (HDF5 laid out after H5MD) with h5py alone.

The contract (fixed by the project; written by ``simcore``'s run-file writer)::

    h5md/                                   (group; its presence marks an H5MD file)
    parameters/            attrs: n, phi, w, dim, alpha, seed, rate, drag, integrator,
                                  protocol, H, L, ...
    observables/elastic_energy/{step,time,value}   F0 <R>
    observables/shear_stress/{step,time,value}     F0
    observables/pressure/{step,time,value}         F0
    observables/strain/{step,time,value}           dimensionless
    particles/bubbles/radius    (n_bubbles,)       <R>
    particles/bubbles/role      (n_bubbles,) int8  0 bulk, -1 bottom wall, +1 top wall
    particles/bubbles/position/{step,time,value}   optional, value (n_frames, n_bubbles, dim)

All observables share one (step, time) grid; values are float64 and steps int64.
Errors are raised as ``FileNotFoundError`` or ``ValueError`` with a message meant for a user,
which ``avalanche.cli`` prints as ``error: ...``.
"""
from __future__ import annotations

import os

import h5py
import numpy as np
import pandas as pd

__all__ = ["OBSERVABLES", "read_series", "read_parameters", "read_bubbles"]

#: Column of :func:`read_series` -> observable group in the run file.
OBSERVABLES = {
    "strain": "strain",
    "energy": "elastic_energy",
    "stress": "shear_stress",
    "pressure": "pressure",
}


def _open(path) -> h5py.File:
    path = os.fspath(path)
    if not os.path.exists(path):
        raise FileNotFoundError(f"no such run file: {path}")
    if os.path.isdir(path):
        raise ValueError(f"{path} is a directory, not a run file")
    if not h5py.is_hdf5(path):
        raise ValueError(f"{path} is not an HDF5 file; expected a bubble-model run file (.h5)")
    from simcore.runfile import open_run

    try:
        f = open_run(path)  # also reads a file whose writer was killed mid-chunk (SWMR)
    except OSError as exc:  # truncated or locked file
        raise ValueError(f"cannot open {path} as HDF5: {exc}") from exc
    if "h5md" not in f or "observables" not in f:
        f.close()
        raise ValueError(f"{path} is HDF5 but not a bubble-model run file "
                         "(no 'h5md' and 'observables' groups)")
    return f


def _attr_value(v):
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return v.tolist() if v.ndim else v.item()
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_parameters(path) -> dict:
    """Run parameters, the attributes of the ``parameters`` group.

    Parameters
    ----------
    path : str or path-like
        The run file.

    Returns
    -------
    dict
        Attribute name -> Python scalar, str or list (NumPy types converted).  ``n`` (bubbles
        per side) is an ``int``.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing file, not HDF5, not a run file, or no ``parameters`` group / no ``n``.
    """
    with _open(path) as f:
        if "parameters" not in f:
            raise ValueError(f"{os.fspath(path)} has no 'parameters' group")
        params = {k: _attr_value(v) for k, v in f["parameters"].attrs.items()}
    if "n" not in params:
        raise ValueError(f"{os.fspath(path)}: parameters lack 'n' (bubbles per side)")
    params["n"] = int(params["n"])
    return params


def read_series(path) -> pd.DataFrame:
    """The recorded observables of a run as one table.

    Parameters
    ----------
    path : str or path-like
        The run file.

    Returns
    -------
    DataFrame, shape (n_samples, 6)
        Columns ``step`` (int64), ``time`` (tau_d), ``strain``, ``energy`` (F0 <R>),
        ``stress`` (F0), ``pressure`` (F0), in recorded order.  ``pressure`` is NaN when
        the file does not store it.

    Raises
    ------
    FileNotFoundError, ValueError
        Missing or foreign file, a missing observable, or observables on different grids.
    """
    name = os.fspath(path)
    cols: dict[str, np.ndarray] = {}
    with _open(path) as f:
        obs = f["observables"]
        ref_step = ref_time = None
        for col, group in OBSERVABLES.items():
            if group not in obs:
                if col == "pressure":
                    continue
                raise ValueError(f"{name}: missing observables/{group}")
            g = obs[group]
            for ds in ("step", "time", "value"):
                if ds not in g:
                    raise ValueError(f"{name}: missing observables/{group}/{ds}")
            step = np.asarray(g["step"][()], dtype=np.int64).reshape(-1)
            time = np.asarray(g["time"][()], dtype=np.float64).reshape(-1)
            value = np.asarray(g["value"][()], dtype=np.float64)
            if value.ndim != 1 or step.shape != value.shape or time.shape != value.shape:
                raise ValueError(f"{name}: observables/{group} must hold 1-D step, time and "
                                 "value of equal length")
            if ref_step is None:
                ref_step, ref_time = step, time
            elif not (np.array_equal(step, ref_step) and np.array_equal(time, ref_time)):
                raise ValueError(f"{name}: observables/{group} is not on the same step/time "
                                 "grid as the other observables")
            cols[col] = value
    m = ref_step.size
    return pd.DataFrame({
        "step": ref_step, "time": ref_time, "strain": cols["strain"],
        "energy": cols["energy"], "stress": cols["stress"],
        "pressure": cols.get("pressure", np.full(m, np.nan)),
    })


def read_bubbles(path) -> pd.DataFrame:
    """Static per-bubble data: radius (<R>) and role (0 bulk, -1 bottom, +1 top wall).

    Parameters
    ----------
    path : str or path-like

    Returns
    -------
    DataFrame, shape (n_bubbles, 2)
        Columns ``radius`` (float64) and ``role`` (int8).
    """
    name = os.fspath(path)
    with _open(path) as f:
        try:
            radius = np.asarray(f["particles/bubbles/radius"][()], dtype=np.float64)
            role = np.asarray(f["particles/bubbles/role"][()], dtype=np.int8)
        except KeyError as exc:
            raise ValueError(f"{name}: missing particles/bubbles/radius or role") from exc
    return pd.DataFrame({"radius": radius, "role": role})
