"""Run files: HDF5 laid out after H5MD 1.1, appendable, resumable.

This module is the one place that knows the layout; every reader in the
package goes through its ``read_*`` functions.  Layout (the names are a
contract that ``avalanche`` and ``analysis`` rely on)::

    h5md/                      attrs version = [1, 1]; creator/{name, version}; author/{name};
                               modules/units (attrs version = [1, 0], system)
    particles/bubbles/
        box/                   attrs dimension, boundary = ["periodic", "none"(, "periodic")],
                               edges_fixed = [L, H(, L)]
            edges/{step, time, value}       (frames, d), the same [L, H(, L)] at every frame
        radius                 (n,)        time-independent
        role                   (n,) int8   0 bulk, -1 bottom wall, +1 top wall
        equilibrium_position   (n, d)      optional: the positions before the protocol started
        position/{step, time, value}       value (frames, n, d); attr wrapped: True when the periodic
                                           coordinates are wrapped into [0, L), False when unwrapped
                                           (files without it: wrapped for the stress ramp only)
    observables/<name>/{step, time, value} scalar series: elastic_energy, shear_stress,
                                           pressure, strain (and protocol extras); all share
                                           one step/time pair (hard links, as H5MD allows)
    parameters/                attrs: every input, the package version, the protocol,
                               schema = "bubblemodel-run/1", complete; stopped (a run
                               that ended at a failed step: why, and up to which step
                               its series are valid)
    checkpoint/
        current                (1,) int64  the complete slot (0 or 1), -1 before the first
        slot0/, slot1/         attrs checkpoint_schema (int); one dataset per state array,
                               by its name (a structured array is an HDF5 compound dataset);
                               counts (2,) int64: samples and frames the slot covers;
                               extra (4096,) uint8: a JSON dict padded with blanks

Every dataset has a ``unit`` attribute, as H5MD 1.1's units module has it
(tau_d for time, <R> for lengths, F0 for stresses and forces, F0 <R> for
energies, 1 for pure numbers), but for the trajectory elements
``particles/bubbles/position`` and ``box/edges``, which carry it as ``units``
(MDAnalysis would translate a ``unit`` there into real units and refuse the
model's); files written before the module was declared carry ``units``
everywhere (:func:`unit_of` reads either).  The
author is ``$AVALANCHE_AUTHOR``, else the login name of the process's user
(:func:`author`).  Time series are chunked and
resizable: scalar series uncompressed in chunks of 1024 samples (48 bytes per
sample for the four series of a shear run), positions gzip-compressed one
frame per chunk.

Checkpoint schemas 2 and 3 (:data:`CHECKPOINT_SCHEMA`) hold whatever arrays the
writer passes, under their names (3 adds the stability watch's fields to the
state record, :data:`simcore.state.ADDED`); schema 1 (slots without the attribute)
holds the arrays of :data:`CHECKPOINT_FIELDS_V1`, where ``fp``, ``ip``,
``fs`` and ``istate`` are numbered vectors.

Crash safety: the file is open only while a chunk is appended, and then in
HDF5's single-writer/multiple-reader mode, whose ordered metadata writes keep
the file consistent even if the process dies inside the window; every append
after a run's first opens it straight into that mode (the first lays out both
checkpoint slots before switching it on).  A chunk is appended first and the
checkpoint (with the record counts it covers) written after, alternating
between two slots, so a kill at any moment leaves one complete checkpoint;
``--resume`` cuts the series back to its counts.  A file killed inside the
window carries HDF5's "open for writing" flag; it can be read with
``h5py.File(path, "r", swmr=True)`` and :func:`open_run` does so, and a
resume rewrites a clean file.  Attributes (:func:`annotate`, the ``complete``
mark) cannot be written in SWMR mode; a file killed while they are written is
read by :func:`open_run` from a copy with the flag cleared
(:mod:`simcore.h5flags`; ``h5clear -s`` does the same in place).

Publishing: a new run is written to a hidden file beside its target
(:func:`staging_path`) and moved onto the target with ``os.replace`` at its
first checkpoint (``Writer(publish_to=...)``; at :meth:`Writer.finish` for a
file without checkpoints); a run that fails before then removes it
(:func:`discard_staged`), so an existing target is never touched by a run
that has not yet proved itself.
"""
from __future__ import annotations

