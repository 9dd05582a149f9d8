"""Run files: HDF5 laid out after H5MD 1.1, appendable, resumable.

Layout (the names are a contract that ``avalanche`` and ``analysis`` rely on)::

    h5md/                      attrs version = [1, 1]; creator/{name, version}; author/{name}
    particles/bubbles/
        box/                   attrs dimension, boundary = ["periodic", "none"(, "periodic")],
                               edges_fixed = [L, H(, L)]
            edges/{step, time, value}       (frames, d), the same [L, H(, L)] at every frame
        radius                 (n,)        time-independent
        role                   (n,) int8   0 bulk, -1 bottom wall, +1 top wall
        position/{step, time, value}       value (frames, n, d), unwrapped periodic coordinates
    observables/<name>/{step, time, value} scalar series: elastic_energy, shear_stress,
                                           pressure, strain (and protocol extras); all share
                                           one step/time pair (hard links, as H5MD allows)
    parameters/                attrs: every input, the package version, the protocol
    checkpoint/                state to resume from (two slots, `current` names the valid one)

Every dataset has a ``units`` attribute (tau_d for time, <R> for lengths, F0
for stresses and forces, F0 <R> for energies).  Time series are chunked and
resizable: scalar series uncompressed in chunks of 1024 samples (48 bytes per
sample for the four series of a shear run), positions gzip-compressed one
frame per chunk.

Crash safety: the file is open only while a chunk is appended, and then in
HDF5's single-writer/multiple-reader mode, whose ordered metadata writes keep
the file consistent even if the process dies inside the window.  A chunk is
appended first and the checkpoint (with the record counts it covers) written
after, alternating between two slots, so a kill at any moment leaves one
complete checkpoint; ``--resume`` cuts the series back to its counts.  A
file killed inside the window carries HDF5's "open for writing" flag; it can
be read with ``h5py.File(path, "r", swmr=True)`` and :func:`open_run` does
so, and a resume rewrites a clean file.
"""
from __future__ import annotations

import json
import os
import tempfile

import h5py
import numpy as np

SCHEMA = "bubblemodel-run/1"
OBS_UNITS = {"elastic_energy": "F0 <R>", "shear_stress": "F0", "pressure": "F0", "strain": "1",
             "applied_stress": "F0", "residual_force": "F0", "iterations": "1", "slip": "1"}
CHECKPOINT_FIELDS = ("pos", "image", "ref", "pi", "pj", "vel", "drprev", "fp", "ip", "fs", "istate")


class RunFileError(ValueError):
    """A file that is not a run file of this project, or one that cannot be resumed."""


def _version():
    from importlib import metadata

    try:
        return metadata.version("bubblemodel")
    except metadata.PackageNotFoundError:  # pragma: no cover
        return "0+unknown"


def _series(group, name, value_shape=(), dtype="f8", units="1", clock=None):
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
        t.attrs["units"] = "tau_d"
    if value_shape:
        v = g.create_dataset("value", shape=(0,) + tuple(value_shape), maxshape=(None,) + tuple(value_shape),
                             dtype=dtype, chunks=(1,) + tuple(value_shape), compression="gzip",
                             compression_opts=4, shuffle=True)
    else:
        v = g.create_dataset("value", shape=(0,), maxshape=(None,), dtype=dtype, chunks=(1024,))
    v.attrs["units"] = units
    return g


def _open(path, mode):
    return h5py.File(path, mode, libver="latest")


def open_run(path):
    """Open a run file for reading (also one whose writer was killed)."""
    try:
        return h5py.File(path, "r")
    except OSError as exc:
        if "open for write" in str(exc):
            return h5py.File(path, "r", swmr=True)
        raise


