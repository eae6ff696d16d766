"""One way to compile the simulator's inner loops: Numba's ``njit`` with the project's options.

A period's chain is a few dozen element-wise passes over (joints, sub-steps) arrays; as numpy
calls each pays its dispatch, which on arrays of a few thousand values costs more than the
arithmetic. The stages that dominate the step compile their loop once (cached on disk beside
the source, so a new process loads it instead of compiling it again). The options keep IEEE
semantics (no fastmath) and numpy's float errors (a division by zero gives inf, not an
exception), so a compiled stage computes what its numpy description says.
"""

from __future__ import annotations

from numba import njit

#: Decorator for a compiled kernel: cached, GIL released, numpy's error model.
compiled = njit(cache=True, nogil=True, error_model="numpy")


@compiled
def clip(x: float, low: float, high: float) -> float:
    """``x`` clipped to [``low``, ``high``] inside a compiled loop (NaN stays NaN, as in
    ``np.clip``)."""
    x = high if x > high else x
    return low if x < low else x