import getpass
import json
import os
import shutil
import sys
import tempfile

import h5py
import numpy as np

from . import h5flags

SCHEMA = "bubblemodel-run/1"
#: The name of the per-dataset unit attribute (H5MD 1.1 units module) and the one read from older files.
UNIT_ATTR, OLD_UNIT_ATTR = "unit", "units"
#: The unit system named in ``h5md/modules/units``.
UNIT_SYSTEM = "bubblemodel: tau_d (drag time), <R> (mean radius), F0 (force scale)"
#: Version written to the ``checkpoint_schema`` attribute of every checkpoint slot.
CHECKPOINT_SCHEMA = 3
OBS_UNITS = {"elastic_energy": "F0 <R>", "shear_stress": "F0", "pressure": "F0", "strain": "1",
             "applied_stress": "F0", "residual_force": "F0", "iterations": "1", "slip": "1"}
#: The arrays of a schema-1 checkpoint.
CHECKPOINT_FIELDS_V1 = ("pos", "image", "ref", "pi", "pj", "vel", "drprev", "fp", "ip", "fs", "istate")
#: Datasets of a slot that are not state arrays.
SLOT_BOOKKEEPING = ("counts", "extra")
EXTRA_BYTES = 4096


class RunFileError(ValueError):
    """A file that is not a run file of this project, or one that cannot be resumed."""


def _version():
    from importlib import metadata

    try:
        return metadata.version("bubblemodel")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "0+unknown"


def _series(group, name, value_shape=(), dtype="f8", units="1", clock=None, attr=UNIT_ATTR):
    """A time-dependent H5MD element; ``clock`` (a group) shares its step/time datasets by hard link.

    Scalar series are stored uncompressed in chunks of 1024 samples: appends
    then write in place, where compressed chunks would be rewritten and leave
    dead space behind at every append.  Position frames are compressed one
    frame per chunk.
    """
    g = group.create_group(name)
    if clock is not None:
        g["step"] = clock["step"]
        g["time"] = clock["time"]
    else:
        g.create_dataset("step", shape=(0,), maxshape=(None,), dtype="i8", chunks=(1024,))
        t = g.create_dataset("time", shape=(0,), maxshape=(None,), dtype="f8", chunks=(1024,))
        t.attrs[attr] = "tau_d"
    if value_shape:
        v = g.create_dataset("value", shape=(0,) + tuple(value_shape), maxshape=(None,) + tuple(value_shape),
                             dtype=dtype, chunks=(1,) + tuple(value_shape), compression="gzip",
                             compression_opts=4, shuffle=True)
    else:
        v = g.create_dataset("value", shape=(0,), maxshape=(None,), dtype=dtype, chunks=(1024,))
    v.attrs[attr] = units
    return g


def _open(path, mode):
    return h5py.File(path, mode, libver="latest")


def _open_swmr_writer(path):
    """Open ``path`` read-write straight into SWMR mode (no moment without SWMR's ordered writes)."""
    fapl = h5py.h5p.create(h5py.h5p.FILE_ACCESS)
    fapl.set_libver_bounds(h5py.h5f.LIBVER_LATEST, h5py.h5f.LIBVER_LATEST)
    fapl.set_fclose_degree(h5py.h5f.CLOSE_STRONG)
    return h5py.File(h5py.h5f.open(os.fsencode(path), h5py.h5f.ACC_RDWR | h5py.h5f.ACC_SWMR_WRITE, fapl=fapl))


def is_hdf5(path) -> bool:
    """Whether ``path`` is an HDF5 file (it need not be a run file)."""
    return h5py.is_hdf5(os.fspath(path))


