"""The file-consistency flags of an HDF5 superblock (versions 2 and 3), what ``h5clear -s`` clears.

A process that dies while it holds an HDF5 file open for writing in the
latest format leaves the superblock's status flags set; the library then
refuses every later open ("file is already open for write"), and a SWMR
reader too unless the writer was in SWMR mode.  :func:`clear_status_flags`
zeroes the flags and rewrites the superblock's checksum, Bob Jenkins'
lookup3 ``hashlittle`` with seed 0 as the HDF5 file format specification
(section "Superblock", version 2) prescribes.
"""
from __future__ import annotations

import os

SIGNATURE = b"\x89HDF\r\n\x1a\n"
_MASK = 0xFFFFFFFF


def _rot(x, k):
    return ((x << k) | (x >> (32 - k))) & _MASK


def _mix(a, b, c):
    a = (a - c) & _MASK; a ^= _rot(c, 4); c = (c + b) & _MASK
    b = (b - a) & _MASK; b ^= _rot(a, 6); a = (a + c) & _MASK
    c = (c - b) & _MASK; c ^= _rot(b, 8); b = (b + a) & _MASK
    a = (a - c) & _MASK; a ^= _rot(c, 16); c = (c + b) & _MASK
    b = (b - a) & _MASK; b ^= _rot(a, 19); a = (a + c) & _MASK
    c = (c - b) & _MASK; c ^= _rot(b, 4); b = (b + a) & _MASK
    return a, b, c


def _final(a, b, c):
    c ^= b; c = (c - _rot(b, 14)) & _MASK
    a ^= c; a = (a - _rot(c, 11)) & _MASK
    b ^= a; b = (b - _rot(a, 25)) & _MASK
    c ^= b; c = (c - _rot(b, 16)) & _MASK
    a ^= c; a = (a - _rot(c, 4)) & _MASK
    b ^= a; b = (b - _rot(a, 14)) & _MASK
    c ^= b; c = (c - _rot(b, 24)) & _MASK
    return c


def lookup3(data: bytes, initval: int = 0) -> int:
    """Jenkins' lookup3 ``hashlittle`` of ``data`` (the checksum of HDF5's metadata)."""
    n = len(data)
    a = b = c = (0xDEADBEEF + n + initval) & _MASK
    if n == 0:
        return c
    k = 0
    while n - k > 12:
        w = [int.from_bytes(data[k + 4 * i:k + 4 * i + 4], "little") for i in range(3)]
        a, b, c = _mix((a + w[0]) & _MASK, (b + w[1]) & _MASK, (c + w[2]) & _MASK)
        k += 12
    tail = data[k:].ljust(12, b"\0")
    w = [int.from_bytes(tail[4 * i:4 * i + 4], "little") for i in range(3)]
    return _final((a + w[0]) & _MASK, (b + w[1]) & _MASK, (c + w[2]) & _MASK)


def _superblock(head: bytes):
    """(offset of the flags byte, superblock length) of a version 2/3 superblock at the start of ``head``."""
    if head[:8] != SIGNATURE:
        raise ValueError("no HDF5 signature at the start of the file (a user block is not supported)")
    version, size_of_offsets = head[8], head[9]
    if version not in (2, 3):
        raise ValueError(f"superblock version {version} has no status flags to clear")
    return 11, 12 + 4 * size_of_offsets + 4


def status_flags(path) -> int:
    """The status-flags byte of the superblock of ``path`` (0 for a file closed cleanly)."""
    with open(os.fspath(path), "rb") as fh:
        head = fh.read(64)
    flags_at, _ = _superblock(head)
    return head[flags_at]


def clear_status_flags(path) -> None:
    """Zero the superblock's status flags of ``path`` and rewrite its checksum, in place.

    Raises
    ------
    ValueError
        When ``path`` has no version 2/3 superblock at offset 0, or the stored
        checksum does not match the superblock (nothing is written then).
    """
    with open(os.fspath(path), "r+b") as fh:
        head = fh.read(64)
        flags_at, size = _superblock(head)
        block = bytearray(head[:size])
        if lookup3(bytes(block[:-4])) != int.from_bytes(block[-4:], "little"):
            raise ValueError(f"{os.fspath(path)}: the superblock's checksum does not match its contents")
        block[flags_at] = 0
        block[-4:] = lookup3(bytes(block[:-4])).to_bytes(4, "little")
        fh.seek(0)
        fh.write(block)
