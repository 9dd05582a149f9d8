"""When a step is written: the recording rule of the time loop, apart from the steppers.

A step is written when it is a strict local extremum of E or of sigma (equal
neighbours do not change the direction), a multiple of ``stride``, the first
step, the first step at or after each ``grid`` time, or the last step of the
run (reaching ``t_end``, or the step budget when ``prm.final`` is set; any
other chunk boundary writes nothing, so the record does not depend on how the
run was chunked).  So every extremum of the full-resolution series is kept.

The buffers of one chunk travel as :class:`Buffers`; ``counts`` holds the
samples and frames written so far.
"""
from __future__ import annotations

import collections

import numpy as np

from .config import jit_glue

#: one chunk's output buffers: rec_step (M,), rec_val (M, 5) t, strain, E, sigma, P;
#: frame_step (F,), frame_time (F,), frames (F, n, d) unwrapped positions; counts (2,) samples, frames
#: most samples a step records within it (:mod:`simcore.steppers.localsteps`); each may write two rows
MAX_INNER = 128

Buffers = collections.namedtuple("Buffers", ["rec_step", "rec_val", "frame_step", "frame_time", "frames", "counts"])


def new_buffers(n, d, samples, frames, with_frames):
    """Empty :class:`Buffers` for ``samples`` samples and (``with_frames``) ``frames`` frames."""
    nf = frames if with_frames else 0
    return Buffers(np.zeros(samples, np.int64), np.zeros((samples, 5)), np.zeros(nf, np.int64), np.zeros(nf),
                   np.zeros((nf, n, d)), np.zeros(2, np.int64))


@jit_glue
def buffers_full(rec_step, frame_step, counts, frame_every, inner_rows):
    """Whether the next step might not fit: flush first (``inner_rows``: the most rows a step's inner samples
    may write, 0 or ``2 MAX_INNER``)."""
    return counts[0] >= rec_step.size - 3 - inner_rows or (frame_every > 0 and counts[1] >= frame_step.size)


@jit_glue
def _emit(rec_step, rec_val, counts, step, t, strain, e, sig, P):
    m = counts[0]
    rec_step[m] = step
    rec_val[m, 0] = t
    rec_val[m, 1] = strain
    rec_val[m, 2] = e
    rec_val[m, 3] = sig
    rec_val[m, 4] = P
    counts[0] = m + 1


@jit_glue
def _extremum(s, e, sig):
    """Update the directions of E and sigma; whether the previous sample was an extremum of either."""
    ext = False
    de = e - s.prev_energy
    if de != 0.0:
        dn = 1 if de > 0 else -1
        if s.dir_energy != 0 and dn != s.dir_energy:
            ext = True
            if dn > 0:
                s.drops += 1  # a decreasing run of E ended: a raw event (no noise floor)
        s.dir_energy = dn
    ds = sig - s.prev_stress
    if ds != 0.0:
        dn = 1 if ds > 0 else -1
        if s.dir_stress != 0 and dn != s.dir_stress:
            ext = True
        s.dir_stress = dn
    return ext


@jit_glue
def record(st, prm, grid, rec_step, rec_val, counts, e, sig, P, done):
    """Apply the recording rule to the step at ``st``'s time with observables ``e, sig, P``."""
    s = st[0]
    step, t, strain = s.step, s.t, s.strain
    if s.have_prev == 0:
        forced = True
        s.have_prev = 1
    else:
        ext = _extremum(s, e, sig)
        if ext and prm.extrema and s.last_emitted != step - 1:
            _emit(rec_step, rec_val, counts, step - 1, s.prev_t, s.prev_strain, s.prev_energy, s.prev_stress,
                  s.prev_pressure)
            s.last_emitted = step - 1
        forced = (done and (prm.final or t >= prm.t_end)) or (prm.stride > 0 and step % prm.stride == 0)
        g = s.grid_index
        while g < grid.size and grid[g] <= t:
            forced = True
            g += 1
        s.grid_index = g
    # a chunk that ended on its step budget is re-entered at the same step: write it once
    if forced and s.last_emitted != step:
        _emit(rec_step, rec_val, counts, step, t, strain, e, sig, P)
        s.last_emitted = step
    s.prev_t = t
    s.prev_strain = strain
    s.prev_energy = e
    s.prev_stress = sig
    s.prev_pressure = P


@jit_glue
def record_frame(st, prm, frame_step, frame_time, frames, counts, pos, image, done):
    """Store the unwrapped positions when the frame rule asks for this step."""
    s = st[0]
    step = s.step
    if prm.frame_every > 0 and s.last_frame != step and (
            step % prm.frame_every == 0 or (done and (prm.final or s.t >= prm.t_end))):
        s.last_frame = step
        nf = counts[1]
        frame_step[nf] = step
        frame_time[nf] = s.t
        n, d = pos.shape
        for i in range(n):
            for a in range(d):
                frames[nf, i, a] = pos[i, a] + (image[i, a] * prm.L if a != 1 else 0.0)
        counts[1] = nf + 1
