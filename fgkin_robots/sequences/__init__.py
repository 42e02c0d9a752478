"""Sequence learners for programming by demonstration, behind one interface.

Every learner is a :class:`SequenceLearner` (``fit(demos)``, ``generate(...)``,
``score(demos)``) and is registered here, so that the contract tests and
``fgkin-bench --suite sequences`` run every one of them on the same data.
"""

from .base import (
    LearnerSpec,
    SequenceLearner,
    UnsupportedConditioningError,
    get_learner,
    register_learner,
    registered_learners,
    trajectory_nrmse,
)
from .baselines import MeanTrajectory
from .demos import Demonstrations, as_demonstrations

__all__ = ["Demonstrations", "as_demonstrations", "SequenceLearner", "UnsupportedConditioningError",
           "LearnerSpec", "register_learner", "registered_learners", "get_learner", "trajectory_nrmse",
           "MeanTrajectory"]

# Registration: one line per learner module (each learner's module registers itself on import).
register_learner("mean", lambda **kw: MeanTrajectory(**{"shift_to_start": False, **kw}),
                 test_params={"n_grid": 50, "shift_to_start": False})
register_learner("mean-start", lambda **kw: MeanTrajectory(**{"shift_to_start": True, **kw}),
                 test_params={"n_grid": 50})
register_learner("drama", lambda **kw: __import__("fgkin_robots.drama.learner", fromlist=["DRAMA"]).DRAMA(**kw),
                 test_params={"dt": 2e-3}, datasets=("figure-eight",))
register_learner("mtrnn", lambda **kw: _mtrnn(**kw), datasets=("dimitri",),
                 test_params={"env_dims": None, "n_fast": 8, "n_slow": 4, "horizon": 2, "n_epochs": 30})


def _mtrnn(**kw):  # imported on first use: fgkin_robots.mtrnn imports this package
    from ..mtrnn.learner import mtrnn_benchmark

    return mtrnn_benchmark(**kw)
