"""Avalanche statistics of the bubble model: events, size distributions, fits, reproductions."""
__version__ = "0.1.0"
