"""One run file as one object: parameters, series, frames, events, contacts.

>>> run = Run("run.h5")                       # doctest: +SKIP
>>> run.series.plot(x="strain", y="E")        # doctest: +SKIP
>>> f = run.frame(-1)                         # doctest: +SKIP
>>> Coordination().compute(f).Z               # doctest: +SKIP

Every read goes through :mod:`avalanche.runio` (and so :mod:`simcore.runfile`,
which holds the layout): a missing file raises ``FileNotFoundError``, a file
that is not a run file ``ValueError``.  A :class:`Frame` carries the arrays that
the :mod:`analysis` classes read (``pos``, ``radius``, ``role``, ``L``, ``H``),
so ``ContactNetwork().compute(frame)`` works; the positions are wrapped into
the box and ``image`` counts the periods, whichever way the file stores them.
"""
from __future__ import annotations

import dataclasses
import os

import numpy as np
import pandas as pd

from . import runio

__all__ = ["Frame", "FrameIndexError", "Run"]


class FrameIndexError(IndexError, ValueError):
    """A frame index outside the file's frames (both an IndexError and a ValueError)."""

#: :func:`avalanche.runio.read_series` column -> :attr:`Run.series` column.
SERIES_COLUMNS = {"step": "step", "time": "t", "strain": "strain", "energy": "E", "stress": "sigma",
                  "pressure": "P"}


@dataclasses.dataclass(frozen=True, eq=False)
class Frame:
    """One stored configuration (read-only arrays).

    Attributes
    ----------
    pos : (n, d) float64
        Centres, <R>; periodic coordinates (every axis but 1) wrapped into ``[0, L)``.
    image : (n, d) int64
        Periods crossed: ``pos + image * L`` are the unwrapped positions
        (:attr:`unwrapped`).  Zero where the file stores wrapped frames (the stress ramp).
    radius : (n,) float64
    role : (n,) int8
        0 bulk, -1 bottom wall, +1 top wall.
    L, H : float
        Period and wall separation, <R>.
    dim : int
    time : float
        tau_d.
    strain : float
        The run's strain at this frame (NaN when the series does not reach it).
    step : int
    index : int or None
        The frame's index in the file; None for :meth:`Run.reference`.
    """

    pos: np.ndarray
    image: np.ndarray
    radius: np.ndarray
    role: np.ndarray
    L: float
    H: float
    dim: int
    time: float
    strain: float
    step: int
    index: int | None

    @classmethod
    def from_positions(cls, positions, *, radius, role, L, H, time, strain, step, index):
        """Wrap ``positions`` (n, d) into the box and count the images."""
        unwrapped = np.asarray(positions, np.float64)
        image = np.zeros(unwrapped.shape, np.int64)
        periodic = [a for a in range(unwrapped.shape[1]) if a != 1]
        image[:, periodic] = np.floor(unwrapped[:, periodic] / L).astype(np.int64)
        pos = unwrapped - image * L
        over = np.zeros(pos.shape, bool)
        over[:, periodic] = pos[:, periodic] >= L  # x - floor(x / L) L of a tiny negative x rounds to L
        pos[over], image[over] = 0.0, image[over] + 1
        arrays = [pos, image, np.array(radius, np.float64), np.array(role, np.int8)]
        for a in arrays:
            a.flags.writeable = False
        return cls(*arrays, float(L), float(H), unwrapped.shape[1], float(time), float(strain), int(step), index)

    @property
    def unwrapped(self) -> np.ndarray:
        """``pos + image * L`` (n, d): the positions with the periods crossed added back."""
        return self.pos + self.image * self.L

    @property
    def n(self) -> int:
        """Number of bubbles."""
        return self.pos.shape[0]

    def __repr__(self):
        which = "reference" if self.index is None else f"frame {self.index}"
        return (f"Frame({which}: {self.n} bubbles, {self.dim}-D, L={self.L:.4g}, H={self.H:.4g}, "
                f"step={self.step}, t={self.time:.6g}, strain={self.strain:.6g})")


