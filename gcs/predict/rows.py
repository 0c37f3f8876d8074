"""Per-UE state held as rows of arrays, addressed by UE id (shared by the streaming predictor and the guard)."""

from __future__ import annotations

from collections.abc import Sequence

import numpy as np
from numpy.typing import NDArray


def drop_rows(index: dict[str, int], ue_ids: Sequence[str]) -> tuple[dict[str, int], NDArray[np.int64]] | None:
    """The compacted id -> row index without ``ue_ids``, and the old rows to keep in order; None if none is known."""
    gone = {index[u] for u in ue_ids if u in index}
    if not gone:
        return None
    keep = np.array([i for i in range(len(index)) if i not in gone], dtype=np.int64)
    order = sorted((i, u) for u, i in index.items() if i not in gone)
    return {u: j for j, (_, u) in enumerate(order)}, keep
