"""Multiple-timescale recurrent neural network (MTRNN) of Tatsch et al., section 3, trained by hand-written BPTT.

- :mod:`.coding`: the softmax coding of real values over reference points (Eqs. 3-5);
- :mod:`.kernels`: numba forward pass and back-propagation through time;
- :mod:`.network`: the flat parameter layout and the node tables of the training and generation modes;
- :mod:`.shards`: training on several cores (whole sequences per thread; the learner's ``n_jobs``);
- :mod:`.learner`: the :class:`MTRNN` sequence learner.

The simulated Dimitri data set is :func:`fgkin_robots.dimitri.dimitri_gestures`.
"""

from .coding import CodingRangeError
from .learner import MTRNN, NonFiniteLossError

__all__ = ["MTRNN", "NonFiniteLossError", "CodingRangeError"]