def open_run(path):
    """Open a run file for reading (also one whose writer was killed).

    A file whose writer died in SWMR mode is read through SWMR; one whose
    writer died outside it (adding attributes, which SWMR does not allow) is
    read from a temporary copy with the superblock's status flags cleared
    (:mod:`simcore.h5flags`), leaving ``path`` untouched.
    """
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        if "open for write" not in str(exc):
            raise
    try:
        return h5py.File(path, "r", swmr=True)
    except OSError as exc:
        if "not already open for SWMR writing" not in str(exc):
            raise
    return _open_cleared_copy(path)


def _open_cleared_copy(path):
    fd, tmp = tempfile.mkstemp(suffix=".h5", prefix=".flags-cleared-")
    os.close(fd)
    try:
        shutil.copyfile(path, tmp)
        h5flags.clear_status_flags(tmp)
        f = h5py.File(tmp, "r")
    finally:
        os.unlink(tmp)  # the open file keeps its data until it is closed
    print(f"{os.fspath(path)}: its writer stopped while it held the file open; reading a copy with HDF5's "
          f"open-for-writing flag cleared", file=sys.stderr)
    return f


def _require(f, path, *groups):
    missing = [g for g in groups if g not in f]
    if missing:
        raise RunFileError(f"{os.fspath(path)} is HDF5 but not a bubble-model run file "
                           f"(no {', '.join(repr(g) for g in missing)} group)")


# ---------------------------------------------------------------------------- writing
def create(path, *, parameters: dict, radius, role, L, H, dim, observables, frames: bool, overwrite=False,
           equilibrium_position=None, frames_wrapped: bool = False):
    """Create a run file with its static data and empty, resizable series.

    ``equilibrium_position`` (n, d), when given, is stored as
    ``particles/bubbles/equilibrium_position``.  ``frames_wrapped`` says how the
    writer stores the periodic coordinates of its frames (wrapped into [0, L)
    or unwrapped); it is the ``wrapped`` attribute of ``particles/bubbles/position``.

    Raises
    ------
    FileExistsError
        When ``path`` exists and ``overwrite`` is false (nothing is touched).
    """
    path = os.fspath(path)
    check_target(path, overwrite)
    directory = os.path.dirname(os.path.abspath(path))
    if not os.access(directory, os.W_OK):
        raise PermissionError(f"cannot write in {directory}")
    if {"step", "time"} & set(observables):
        raise ValueError("'step' and 'time' are the clock of every observable, not observable names")
    with _open(path, "w") as f:
        _write_h5md(f)
        _write_bubbles(f, radius, role, L, H, dim, frames, equilibrium_position, frames_wrapped)
        obs = f.create_group("observables")
        clock = None
        for name in observables:
            g = _series(obs, name, units=OBS_UNITS.get(name, "1"), clock=clock)
            clock = clock or g
        p = f.create_group("parameters")
        for k, v in parameters.items():
            p.attrs[k] = "none" if v is None else v
        p.attrs["package_version"] = _version()
        p.attrs["schema"] = SCHEMA
        p.attrs["complete"] = False
        ck = f.create_group("checkpoint")
        ck.create_dataset("current", data=np.array([-1], np.int64), maxshape=(1,), chunks=(1,))
        ck.attrs["note"] = "state to resume from; slot `current` is complete"
    return path


def _write_h5md(f):
    h = f.create_group("h5md")
    h.attrs["version"] = np.array([1, 1], np.int32)
    c = h.create_group("creator")
    c.attrs["name"] = "bubblemodel"
    c.attrs["version"] = _version()
    a = h.create_group("author")
    a.attrs["name"] = author()
    u = h.create_group("modules/units")
    u.attrs["version"] = np.array([1, 0], np.int32)
    u.attrs["system"] = UNIT_SYSTEM


def author() -> str:
    """The run file's author: ``$AVALANCHE_AUTHOR``, else the process owner's login name (from the OS's
    user database, else :func:`getpass.getuser`, which also reads ``$LOGNAME``/``$USER``), else "unknown"."""
    name = os.environ.get("AVALANCHE_AUTHOR", "").strip()
    if name:
        return name
    try:
        import pwd

        return pwd.getpwuid(os.getuid()).pw_name
    except (ImportError, KeyError, AttributeError):
        pass
    try:
        return getpass.getuser()
    except Exception:  # getpass raises OSError or, on some Pythons, KeyError/ImportError
        return "unknown"


