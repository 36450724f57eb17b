"""The batched engine's finiteness checks: which runs' signals of this step are not finite.

A run fails when the sum of its signals (command fields, estimate fields, plant state) is not finite — what
``~np.isfinite(a + b + …)`` says, in one compiled pass (a batch of few runs pays per numpy call, not per
value, and these checks run several times a step).
"""

from __future__ import annotations

import math

import numpy as np
from numba import literal_unroll, njit


@njit(cache=True)
def not_finite(columns: tuple[np.ndarray, ...]) -> tuple[np.ndarray, bool]:
    """(mask, any): ``mask[r]`` is True where Σ_j columns[j][r] (summed left to right, as ``a + b + …``)
    is not finite; ``any`` whether some run is. ``columns``: a tuple of (N,) float64 arrays."""
    first = columns[0]
    mask = np.zeros(first.shape[0], dtype=np.bool_)
    found = False
    for r in range(first.shape[0]):
        total = first[r]
        for column in literal_unroll(columns[1:]):
            total = total + column[r]
        if not math.isfinite(total):
            mask[r] = True
            found = True
    return mask, found
