"""DRAMA (Billard & Schaal 2001): learning arm trajectories from demonstration with a recurrent
associative memory of time-delayed connections, reproduced on a simulated arm with muscles.

Modules: :mod:`.segmentation` (Eqs. 1-5), :mod:`.network` (DRAMA connections, Hebbian rules of
Eqs. 13-14, cerebellum, decision module), :mod:`.motor` (M1, spinal cord Eq. 6, muscles Eq. 7, the
simulated arm), :mod:`.data` (figure-eight recordings), :mod:`.learner` (the ``DRAMA`` sequence learner).
"""

from .data import figure_eight, figure_eight_boundaries, figure_eight_demos
from .segmentation import Segmentation, segment

__all__ = ["figure_eight", "figure_eight_demos", "figure_eight_boundaries", "segment", "Segmentation"]
