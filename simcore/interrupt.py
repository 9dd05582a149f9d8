"""Ctrl-C at chunk boundaries.

The time loop runs in compiled numba code that holds no Python state a
``KeyboardInterrupt`` could unwind cleanly: an interrupt raised by Python's
default SIGINT handler while a compiled call is running surfaces as
numba's ``SystemError: ... returned a result with an exception set``.
:class:`DeferredInterrupt` replaces the handler, for the duration of a
``with`` block, by one that only sets a flag; the chunked driver checks the
flag between chunks (after the chunk and its checkpoint are written) and
raises ``KeyboardInterrupt`` there.  A second Ctrl-C while the flag is set
raises at once (for a stop during a long compilation, which runs Python code).

The handler is installed only in the main thread and only where SIGINT has
Python's default handler, so an embedding application's own handler and the
worker threads of a Dask cluster are left alone (there the flag stays unset).
"""
from __future__ import annotations

import signal
import sys
import threading


class DeferredInterrupt:
    """Context manager: SIGINT sets :attr:`pending`; :meth:`check` raises ``KeyboardInterrupt`` if set."""

    def __init__(self):
        self.pending = False
        self._previous = None

    def __enter__(self):
        if (threading.current_thread() is threading.main_thread()
                and signal.getsignal(signal.SIGINT) is signal.default_int_handler):
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.pending:
            raise KeyboardInterrupt
        self.pending = True
        print("\nsimcore: stopping after the current chunk and its checkpoint (Ctrl-C again to stop now)",
              file=sys.stderr, flush=True)

    def check(self):
        """Raise ``KeyboardInterrupt`` if a SIGINT arrived inside the block."""
        if self.pending:
            raise KeyboardInterrupt

    def __exit__(self, *exc):
        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
            self._previous = None
        return False


def is_interrupt(exc: BaseException) -> bool:
    """Whether ``exc`` is a ``KeyboardInterrupt`` or an error raised because of one (numba's
    ``SystemError`` for a SIGINT inside a compiled call carries it as its context or cause)."""
    seen = set()
    while exc is not None and id(exc) not in seen:
        if isinstance(exc, KeyboardInterrupt):
            return True
        seen.add(id(exc))
        exc = exc.__cause__ or exc.__context__
    return False
