"""Sequence learners for programming by demonstration, behind one interface.

Every learner is a :class:`SequenceLearner` (``fit(demos)``, ``generate(...)``,
``score(demos)``) and is registered here, so that the contract tests and
``fgkin-bench --suite sequences`` run every one of them on the same data.
"""

from ._builtin_data import lasa_cases, pick_place_cases, pick_place_joint_cases, rectangle_cases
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
from .datasets import (
    DatasetSpec,
    DatasetUnavailableError,
    SequenceCase,
    get_dataset,
    load_dataset,
    register_dataset,
    registered_datasets,
)
from .demos import Demonstrations, as_demonstrations
from .fg import FG_SMOOTH, FGTrajectory
from .fg_velocity import FGVelocityTrajectory

__all__ = ["Demonstrations", "as_demonstrations", "SequenceLearner", "UnsupportedConditioningError",
           "LearnerSpec", "register_learner", "registered_learners", "get_learner", "trajectory_nrmse",
           "MeanTrajectory", "FGTrajectory", "FGVelocityTrajectory", "SequenceCase", "DatasetSpec",
           "DatasetUnavailableError",
           "register_dataset", "registered_datasets", "get_dataset", "load_dataset"]

# Registration: one line per learner module (each learner's module registers itself on import).
register_learner("mean", lambda **kw: MeanTrajectory(**{"shift_to_start": False, **kw}),
                 test_params={"n_grid": 50, "shift_to_start": False})
register_learner("mean-start", lambda **kw: MeanTrajectory(**{"shift_to_start": True, **kw}),
                 test_params={"n_grid": 50})
register_learner("mean-start-fade", lambda **kw: MeanTrajectory(**{"shift_to_start": True, "fade": True, **kw}),
                 test_params={"n_grid": 50, "fade": True})
register_learner("fg", lambda **kw: FGTrajectory(**kw), test_params={"n_states": 15, "n_knots": 10, "n_phase": 8})
register_learner("fg-smooth", lambda **kw: FGTrajectory(**{**FG_SMOOTH, **kw}),
                 test_params={**FG_SMOOTH, "n_states": 15, "n_knots": 20, "n_phase": 10})
register_learner("fg-velocity", lambda **kw: FGVelocityTrajectory(**kw), datasets=("rectangle", "dimitri"),
                 test_params={"n_states": 12, "n_velocity": 5})
# DRAMA learns one movement from demonstrations of it (its context is a perturbation): on "dimitri" it is
# fitted per sequence on that sequence's repetitions, like every learner that stores one movement. The
# MTRNN stores every demonstration under its own initial state; on "figure-eight" it replays the first
# repetition (no neck angles there).
register_learner("drama", lambda **kw: __import__("fgkin_robots.drama.learner", fromlist=["DRAMA"]).DRAMA(**kw),
                 test_params={"dt": 2e-3}, datasets=("figure-eight", "dimitri"))
register_learner("mtrnn", lambda **kw: _mtrnn(**kw), datasets=("dimitri", "figure-eight"),
                 test_params={"env_dims": None, "n_fast": 8, "n_slow": 4, "horizon": 2, "n_epochs": 30})


def _mtrnn(**kw):  # imported on first use: fgkin_robots.mtrnn imports this package
    from ..mtrnn.learner import mtrnn_benchmark

    return mtrnn_benchmark(**kw)

# Data sets of the sequence benchmark: one line each.
register_dataset("lasa", lasa_cases, protocol="leave-one-out", conditionings=("none", "start"), plot="xy",
                 description="LASA handwriting, 26 single-pattern shapes x 7 demos x 1000 steps (mm)")
register_dataset("rectangle", rectangle_cases, protocol="truth", plot="xy",
                 description="rectangle [10, 30] cm from 5 demos with N(0, 0.5^2) cm noise, scored against the truth")
register_dataset("pick-place", pick_place_cases, protocol="envelope", conditionings=("none", "start"),
                 description="pick and place, task space (x, y cm, alpha rad), 7 demos")
register_dataset("pick-place-joints", pick_place_joint_cases, protocol="envelope", conditionings=("none", "start"),
                 description="pick and place, joint space (theta1..3 rad), 7 demos")


def _figure_eight_cases(quick=False):
    from ..drama.data import figure_eight_cases

    return figure_eight_cases(quick)


#: Demonstrations of each Dimitri gesture the learners that store one movement are fitted on (seeds seed, seed + 1,
#: ...: the first is the one the MTRNN learns and every learner is scored against)
DIMITRI_REPETITIONS = 5


def _dimitri_cases(quick=False, seed=0):
    """The nine gestures of ``seed`` (what the MTRNN learns and every learner is scored against, on the arm joints)
    and, per gesture, its repetitions from seeds ``seed .. seed + 4`` (with ``quick``: the first gesture only)."""
    from ..dimitri import ARM_JOINTS, dimitri_gesture_labels, dimitri_gestures, dimitri_repetitions
    from .datasets import SequenceCase

    seeds = list(range(seed, seed + DIMITRI_REPETITIONS))
    reps = {i: dimitri_repetitions(i, seeds) for i in ((0,) if quick else range(9))}
    return [SequenceCase("gestures", dimitri_gestures(seed), units="rad", score_dims=ARM_JOINTS,
                         info={"labels": dimitri_gesture_labels(), "repetitions": reps, "repetition_seeds": seeds})]


register_dataset("figure-eight", _figure_eight_cases, protocol="envelope",
                 description="figure eight, shoulder and elbow (SFE, SAA, EB rad), 6 repetitions at 100 Hz, "
                             "amplitude and speed +-15%")
register_dataset("dimitri", _dimitri_cases, protocol="replay",
                 conditionings=("none", "start"),
                 description="Dimitri's combined gestures A/B/C x 3 cube positions: 8 arm joints + neck pan/tilt "
                             "(rad), 10 Hz; each regenerated (arm joints scored): the MTRNN from its learned initial "
                             "state, the others fitted per gesture on 5 repetitions")