def unit_of(obj):
    """The unit string of a dataset: its ``unit`` attribute, or ``units`` in older files (None if neither)."""
    for key in (UNIT_ATTR, OLD_UNIT_ATTR):
        if key in obj.attrs:
            return _attr_value(obj.attrs[key])
    return None


def check_target(path, overwrite):
    """Refuse an existing ``path`` unless ``overwrite`` (nothing is touched).

    Raises
    ------
    FileExistsError
    """
    if os.path.exists(os.fspath(path)) and not overwrite:
        raise FileExistsError(f"{os.fspath(path)} exists; replace it with overwrite=True (--overwrite) or continue it "
                              "with a resume (--resume)")


def staging_path(path) -> str:
    """The hidden file beside ``path`` that a new run is written to until it is published:
    ``.<name>.partial-<pid>`` in the same directory (so ``os.replace`` onto ``path`` is atomic)."""
    path = os.fspath(path)
    head, tail = os.path.split(os.path.abspath(path))
    return os.path.join(head, f".{tail}.partial-{os.getpid()}")


def discard_staged(staged) -> None:
    """Remove a staging file that was not published (a run that failed before its first checkpoint)."""
    try:
        os.unlink(staged)
    except FileNotFoundError:
        pass


def _write_bubbles(f, radius, role, L, H, dim, frames, equilibrium_position, frames_wrapped):
    b = f.create_group("particles/bubbles")
    # the trajectory elements keep the name ``units``: MDAnalysis translates every ``unit`` it finds there
    # into its real-world units (even with convert_units=False) and refuses the model's
    pos_group = _series(b, "position", (len(radius), dim), units="<R>", attr=OLD_UNIT_ATTR) if frames else None
    if frames:
        pos_group.attrs["wrapped"] = np.bool_(frames_wrapped)
    box = b.create_group("box")
    box.attrs["dimension"] = np.int32(dim)
    box.attrs["boundary"] = np.array(["periodic", "none", "periodic"][:dim], dtype=h5py.string_dtype())
    # time-dependent (one entry per position frame), as MDAnalysis' H5MD reader requires
    if frames:
        _series(box, "edges", (dim,), units="<R>", clock=pos_group, attr=OLD_UNIT_ATTR)
    box.attrs["edges_fixed"] = np.array([L, H, L][:dim], np.float64)
    r = b.create_dataset("radius", data=np.asarray(radius, np.float64))
    r.attrs[UNIT_ATTR] = "<R>"
    ro = b.create_dataset("role", data=np.asarray(role, np.int8))
    ro.attrs[UNIT_ATTR] = "1"
    ro.attrs["meaning"] = "0 bulk, -1 bottom wall, +1 top wall"
    if equilibrium_position is not None:
        ds = b.create_dataset("equilibrium_position", data=np.asarray(equilibrium_position, np.float64))
        ds.attrs[UNIT_ATTR] = "<R>"
        ds.attrs["meaning"] = "equilibrated positions before the protocol started"