class Run:
    """A run file, read lazily.

    Parameters
    ----------
    path : str or path-like
        A run file written by ``avalanche simulate`` or :mod:`simcore.protocols`.

    Attributes
    ----------
    path : str
    parameters : dict
        Every input and report of the run (the file's ``parameters`` attributes).
    protocol : str
        ``"steady-shear"``, ``"step-strain"`` or ``"stress-ramp"``.
    L, H : float
    dim : int
    n_frames : int
        Stored configurations; :meth:`frame` takes ``0 .. n_frames - 1`` (negative from the end).
    frames_wrapped : bool or None
        How the file stores its frames (None without frames); :meth:`frame` wraps either way.

    Raises
    ------
    FileNotFoundError
        No such file.
    ValueError
        A directory, not HDF5, or not a run file.
    """

    def __init__(self, path):
        self.path = os.fspath(path)
        self.parameters = runio.read_parameters(self.path)
        box = runio.read_box(self.path)
        self.dim = box["dimension"]
        self.L, self.H = float(box["edges"][0]), float(box["edges"][1])
        self.n_frames = box["n_frames"]
        self.frames_wrapped = box["frames_wrapped"]
        self._bubbles = runio.read_bubbles(self.path)
        self._series = None  # runio.read_series, the columns avalanche.events reads
        self._table = None  # the same, renamed, with the file's further observables

    @property
    def protocol(self) -> str:
        return str(self.parameters.get("protocol", "unknown"))

    @property
    def complete(self) -> bool:
        """Whether the run finished (False for an interrupted or running one)."""
        return bool(self.parameters.get("complete", False))

    @property
    def n(self) -> int:
        """Bubbles per side."""
        return int(self.parameters["n"])

    @property
    def series(self) -> pd.DataFrame:
        """The recorded series: ``step``, ``t`` (tau_d), ``strain``, ``E`` (F0 <R>), ``sigma`` (F0),
        ``P`` (F0), then any further observable of the file (the stress ramp's
        ``applied_stress``, ``residual_force``, ``iterations``, ``slip``).  A copy: read once,
        returned afresh at every access."""
        if self._table is None:
            df = self._raw_series().rename(columns=SERIES_COLUMNS)
            known = set(runio.OBSERVABLES.values()) | {"step", "time"}
            extra = runio.read_observables(self.path)
            for name in extra:
                if name not in known:
                    df[name] = extra[name]
            self._table = df
        return self._table.copy()

    def _raw_series(self) -> pd.DataFrame:
        if self._series is None:
            self._series = runio.read_series(self.path)
        return self._series

    def _index(self, k) -> int:
        if isinstance(k, bool) or not isinstance(k, (int, np.integer)):
            raise TypeError(f"frame index must be an integer, got {k!r}")
        if self.n_frames == 0:
            raise ValueError(f"{self.path} holds no frames")
        if not -self.n_frames <= k < self.n_frames:
            raise FrameIndexError(f"{self.path} holds {self.n_frames} frames (0 .. {self.n_frames - 1}); "
                             f"there is no frame {k}")
        return int(k) % self.n_frames

    def _strain_at(self, step, time) -> float:
        s = self._raw_series()
        hit = np.flatnonzero(s["step"].to_numpy() == step)
        if hit.size:
            return float(s["strain"].iloc[hit[0]])
        t = s["time"].to_numpy()
        if t.size == 0 or not t[0] <= time <= t[-1]:
            return float("nan")
        return float(np.interp(time, t, s["strain"].to_numpy()))

    def frame(self, k: int) -> Frame:
        """Frame ``k`` (negative counts from the end) as a :class:`Frame`.

        Its strain is the series' value at the frame's step, or interpolated in
        time between samples.  For a step strain, frame 0 is right after the
        step; the configuration before it is :meth:`reference`.

        Raises
        ------
        FrameIndexError
            ``k`` out of range (the message says how many frames there are); an
            ``IndexError`` and a ``ValueError``.
        ValueError
            The file holds no frames.
        """
        k = self._index(k)
        step, time, pos = runio.read_frames(self.path, k)
        return Frame.from_positions(pos, radius=self._bubbles["radius"], role=self._bubbles["role"], L=self.L,
                                    H=self.H, time=time, strain=self._strain_at(step, time), step=step, index=k)

    def frames(self):
        """Every frame, in order (one read each)."""
        return (self.frame(k) for k in range(self.n_frames))

    def reference(self) -> Frame:
        """The equilibrated configuration before the protocol started (strain 0, t = 0, step 0).

        For a step strain this is the configuration before the step, the
        reference of :class:`analysis.NonaffineField`:
        ``NonaffineField().compute(run.reference(), run.frame(-1))``.

        Raises
        ------
        ValueError
            The file stores no such positions (the stress ramp: use ``frame(0)``).
        """
        pos = runio.read_equilibrium(self.path)
        if pos is None:
            raise ValueError(f"{self.path} ({self.protocol}) stores no equilibrium positions; "
                             "its first stored configuration is frame(0)")
        return Frame.from_positions(pos, radius=self._bubbles["radius"], role=self._bubbles["role"], L=self.L,
                                    H=self.H, time=0.0, strain=0.0, step=0, index=None)

    def events(self, *, skip_strain: float = 0.0, **kwargs) -> pd.DataFrame:
        """The avalanche events of the series, :func:`avalanche.events.detect_events`.

        Parameters
        ----------
        skip_strain : float
            Leave out the first ``skip_strain`` of strain (the transient), as
            ``avalanche detect --skip-strain``.
        **kwargs
            Passed on (``threshold_factor``, ``on``, ``e_b``, ...); ``n`` and
            ``dim`` come from the file.

        Returns
        -------
        DataFrame
            One row per event (``dE``, ``x = dE / E_b``, ...); ``attrs`` holds
            ``e_b``, ``threshold``, ``n`` and ``on``.
        """
        from .events import detect_events

        if not skip_strain >= 0:
            raise ValueError(f"skip_strain must be >= 0, got {skip_strain}")
        s = self._raw_series()
        if skip_strain:
            g = s["strain"].to_numpy(np.float64)
            s = s.loc[g >= g[0] + skip_strain].reset_index(drop=True)
        if len(s) < 2:
            raise ValueError(f"{self.path}: fewer than two samples to detect events in"
                             + (f" after skip_strain={skip_strain:g}" if skip_strain else ""))
        kwargs.setdefault("n", self.n)
        kwargs.setdefault("dim", self.dim)
        return detect_events(s, **kwargs)

    def contacts(self, k: int) -> pd.DataFrame:
        """The contacts of frame ``k``, :func:`analysis.network.contact_forces`, one row each.

        Columns ``i``, ``j`` (i < j), ``overlap``, ``k`` (1/S), ``force`` (F0), ``stiffness``,
        ``energy`` (F0 <R>), ``wrap`` (crosses the periodic boundary) and ``rx``, ``ry``
        (, ``rz``): the minimum-image ``r_i - r_j``.
        """
        from analysis.network import contact_forces

        f = self.frame(k)
        c = contact_forces(f.pos, f.radius, f.L, float(self.parameters.get("alpha", 2.0)))
        cols = {"i": c["pi"], "j": c["pj"]}
        cols.update({name: c[name] for name in ("overlap", "k", "force", "stiffness", "energy", "wrap")})
        cols.update({f"r{a}": c["rij"][:, m] for m, a in enumerate("xyz"[:f.dim])})
        return pd.DataFrame(cols)

    def system(self, k: int | None = None):
        """Frame ``k`` (or :meth:`reference` when None) as a :class:`simcore.system.System`.

        The analysis classes take it as they take a :class:`Frame`; simcore's
        minimiser and integrators take it too.
        """
        from simcore.system import System, SystemParams

        f = self.reference() if k is None else self.frame(k)
        p = self.parameters
        h = p.get("h_over_l")
        params = SystemParams(n=self.n, phi=float(p["phi"]), w=float(p["w"]), dim=self.dim,
                              alpha=float(p.get("alpha", 2.0)), seed=int(p.get("seed", 0)),
                              h_over_l=float(h) if isinstance(h, (int, float)) else None,
                              aspect=int(p.get("aspect", 1)))
        return System(params, f.pos.copy(), f.radius.copy(), f.role.copy())

    def __repr__(self):
        p = self.parameters
        state = "complete" if self.complete else "incomplete"
        try:
            samples = f"{len(self._raw_series())} samples"
        except ValueError:
            samples = "no series"
        return (f"Run({self.path!r}: {self.protocol}, {state}, n={p.get('n')}, dim={self.dim}, "
                f"phi={p.get('phi')}, L={self.L:.4g}, H={self.H:.4g}; {samples}, {self.n_frames} frames"
                f"{' (stored wrapped)' if self.frames_wrapped else ''})")
