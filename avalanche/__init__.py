"""Avalanche statistics of the bubble model: events, size distributions, fits, reproductions.

``avalanche.Run`` reads a run file (:mod:`avalanche.run`); it is imported on first use, so
that ``import avalanche`` stays cheap for the command line.
"""
__version__ = "0.1.0"

__all__ = ["Frame", "Run"]


def __getattr__(name):
    if name in __all__:
        from . import run

        return getattr(run, name)
    raise AttributeError(f"module 'avalanche' has no attribute {name!r}")