class Writer:
    """Appends chunks to a run file and writes checkpoints after them."""

    def __init__(self, path, observables, frames: bool, publish_to=None):
        """``publish_to``: the target that ``path`` (a :func:`staging_path`) is moved onto after the first
        append with a checkpoint, or at :meth:`finish`; the writer then goes on writing the target."""
        self.path = os.fspath(path)
        self.observables = list(observables)
        self.frames = frames
        self.publish_to = None if publish_to is None else os.fspath(publish_to)
        self._laid_out = None  # the checkpoint layout both slots are known to fit

    def _publish(self):
        if self.publish_to is not None:
            os.replace(self.path, self.publish_to)
            self.path, self.publish_to = self.publish_to, None

    def append(self, step, time, values: dict, frames=None, checkpoint: dict | None = None, extra=None):
        """Append one chunk of samples (and frames), then the checkpoint.

        ``values[name]`` are the observable samples at ``step``/``time``;
        ``frames = (step, time, positions)``; ``checkpoint`` maps names to
        arrays (plain or structured), stored under those names in the next
        slot with the JSON-serialisable dict ``extra``.
        """
        if checkpoint is not None:
            checkpoint = {k: np.asarray(v) for k, v in checkpoint.items()}
            reserved = set(SLOT_BOOKKEEPING) & set(checkpoint)
            if reserved:
                raise ValueError(f"checkpoint array names {sorted(reserved)} are reserved")
            extra_bytes = _encode_extra(extra)
        with self._open_for_append(checkpoint) as f:
            obs = f["observables"]
            if len(step):
                first = obs[self.observables[0]]
                _extend(first, step, time, values[self.observables[0]])
                for name in self.observables[1:]:  # step/time are shared (hard links)
                    _extend(obs[name], None, None, values[name])
            if self.frames and frames is not None and len(frames[0]):
                _extend(f["particles/bubbles/position"], *frames)
                box = f["particles/bubbles/box"]
                edges = np.tile(box.attrs["edges_fixed"], (len(frames[0]), 1))
                _extend(box["edges"], None, None, edges)
            f.flush()
            if checkpoint is not None:
                self._write_checkpoint(f, checkpoint, extra_bytes)
        if checkpoint is not None:
            self._publish()

    def _open_for_append(self, checkpoint):
        """The file in SWMR mode, both checkpoint slots laid out for ``checkpoint``'s arrays.

        When the slots already fit (every append after a run's first), the
        file is opened straight into SWMR mode; otherwise it is opened
        normally, the slots are laid out, and SWMR mode is switched on.
        """
        layout = None if checkpoint is None else _layout(checkpoint)
        if layout is None or layout == self._laid_out or _slots_fit(self.path, checkpoint):
            self._laid_out = layout or self._laid_out
            return _open_swmr_writer(self.path)
        f = _open(self.path, "r+")
        for index in (0, 1):
            _prepare_slot(f["checkpoint"], index, checkpoint, keep=index != _next_slot(f))
        f.swmr_mode = True
        return f

    def _write_checkpoint(self, f, checkpoint, extra_bytes):
        """Fill the slot that is not ``current``, then switch ``current`` to it."""
        target = _next_slot(f)
        slot = f[f"checkpoint/slot{target}"]
        samples = f["observables"][self.observables[0]]["step"].shape[0]
        nfr = f["particles/bubbles/position/step"].shape[0] if self.frames else 0
        for k, v in checkpoint.items():
            d = slot[k]
            if d.shape != v.shape:
                d.resize(v.shape)
            d[...] = v
        slot["counts"][...] = np.array([samples, nfr], np.int64)
        slot["extra"][...] = extra_bytes
        f.flush()
        f["checkpoint/current"][0] = target
        f.flush()

    def annotate(self, attrs: dict):
        """Add ``attrs`` to the parameters (a result known before the run is complete)."""
        annotate(self.path, attrs)

    def finish(self, attrs: dict | None = None):
        """Add ``attrs`` to the parameters and mark the run complete."""
        annotate(self.path, {**(attrs or {}), "complete": True})
        self._publish()


def annotate(path, attrs: dict) -> None:
    """Add ``attrs`` to the parameters of the run file ``path``."""
    with _open(path, "r+") as f:
        for k, v in attrs.items():
            f["parameters"].attrs[k] = v


def _next_slot(f) -> int:
    cur = int(f["checkpoint/current"][0])
    return 1 - cur if cur >= 0 else 0


def _encode_extra(extra):
    raw = json.dumps(extra or {}).encode()
    if len(raw) > EXTRA_BYTES:
        raise ValueError(f"checkpoint extra takes {len(raw)} bytes as JSON; at most {EXTRA_BYTES} fit")
    return np.frombuffer(raw.ljust(EXTRA_BYTES), np.uint8)


