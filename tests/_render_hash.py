"""Hashes of generator output, for tests that prove a render stays byte-identical."""

from __future__ import annotations

import hashlib
from collections.abc import Iterable

import numpy as np

PAIR_KEYS = ("image1", "image2", "sem1", "sem2", "flow_occ", "valid_occ", "valid_noc",
             "obj_map")
SEQUENCE_KEYS = ("image", "semantic", "flow", "valid_occ")


def pair_sha(pair: dict) -> str:
    """sha256 over a `render_pair` result's arrays (names, dtypes and bytes)."""
    m = hashlib.sha256()
    for k in PAIR_KEYS:
        a = np.ascontiguousarray(np.asarray(pair[k]))
        m.update(k.encode())
        m.update(str(a.dtype).encode())
        m.update(a.tobytes())
    return m.hexdigest()


def sequence_sha(frames: Iterable[dict]) -> str:
    """sha256 over the arrays of `render_sequence` frames (the keys each frame has)."""
    m = hashlib.sha256()
    for it in frames:
        for k in SEQUENCE_KEYS:
            if k in it:
                m.update(np.ascontiguousarray(it[k]).tobytes())
    return m.hexdigest()
