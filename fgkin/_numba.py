"""One place for numba flags shared by every kernel, and the helpers they share."""

import numpy as np
from numba import njit

# fastmath without the no-NaN / no-inf assumptions: impossible states are 0 in
# probability space and -inf in log space, and must stay correct.
FASTMATH = {"contract", "arcp", "nsz", "reassoc"}
JIT = dict(cache=True, fastmath=FASTMATH, nogil=True)
PJIT = dict(JIT, parallel=True)

#: Below this much work (array entries a kernel visits) a kernel with a ``prange`` loop has a serial twin
#: that the caller uses instead: starting numba's thread pool costs more than a small problem, and on a
#: loaded machine a parallel region waits for every thread to be scheduled (measured on one LASA fit:
#: about 10x slower wall clock with 2 threads than with 1).
PARALLEL_MIN_WORK = 1 << 18


def use_parallel(work: float) -> bool:
    """Whether a kernel call of this much work should take the parallel kernel (more than one numba
    thread and at least :data:`PARALLEL_MIN_WORK`)."""
    import numba

    return work >= PARALLEL_MIN_WORK and numba.get_num_threads() > 1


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


@njit(inline="always", cache=True)
def accumulate_log(prod, log_sum, x):
    """Add log(x) (x > 0) to the running total ``log(prod) + log_sum``, taking a
    logarithm only when ``prod`` leaves [1e-150, 1e150]: a log per message
    costs more than a small message. Returns the new (prod, log_sum)."""
    if x > 1e-100 and x < 1e100:
        prod *= x
        if prod > 1e150 or prod < 1e-150:
            log_sum += np.log(prod)
            prod = 1.0
    else:
        log_sum += np.log(x)
    return prod, log_sum