def _same_dtype(a, b) -> bool:
    """Equal dtypes, structured ones compared field by field (offsets aside)."""
    if a.names is None or b.names is None:
        return a == b
    return a.names == b.names and all(_same_dtype(a[n], b[n]) for n in a.names)


def _fits(g, checkpoint) -> bool:
    """Whether slot group ``g`` holds exactly ``checkpoint``'s arrays (names, ranks, dtypes) and its bookkeeping."""
    if set(g) != set(checkpoint) | set(SLOT_BOOKKEEPING) or g.attrs.get("checkpoint_schema") != CHECKPOINT_SCHEMA:
        return False
    return all(g[k].ndim == v.ndim and _same_dtype(g[k].dtype, v.dtype) for k, v in checkpoint.items())


def _layout(checkpoint):
    return tuple(sorted((k, v.ndim, v.dtype.descr) for k, v in checkpoint.items()))


def _slots_fit(path, checkpoint) -> bool:
    with h5py.File(path, "r") as f:
        ck = f["checkpoint"]
        return all(f"slot{i}" in ck and _fits(ck[f"slot{i}"], checkpoint) for i in (0, 1))


def _prepare_slot(ck, index, checkpoint, keep=False):
    """Give slot ``index`` one resizable dataset per checkpoint array, and nothing else.

    Runs before the file enters SWMR mode (which allows no new objects or
    attributes); it changes the structure only when the arrays' names, ranks
    or dtypes differ from the slot's.  ``keep``: the slot is the complete
    one, whose arrays stay as they are when it does not fit (it is laid out
    again at the next append, after ``current`` has moved off it).
    """
    g = ck.require_group(f"slot{index}")
    if _fits(g, checkpoint) or (keep and "counts" in g):
        return
    for k in list(g):
        if k not in checkpoint and k not in SLOT_BOOKKEEPING:
            del g[k]
    for k, v in checkpoint.items():
        if k in g and not (g[k].ndim == v.ndim and _same_dtype(g[k].dtype, v.dtype)):
            del g[k]
        if k not in g:
            g.create_dataset(k, shape=v.shape, maxshape=(None,) * v.ndim, dtype=v.dtype,
                             chunks=tuple(max(1, x) for x in v.shape) if v.ndim else None)
    if "counts" not in g:
        g.create_dataset("counts", shape=(2,), dtype="i8")
    if "extra" not in g:
        g.create_dataset("extra", shape=(EXTRA_BYTES,), dtype="u1")
    if g.attrs.get("checkpoint_schema") != CHECKPOINT_SCHEMA:
        g.attrs["checkpoint_schema"] = np.int64(CHECKPOINT_SCHEMA)


def _extend(g, step, time, value):
    """Append to an element; ``step is None`` appends only the value (shared clock already extended)."""
    k = len(value)
    for name, data in (("step", step), ("time", time), ("value", value)):
        if data is None:
            continue
        d = g[name]
        n0 = d.shape[0] if name != "value" or step is not None else g["value"].shape[0]
        d.resize((n0 + k,) + d.shape[1:])
        d[n0:n0 + k] = data


# ---------------------------------------------------------------------------- reading
def _attr_value(v):
    """An attribute as a Python scalar, str or list."""
    if isinstance(v, bytes):
        return v.decode()
    if isinstance(v, np.ndarray):
        return v.tolist() if v.ndim else v.item()
    if isinstance(v, np.generic):
        return v.item()
    return v


def read_parameters(path) -> dict:
    """The ``parameters`` attributes: every input, the package version, ``schema``, ``complete``.

    Values are Python scalars, str or lists (NumPy types converted).
    """
    with open_run(path) as f:
        _require(f, path, "h5md", "parameters")
        return {k: _attr_value(v) for k, v in f["parameters"].attrs.items()}


