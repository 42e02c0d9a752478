"""Loaders of the built-in data sets (registered in ``fgkin_robots.sequences``)."""

from __future__ import annotations

from .datasets import SequenceCase
from .lasa import lasa_cases
from .pick_place import PICK_PLACE_VIA, noisy_rectangle_demos, pick_place_demos

__all__ = ["lasa_cases", "rectangle_cases", "pick_place_cases", "pick_place_joint_cases"]


def rectangle_cases(quick: bool = False, seed: int = 0) -> list[SequenceCase]:
    """The rectangle ([10, 30] cm, 0.5 cm steps) from 5 demonstrations with sigma = 0.5 cm noise (seeded)."""
    demos, truth = noisy_rectangle_demos(5, 0.5, seed=seed)
    return [SequenceCase("5 demos, sigma 0.5 cm", demos, truth=truth, units="cm")]


def pick_place_cases(quick: bool = False, seed: int = 0) -> list[SequenceCase]:
    """Pick and place in task space (x, y cm; alpha rad), 7 demonstrations (seeded); ``units`` per dimension."""
    demos, info = pick_place_demos(7, seed=seed, space="task")
    return [SequenceCase("task space", demos, units="cm, cm, rad", info={"via": PICK_PLACE_VIA, **info})]


def pick_place_joint_cases(quick: bool = False, seed: int = 0) -> list[SequenceCase]:
    """Pick and place in joint space (theta1..3 rad), 7 demonstrations (seeded)."""
    demos, info = pick_place_demos(7, seed=seed, space="joint")
    return [SequenceCase("joint space", demos, units="rad", info=info)]
