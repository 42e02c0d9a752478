"""The fgkin_robots estimators as scikit-learn estimators: clone, grid search, cross-validation,
and scikit-learn's own estimator checks."""

import numpy as np
import pytest
from sklearn.base import clone
from sklearn.exceptions import NotFittedError as SkNotFitted
from sklearn.model_selection import GridSearchCV, KFold, cross_val_score
from sklearn.utils.estimator_checks import parametrize_with_checks

import fgkin
from fgkin_robots import (
    ArmFK,
    ArmIK,
    KNNRegressor,
    MarkovChainIK,
    Omnibot,
    OmnibotFK,
    OmnibotIK,
    PlanarArm,
    StarModel,
)

ARM, BOT = PlanarArm(), Omnibot()

# StarModel on scikit-learn's generic data: its check data have 10 features, and a star factor over
# d inputs has K^(d+1) cells, so only K = 3 fits (177,147 cells); with three neurons per input the
# model cannot reach the R^2 the regression check asks for on 200 samples (it does on kinematics).
STAR_FAILS = {"check_regressors_train": "K^(d+1)-cell tables limit 10-feature data to K = 3 neurons per "
                                        "input, too coarse for the check's R^2 bar on 200 samples"}


@parametrize_with_checks([StarModel(n_states=3), KNNRegressor()],
                         expected_failed_checks=lambda est: STAR_FAILS if isinstance(est, StarModel) else {})
def test_sklearn_estimator_checks(estimator, check):
    check(estimator)


def _robot_cases():
    arm = ARM.babble(6000, seed=51)
    bot = BOT.babble(6000, seed=52)
    return [
        (ArmIK(8, "full"), arm, ARM.pose, ARM.joints),
        (ArmIK(8, "decoupled", refine=1), arm, ARM.pose, ARM.joints),
        (ArmIK(8, "markov", pose_states=10), arm, ARM.pose, ARM.joints),
        (MarkovChainIK(8, pose_states=10), arm, ARM.pose, ARM.joints),
        (ArmFK(8), arm, ARM.joints, ARM.pose),
        (OmnibotIK(8, refine=1), bot, BOT.body, BOT.wheels),
        (OmnibotFK(8), bot, BOT.wheels, BOT.body),
    ]


@pytest.mark.parametrize("case", range(7))
def test_robot_estimators_keep_the_contract(case):
    """The checks of scikit-learn's suite that apply to models with fixed, named
    robot columns (the generic suite feeds random data of other widths)."""
    est, df, ins, outs = _robot_cases()[case]
    name = type(est).__name__
    params = est.get_params()
    assert all(f"{k}=" in repr(clone(est).set_params(**params)) or params[k] == type(est)().get_params()[k]
               for k in params)   # repr shows every parameter that differs from its default
    assert name in repr(est) and "**" not in repr(est)
    with pytest.raises(SkNotFitted):
        est.predict(df[list(ins)].to_numpy()[:3])
    with pytest.raises(fgkin.NotFittedError):
        est.predict(df[list(ins)].to_numpy()[:3])
    X, y = df[list(ins)].to_numpy(), df[list(outs)].to_numpy()
    assert est.fit(X[:5000], y[:5000]) is est
    fitted = {k: v for k, v in vars(est).items()}
    q = X[5000:5200]
    p1, s1 = est.predict(q, return_std=True)
    assert est.score_samples(q).shape == (200,)
    assert vars(est).keys() == fitted.keys() and all(vars(est)[k] is fitted[k] for k in fitted)   # nothing stored
    assert p1.shape == (200, 3) and s1.shape == (200, 3) and np.all(s1[np.isfinite(s1)] >= 0)
    # a babbling DataFrame gives the same model as (X, y); a clone is unfitted with the same parameters
    p2 = clone(est).fit(df.iloc[:5000]).predict(df[list(ins)].iloc[5000:5200])
    np.testing.assert_allclose(p2.to_numpy(), p1, rtol=1e-10, equal_nan=True)
    assert not hasattr(clone(est), "n_features_in_") and clone(est).get_params() == params
    with pytest.raises(ValueError, match="features"):
        est.predict(q[:, :2])


def test_grid_search_over_n_states_and_widths_on_the_arm():
    df = ARM.babble(6000, seed=53)
    X, y = df[list(ARM.pose)].to_numpy(), df[list(ARM.joints)].to_numpy()
    grid = {"n_states": [10, 20], "pose_width_factor": [0.4, 1.0]}
    cv = KFold(3, shuffle=True, random_state=0)
    gs = GridSearchCV(ArmIK(structure="decoupled"), grid, cv=cv, scoring="neg_mean_squared_error").fit(X, y)
    scores = gs.cv_results_["mean_test_score"]
    assert len(scores) == 4 and np.all(np.isfinite(scores))
    # the search picks the candidate with the best score, and refits it on everything
    assert gs.best_params_ == gs.cv_results_["params"][int(np.argmax(scores))]
    assert gs.best_estimator_.n_states == gs.best_params_["n_states"] and gs.best_estimator_.model_ is not None
    # the same score for one candidate by hand (the folds are deterministic)
    by_hand = []
    for tr, te in cv.split(X):
        m = ArmIK(structure="decoupled", **gs.best_params_).fit(X[tr], y[tr])
        by_hand.append(-np.mean((m.predict(X[te]) - y[te]) ** 2))
    assert np.mean(by_hand) == pytest.approx(gs.best_score_, rel=1e-9)


def test_cross_val_score_on_the_omnibot():
    df = BOT.babble(6000, seed=54)
    X, y = df[list(BOT.body)].to_numpy(), df[list(BOT.wheels)].to_numpy()
    r2 = cross_val_score(OmnibotIK(15), X, y, cv=KFold(3, shuffle=True, random_state=1))
    assert r2.shape == (3,) and np.all(r2 > 0.98), r2
