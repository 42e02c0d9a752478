"""fgkin_robots: kinematic models of robots learned with fgkin factor graphs."""

from .kinematics import DHChain, Omnibot, PlanarArm, UnreachableError, dimitri_right_arm
from .markov import MarkovChainIK
from .metrics import nrmse
from .models import ArmFK, ArmIK, KNNRegressor, OmnibotFK, OmnibotIK, OutOfRangeWarning, StarModel
from .preprocess import average_holds

__all__ = ["Omnibot", "PlanarArm", "DHChain", "dimitri_right_arm", "UnreachableError", "OmnibotIK",
           "OmnibotFK", "ArmIK", "ArmFK", "StarModel", "KNNRegressor", "nrmse",
           "average_holds", "MarkovChainIK", "OutOfRangeWarning"]
