"""Numba compile settings, in one place.

``cache=True`` writes compiled kernels to disk (:data:`CACHE_DIR`, one
directory per state of the sources), so only the first process on a machine
pays the compile time; later runs, test sessions and Dask workers load the
machine code from disk.  ``fastmath`` stays
off: the events of interest are 1e-7 of a bubble's energy and reassociation
would change bits between kernels that must agree.  No ``parallel=True``: the
systems of the paper are small, and one process per run (Dask) is the right
unit of parallelism; serial loops also keep every sum in a fixed order, so
the same seed gives the same bits.
"""
from __future__ import annotations

import contextlib
import hashlib
import os
import pathlib
import sys
import tempfile
import types

import numba


#: the packages whose modules numba compiles with ``cache=True`` (:func:`_source_key`, :func:`_stamp_key`)
COMPILED_PACKAGES = ("simcore", "analysis", "avalanche")


def _source_key() -> str:
    """A hash of every module of :data:`COMPILED_PACKAGES` and of numba's version.

    numba keys a cached function by its own source file only, so a
    kernel cached in ``loop.py`` that inlines one from ``accel/pairpass.py``
    would go on running the old code after ``accel/pairpass.py`` changed.  One cache directory per state of the sources rules
    that out: any edit or upgrade starts a fresh cache.
    """
    root = pathlib.Path(__file__).resolve().parent.parent
    h = hashlib.sha1(numba.__version__.encode())
    for pkg in COMPILED_PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            h.update(str(f.relative_to(root)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def _cache_dir(key: str) -> str:
    """``$NUMBA_CACHE_DIR`` (else ``$XDG_CACHE_HOME/bubblemodel``, else ``~/.cache/bubblemodel``) / numba-<key>.

    The directory is created and tested for writing here: numba, given a
    directory it cannot use, would silently fall back to caching next to the
    sources, by file, which is the staleness this scheme avoids.  If it is
    not writable, a per-user directory under the system's temporary one is
    used instead.
    """
    base = os.environ.get("NUMBA_CACHE_DIR") or os.path.join(
        os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache"), "bubblemodel")
    for root in (base, os.path.join(tempfile.gettempdir(), f"bubblemodel-{os.getuid() if hasattr(os, 'getuid') else 0}")):
        path = os.path.abspath(os.path.join(root, "numba-" + key))
        try:
            os.makedirs(path, exist_ok=True)
            with tempfile.NamedTemporaryFile(dir=path):
                pass
            return path
        except OSError:
            continue
    raise RuntimeError(f"simcore: no writable directory for numba's cache (tried {base!r} and the temp dir); "
                       "set NUMBA_CACHE_DIR")


#: where the compiled kernels go (:func:`_cache_dir`); old ``numba-*`` siblings can be deleted at will
CACHE_DIR = _cache_dir(_source_key())
numba.config.CACHE_DIR = CACHE_DIR

NJIT = dict(cache=True, fastmath=False, nogil=True, error_model="numpy")

#: the settings of the generic kernels that are compiled only into their cached callers (:func:`jit_inner`)
NJIT_INNER = dict(NJIT, cache=False)


def jit(fn):
    """Decorate ``fn`` with the project's numba settings."""
    numba.config.CACHE_DIR = CACHE_DIR  # numba reloads its config from the environment at each compile
    return numba.njit(**NJIT)(fn)


def jit_glue(fn):
    """Like :func:`jit`, inlined into its callers at numba's IR level (``inline='always'``): for the glue
    between the time loop and a stepper's kernels, and for the kernels a step calls once (the vector steps'
    ``bubble_step`` and ``jacobi_step``), which compile with the loop and cost no call of their own.
    Reference counts: a variable holding a named tuple holds a reference to each of its arrays, and
    handing a named tuple to glue copies it, an atomic increment and decrement per array and call, so glue
    reads the fields it needs first and the loop hands the recorder its arrays, not the tuple; arrays handed
    to glue cost nothing, while a compiled kernel that takes arrays may count each one on entry and exit
    (``benchmarks/nrt_calls.py --by-function`` names where they happen)."""
    return numba.njit(inline="always", **NJIT_INNER)(fn)


def jit_inner(fn):
    """Like :func:`jit`, without an on-disk cache of its own: for a kernel that is compiled only into cached
    callers (a loop's steps, the generic list build), so the cache holds it once, inside them.  numba's cache
    index of a function names the types of every specialisation it holds, and reading it imports their
    modules; a kernel cached apart would name the scalar and the vector types in one index."""
    return numba.njit(**NJIT_INNER)(fn)


#: the qualified names of the functions :func:`jit_entry` made: numba links their callees' optimised code in
#: as it is, without optimising the whole module again (:func:`_install_link_only`)
LINK_ONLY: set = set()


def jit_entry(fn):
    """Like :func:`jit`, for a compiled entry point that calls one large compiled function (a time loop's
    steps): numba does not run LLVM's module passes again over the linked module, whose functions its
    callees' compilations optimised already.  The entry's own code is optimised function by function as
    any kernel's, and calls its callees (and numba's reference counting) instead of inlining them, once
    per call of theirs.  Without fast-math LLVM's passes may not change a floating-point result, so the
    bits are the same either way (``benchmarks/bits.py`` compares whole runs); the saving is a first
    run's compile time (``benchmarks/compile_profile.py``).  :data:`LINK_ONLY` holds bare qualified names:
    a name that an entry uses is not to be used by another compiled function."""
    LINK_ONLY.add(fn.__qualname__)
    return jit(fn)


def _install_link_only():
    """Make numba skip the final module passes of :data:`LINK_ONLY`'s functions (``CPUCodeLibrary``'s
    ``_optimize_final_module``, keyed by the library's name, which numba takes from the function's
    qualified name).  A numba without that method keeps its own behaviour: the entry then compiles as
    :func:`jit` would, a little slower."""
    try:
        from numba.core.codegen import CPUCodeLibrary
    except ImportError:
        return
    optimize = getattr(CPUCodeLibrary, "_optimize_final_module", None)
    if optimize is None or getattr(optimize, "link_only", False):
        return

    def _optimize_final_module(self):
        if self.name not in LINK_ONLY:
            optimize(self)

    _optimize_final_module.link_only = True
    CPUCodeLibrary._optimize_final_module = _optimize_final_module


_install_link_only()


def rebind(fn, name, **names):
    """A copy of the Python function ``fn`` called ``name``, with the globals ``names`` bound anew.

    For code written once and compiled per stepper class (:func:`simcore.loop.loop_for`, the step
    control of :mod:`simcore.steppers.rosenbrock`): each copy calls its class's functions directly,
    so numba inlines their glue at its untyped IR level, once.
    """
    g = dict(fn.__globals__)
    g.update(names)
    code = fn.__code__.replace(co_name=name, **({"co_qualname": name} if sys.version_info >= (3, 11) else {}))
    f = types.FunctionType(code, g, name, fn.__defaults__, fn.__closure__)
    f.__qualname__, f.__module__, f.__doc__ = name, fn.__module__, fn.__doc__  # numba names and caches by these
    return f


def _stamp_key(root) -> str:
    """A hash of where the sources under ``root`` are and of each one's modification time and size.

    numba files a cached kernel under the absolute path of its source and
    trusts it only while that file's modification time and size are the
    ones it was compiled from: a second checkout of the same sources (same
    :data:`CACHE_DIR`) or a touched file compiles again.  The compile
    notice's markers carry this key, so they say "compiled" exactly when
    numba will find its kernels.
    """
    root = pathlib.Path(root).resolve()
    h = hashlib.sha1(str(root).encode())
    for pkg in COMPILED_PACKAGES:
        for f in sorted((root / pkg).rglob("*.py")):
            st = f.stat()
            h.update(f"{f.relative_to(root)}:{st.st_mtime_ns}:{st.st_size}".encode())
    return h.hexdigest()[:12]


_STAMP = _stamp_key(pathlib.Path(__file__).resolve().parent.parent)
_ANNOUNCED = set()
_HEADED = []  # the first ``what`` this process compiled (the long notice is printed once)


def _marker(what: str) -> str:
    return os.path.join(CACHE_DIR, "compiled-" + hashlib.sha1(f"{what}|{_STAMP}".encode()).hexdigest()[:12])


def compiled(what: str) -> bool:
    """Whether :func:`compiling` recorded ``what`` as compiled for the sources as they are."""
    return what in _ANNOUNCED or os.path.exists(_marker(what))


@contextlib.contextmanager
def compiling(what: str):
    """Say once on stderr that ``what`` is being compiled, when numba will not find it in its cache.

    A marker file in :data:`CACHE_DIR`, keyed by ``what`` and by where the
    sources are and their modification times (:func:`_stamp_key`), records
    each ``what`` once its kernels are in the cache, so later processes stay
    quiet.  The first notice of a process says how long it takes; the notice
    goes to stderr whether or not it is a terminal.
    """
    marker = _marker(what)
    first = not compiled(what)
    if first and not _HEADED:
        _HEADED.append(what)
        print("simcore: compiling numba kernels (once for each scheme and kernel a run first uses, up to a "
              f"minute; cached in {CACHE_DIR})", file=sys.stderr, flush=True)
    _ANNOUNCED.add(what)
    if first:
        print(f"simcore: compiling {what}", file=sys.stderr, flush=True)
    yield
    if first:
        try:
            with open(marker, "w"):
                pass
        except OSError:
            pass
