"""Columnar, compressed encoding of signal chunks: named float64 columns in, bytes out.

The stored form of a :class:`~backend.sim.messages.Chunk` (``signal_chunk.data``): encoded where
the chunk is made (a device worker encodes its chunks before sending them, so the service's
writer only stores them), decoded by ``services.trials``."""

from __future__ import annotations

import io

import numpy as np
from numpy.typing import NDArray


def encode(columns: dict[str, NDArray[np.float64]]) -> bytes:
    """Compress equal-length columns (``np.savez_compressed``, no pickling)."""
    lengths = {len(v) for v in columns.values()}
    if len(lengths) > 1:
        raise ValueError(f"columns differ in length: {sorted(lengths)}")
    buf = io.BytesIO()
    arrays = {k: np.asarray(v, dtype=np.float64) for k, v in columns.items()}
    np.savez_compressed(buf, **arrays)  # type: ignore[arg-type]
    return buf.getvalue()


def decode(data: bytes) -> dict[str, NDArray[np.float64]]:
    with np.load(io.BytesIO(data), allow_pickle=False) as z:
        return {k: z[k] for k in z.files}