def _element(g, where):
    """``(step, time, value)`` of one scalar series, checked for shape."""
    for ds in ("step", "time", "value"):
        if ds not in g:
            raise RunFileError(f"{where}: missing {g.name.lstrip('/')}/{ds}")
    step = np.asarray(g["step"][()], dtype=np.int64).reshape(-1)
    time = np.asarray(g["time"][()], dtype=np.float64).reshape(-1)
    value = np.asarray(g["value"][()])
    if value.ndim != 1 or step.shape != value.shape or time.shape != value.shape:
        raise RunFileError(f"{where}: {g.name.lstrip('/')} must hold 1-D step, time and value of equal length")
    return step, time, value


def read_observables(path, names=None, optional=()) -> dict:
    """Observable series on their shared clock: ``{"step", "time", name: value, ...}``.

    Parameters
    ----------
    path : str or path-like
    names : sequence of str, optional
        Observables to read (``observables/<name>``); every one in the file when None.
    optional : sequence of str
        Observables read when the file has them.

    Returns
    -------
    dict
        ``step`` (int64), ``time`` (float64, tau_d) and one array per observable, in the
        order asked for (name order when ``names`` is None), all of one length.

    Raises
    ------
    RunFileError
        Not a run file, a missing observable, or observables on different clocks.
    """
    where = os.fspath(path)
    with open_run(path) as f:
        _require(f, path, "h5md", "observables")
        obs = f["observables"]
        wanted = list(obs) if names is None else list(names)
        wanted += [n for n in optional if n in obs and n not in wanted]
        out = {"step": np.zeros(0, np.int64), "time": np.zeros(0)}
        for k, name in enumerate(wanted):
            if name not in obs:
                raise RunFileError(f"{where}: missing observables/{name}")
            step, time, value = _element(obs[name], where)
            if k == 0:
                out["step"], out["time"] = step, time
            elif not (np.array_equal(step, out["step"]) and np.array_equal(time, out["time"])):
                raise RunFileError(f"{where}: observables/{name} is not on the same step/time grid "
                                   "as the other observables")
            out[name] = value
    return out


def read_bubbles(path) -> dict:
    """Static per-bubble data: ``radius`` (n,) <R>, ``role`` (n,) int8 (0 bulk, -1 bottom, +1 top
    wall) and, when stored, ``equilibrium_position`` (n, d)."""
    where = os.fspath(path)
    with open_run(path) as f:
        _require(f, path, "h5md")
        if "particles/bubbles/radius" not in f or "particles/bubbles/role" not in f:
            raise RunFileError(f"{where}: missing particles/bubbles/radius or role")
        b = f["particles/bubbles"]
        out = {"radius": np.asarray(b["radius"][()], np.float64), "role": np.asarray(b["role"][()], np.int8)}
        if "equilibrium_position" in b:
            out["equilibrium_position"] = b["equilibrium_position"][()]
    return out


def read_box(path) -> dict:
    """The box and how the frames store it.

    Returns
    -------
    dict
        ``edges`` [L, H(, L)] (list of float, <R>), ``dimension`` (int), ``boundary``
        (list of str, "periodic" or "none" per axis), ``frames_wrapped``: True when the
        stored frames hold periodic coordinates wrapped into [0, L), False when they are
        unwrapped, None when the file has no frames; ``n_frames`` (int, 0 without frames).
        A file without the ``wrapped`` attribute has unwrapped frames unless its
        protocol is the stress ramp.
    """
    where = os.fspath(path)
    with open_run(path) as f:
        _require(f, path, "h5md")
        if "particles/bubbles/box" not in f:
            raise RunFileError(f"{where}: missing particles/bubbles/box")
        box = f["particles/bubbles/box"]
        out = {"edges": [float(x) for x in box.attrs["edges_fixed"]], "dimension": int(box.attrs["dimension"]),
               "boundary": [_attr_value(x) for x in box.attrs["boundary"]], "frames_wrapped": None, "n_frames": 0}
        if "particles/bubbles/position" in f:
            pos = f["particles/bubbles/position"]
            out["n_frames"] = int(pos["value"].shape[0])
            if "wrapped" in pos.attrs:
                out["frames_wrapped"] = bool(pos.attrs["wrapped"])
            else:
                protocol = _attr_value(f["parameters"].attrs.get("protocol", "")) if "parameters" in f else ""
                out["frames_wrapped"] = protocol == "stress-ramp"
    return out