def create(path, *, parameters: dict, radius, role, L, H, dim, observables, frames: bool, overwrite=False):
    """Create a run file with its static data and empty, resizable series.

    Raises
    ------
    FileExistsError
        When ``path`` exists and ``overwrite`` is false (nothing is touched).
    """
    path = os.fspath(path)
    if os.path.exists(path) and not overwrite:
        raise FileExistsError(f"{path} exists; pass --overwrite to replace it or --resume to continue it")
    directory = os.path.dirname(os.path.abspath(path))
    if not os.access(directory, os.W_OK):
        raise PermissionError(f"cannot write in {directory}")
    with _open(path, "w") as f:
        h = f.create_group("h5md")
        h.attrs["version"] = np.array([1, 1], np.int32)
        c = h.create_group("creator")
        c.attrs["name"] = "bubblemodel"
        c.attrs["version"] = _version()
        a = h.create_group("author")
        a.attrs["name"] = os.environ.get("USER", "unknown")
        b = f.create_group("particles/bubbles")
        pos_group = _series(b, "position", (len(radius), dim), units="<R>") if frames else None
        box = b.create_group("box")
        box.attrs["dimension"] = np.int32(dim)
        box.attrs["boundary"] = np.array(["periodic", "none", "periodic"][:dim], dtype=h5py.string_dtype())
        # time-dependent (one entry per position frame), as MDAnalysis' H5MD reader requires
        if frames:
            _series(box, "edges", (dim,), units="<R>", clock=pos_group)
        box.attrs["edges_fixed"] = np.array([L, H, L][:dim], np.float64)
        r = b.create_dataset("radius", data=np.asarray(radius, np.float64))
        r.attrs["units"] = "<R>"
        ro = b.create_dataset("role", data=np.asarray(role, np.int8))
        ro.attrs["units"] = "1"
        ro.attrs["meaning"] = "0 bulk, -1 bottom wall, +1 top wall"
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


class Writer:
    """Appends chunks to a run file and writes checkpoints after them."""

    def __init__(self, path, observables, frames: bool):
        self.path = os.fspath(path)
        self.observables = list(observables)
        self.frames = frames

    def append(self, step, time, values: dict, frames=None, checkpoint: dict | None = None, extra=None):
        """Append one chunk of samples (and frames), then the checkpoint.

        ``values[name]`` are the observable samples at ``step``/``time``;
        ``frames = (step, time, positions)``; ``checkpoint`` maps names to arrays.
        """
        with _open(self.path, "r+") as f:
            if checkpoint is not None:
                self._ensure_slots(f, checkpoint)
            f.swmr_mode = True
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
                cur = int(f["checkpoint/current"][0])
                slot = f[f"checkpoint/slot{1 - cur if cur >= 0 else 0}"]
                counts = {name: obs[name]["step"].shape[0] for name in self.observables}
                nfr = f["particles/bubbles/position/step"].shape[0] if self.frames else 0
                for k, v in checkpoint.items():
                    v = np.asarray(v)
                    d = slot[k]
                    if d.shape != v.shape:
                        d.resize(v.shape)
                    d[...] = v
                slot["counts"][...] = np.array([counts[self.observables[0]], nfr], np.int64)
                slot["extra"][...] = np.frombuffer(json.dumps(extra or {}).ljust(4096).encode()[:4096], np.uint8)
                f.flush()
                f["checkpoint/current"][0] = 1 - cur if cur >= 0 else 0
                f.flush()

    def _ensure_slots(self, f, checkpoint):
        ck = f["checkpoint"]
        for s in ("slot0", "slot1"):
            if s in ck:
                continue
            g = ck.create_group(s)
            for k, v in checkpoint.items():
                v = np.asarray(v)
                g.create_dataset(k, shape=v.shape, maxshape=(None,) * v.ndim, dtype=v.dtype,
                                 chunks=tuple(max(1, x) for x in v.shape) if v.ndim else None)
            g.create_dataset("counts", shape=(2,), dtype="i8")
            g.create_dataset("extra", shape=(4096,), dtype="u1")

    def finish(self, attrs: dict | None = None):
        with _open(self.path, "r+") as f:
            for k, v in (attrs or {}).items():
                f["parameters"].attrs[k] = v
            f["parameters"].attrs["complete"] = True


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


def read_parameters(path) -> dict:
    with open_run(path) as f:
        if "parameters" not in f or "h5md" not in f:
            raise RunFileError(f"{path} is not a bubblemodel run file (no h5md/parameters groups)")
        return {k: (v.item() if hasattr(v, "item") else v) for k, v in f["parameters"].attrs.items()}


def read_checkpoint(path):
    """The last complete checkpoint: (state arrays, counts (samples, frames), extra dict)."""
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
        state = {k: slot[k][...] for k in CHECKPOINT_FIELDS if k in slot}
        counts = slot["counts"][...]
        extra = json.loads(bytes(slot["extra"][...]).decode().strip() or "{}")
        return state, counts, extra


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
