"""Run files for the ``avalanche`` commands: :mod:`simcore.runfile` with errors meant for a user.

:mod:`simcore.runfile` describes and reads the layout; the functions here
call it and raise ``FileNotFoundError`` (no such file) or ``ValueError`` (a
directory, not HDF5, unreadable, not a run file, missing or inconsistent
data), with a message that ``avalanche.cli`` prints as ``error: ...``.
"""
from __future__ import annotations

import os

import numpy as np
import pandas as pd

from simcore import runfile

__all__ = ["OBSERVABLES", "read_series", "read_parameters", "read_bubbles", "read_frames", "read_box", "read_equilibrium",
           "read_observables"]

#: Column of :func:`read_series` -> observable group in the run file.
OBSERVABLES = {
    "strain": "strain",
    "energy": "elastic_energy",
    "stress": "shear_stress",
    "pressure": "pressure",
}
_OPTIONAL = ("pressure",)


def _call(read, path, *args, **kwargs):
    """``read(path, ...)`` of :mod:`simcore.runfile`, with a user-facing error for a bad path."""
    name = os.fspath(path)
    if not os.path.exists(name):
        raise FileNotFoundError(f"no such run file: {name}")
    if os.path.isdir(name):
        raise ValueError(f"{name} is a directory, not a run file")
    if not runfile.is_hdf5(name):
        raise ValueError(f"{name} is not an HDF5 file; expected a bubble-model run file (.h5)")
    try:
        return read(name, *args, **kwargs)
    except OSError as exc:  # truncated or locked file
        raise ValueError(f"cannot open {name} as HDF5: {exc}") from exc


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
    params = _call(runfile.read_parameters, path)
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
    required = [g for c, g in OBSERVABLES.items() if c not in _OPTIONAL]
    optional = [OBSERVABLES[c] for c in _OPTIONAL]
    data = _call(runfile.read_observables, path, required, optional=optional)
    m = data["step"].size
    cols = {"step": data["step"], "time": data["time"]}
    for col, group in OBSERVABLES.items():
        cols[col] = np.asarray(data[group], np.float64) if group in data else np.full(m, np.nan)
    return pd.DataFrame(cols)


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
    b = _call(runfile.read_bubbles, path)
    return pd.DataFrame({"radius": b["radius"], "role": b["role"]})


def read_frames(path, which=None):
    """Stored positions ``(step, time, value)``, as :func:`simcore.runfile.read_frames`.

    ``which``: None (all frames, value (frames, n, d)), an int (one frame, value (n, d);
    -1 is the last) or a slice.
    """
    return _call(runfile.read_frames, path, which)


def read_box(path) -> dict:
    """The box, the frame count and whether the frames are wrapped, as :func:`simcore.runfile.read_box`."""
    return _call(runfile.read_box, path)


def read_observables(path, names=None) -> dict:
    """Observable series by their names in the file, as :func:`simcore.runfile.read_observables`."""
    return _call(runfile.read_observables, path, names)


def read_equilibrium(path):
    """``particles/bubbles/equilibrium_position`` (n, d), the positions before the protocol started,
    or None when the file does not store them (the stress ramp)."""
    return _call(runfile.read_bubbles, path).get("equilibrium_position")