def read_frames(path, which=None):
    """Stored positions: ``(step, time, value)``, value (frames, n, d).

    The periodic coordinates are as stored: unwrapped or wrapped into [0, L),
    as :func:`read_box` ``["frames_wrapped"]`` says.

    ``which`` selects frames as an index into the frame axis: None (all), an
    int (negative counts from the end; value is then (n, d)) or a slice with
    a positive step.
    """
    where = os.fspath(path)
    with open_run(path) as f:
        _require(f, path, "h5md")
        if "particles/bubbles/position" not in f:
            raise RunFileError(f"{where} holds no position frames")
        g = f["particles/bubbles/position"]
        n = g["value"].shape[0]
        if which is None:
            which = slice(None)
        elif isinstance(which, (int, np.integer)) and not -n <= which < n:
            raise RunFileError(f"{where} holds {n} position frames; there is no frame {which}")
        return g["step"][which], g["time"][which], g["value"][which]


def read_checkpoint(path):
    """The last complete checkpoint: ``(version, state, counts, extra)``.

    ``version`` is the slot's ``checkpoint_schema`` (1 for a slot without
    it); ``state`` maps the name of every dataset of the slot but ``counts``
    and ``extra`` to its array (a structured array for a compound dataset);
    ``counts`` is (samples, frames) the checkpoint covers; ``extra`` the
    writer's dict.
    """
    try:
        f = open_run(path)
    except OSError as exc:
        raise RunFileError(f"{path} is not a readable HDF5 file: {exc}") from None
    with f:
        if "checkpoint" not in f or "parameters" not in f or "h5md" not in f:
            raise RunFileError(f"{path} is not a bubblemodel run file (no checkpoint/parameters/h5md groups)")
        if f["parameters"].attrs.get("schema") != SCHEMA:
            raise RunFileError(f"{path} has schema {f['parameters'].attrs.get('schema')!r}, expected {SCHEMA!r}")
        cur = int(f["checkpoint/current"][0])
        if cur < 0:
            raise RunFileError(f"{path} holds no checkpoint yet (it was stopped before its first chunk); start it again")
        slot = f[f"checkpoint/slot{cur}"]
        version = int(slot.attrs.get("checkpoint_schema", 1))
        if not 1 <= version <= CHECKPOINT_SCHEMA:
            raise RunFileError(f"{path} holds a checkpoint of schema {version}; this version of bubblemodel "
                               f"reads schemas 1 to {CHECKPOINT_SCHEMA}")
        state = {k: slot[k][...] for k in slot if k not in SLOT_BOOKKEEPING}
        counts = slot["counts"][...]
        extra = json.loads(bytes(slot["extra"][...]).decode().strip() or "{}")
        return version, state, counts, extra


def truncate_to_checkpoint(path, counts, observables, frames):
    """Rewrite ``path`` as a clean file whose series end at the checkpoint's counts.

    Works on a file whose writer was killed (read through SWMR); the original
    is replaced atomically only after the copy is complete.
    """
    fd, tmp = tempfile.mkstemp(suffix=".h5", dir=os.path.dirname(os.path.abspath(path)))
    os.close(fd)
    try:
        with open_run(path) as src, _open(tmp, "w") as dst:
            for key in src:
                src.copy(src[key], dst, name=key)
            for k, v in src.attrs.items():
                dst.attrs[k] = v
            for name in observables:
                g = dst["observables"][name]
                for d in ("step", "time", "value"):
                    g[d].resize((int(counts[0]),) + g[d].shape[1:])
            if frames:
                for g in (dst["particles/bubbles/position"], dst["particles/bubbles/box/edges"]):
                    for d in ("step", "time", "value"):
                        g[d].resize((int(counts[1]),) + g[d].shape[1:])
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
