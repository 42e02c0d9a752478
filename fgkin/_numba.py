"""One place for numba flags shared by every kernel, and the helpers they share."""

from numba import njit

# fastmath without the no-NaN / no-inf assumptions: impossible states are 0 in
# probability space and -inf in log space, and must stay correct.
FASTMATH = {"contract", "arcp", "nsz", "reassoc"}
JIT = dict(cache=True, fastmath=FASTMATH, nogil=True)
PJIT = dict(JIT, parallel=True)


@njit(inline="always", cache=True)
def advance(pos, limits, n):
    """Advance the mixed-radix counter pos[:n] (last digit fastest, digit j below
    limits[j]); False once every combination has been visited."""
    j = n - 1
    while j >= 0:
        pos[j] += 1
        if pos[j] < limits[j]:
            return True
        pos[j] = 0
        j -= 1
    return False
