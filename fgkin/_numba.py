"""One place for numba flags shared by every kernel."""

# fastmath without the no-NaN / no-inf assumptions: impossible states are 0 in
# probability space and -inf in log space, and must stay correct.
FASTMATH = {"contract", "arcp", "nsz", "reassoc"}
JIT = dict(cache=True, fastmath=FASTMATH, nogil=True)
PJIT = dict(JIT, parallel=True)
