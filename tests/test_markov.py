import numpy as np
import pandas as pd
import pytest

import fgkin
from fgkin_robots import ArmFK, ArmIK, PlanarArm, nrmse
from fgkin_robots.markov import MarkovChainIK, encode_grid
from fgkin_robots.trajectory import follow_path, rectangle, tracking_error


@pytest.fixture(scope="module")
def babble():
    arm = PlanarArm()
    return arm, arm.babble(80000, seed=11), arm.babble(300, seed=12)


def test_grid_evidence_is_the_product_of_the_codes():
    codes = [fgkin.PopulationCode(n, 0, 1, k) for n, k in (("a", 5), ("b", 4), ("c", 6))]
    v = np.array([[0.3, 0.7, 0.1], [0.9, 0.2, 0.5]])
    idx, w, nnz = encode_grid(codes, v)
    for r in range(2):
        dense = np.einsum("i,j,k->ijk", *[c.encode([v[r, d]])[0] for d, c in enumerate(codes)]).ravel()
        got = np.zeros(dense.size)
        got[idx[r, :nnz[r]]] = w[r, :nnz[r]]
        np.testing.assert_allclose(got, dense, atol=1e-15)


def test_markov_chain_ik_converges_and_is_accurate(babble):
    arm, train, test = babble
    ik = ArmIK(n_states=25, structure="markov").fit(train)
    pred, info = ik.predict(test[list(arm.pose)], return_info=True)
    assert list(pred.columns) == list(arm.joints)
    err = nrmse(test[list(arm.joints)].to_numpy(), pred.to_numpy())
    assert np.all(err < 0.05), err
    n_iter, div = info["n_iter"], info["divergence"]
    assert n_iter.shape == (len(test),) and n_iter.min() >= 1
    assert np.all(div[n_iter < 30] < 1e-4)   # Algorithm 1 stopped on its threshold
    np.testing.assert_array_equal(info["converged"], div < 1e-4)
    assert np.median(n_iter) <= 10
    assert not hasattr(ik, "n_iter_") and not hasattr(ik.model_, "n_iter_")   # predict stores nothing


def test_algorithm_1_iterations_reduce_the_divergence(babble):
    """One pass (no re-entry) vs iterating to the threshold: the final KL between
    consecutive beliefs falls below the threshold only with the iterations."""
    arm, train, test = babble
    one = MarkovChainIK(25, max_iter=1).fit(train)
    d1 = one.predict(test[list(arm.pose)], return_info=True)[1]["divergence"]
    many = one.set_params(max_iter=60, tol=1e-7)      # the same fitted factors, more iterations
    d2 = many.predict(test[list(arm.pose)], return_info=True)[1]["divergence"]
    assert np.median(d2) < 1e-7 < 1e-2 < np.median(d1)


def test_rectangle_and_user_paths(babble):
    arm, train, _ = babble
    ik = ArmIK(n_states=25, structure="markov").fit(train)
    fk = ArmFK(n_states=30, width_factor=0.4, output_width_factor=1.0).fit(train)
    r = rectangle()
    assert r.shape == (160, 3) and np.all(r[:, 2] == 0)
    assert {(10.0, 10.0), (30.0, 10.0), (30.0, 30.0), (10.0, 30.0)} <= set(map(tuple, r[:, :2]))
    df = follow_path(ik, r, learned_fk=fk, arm=arm)
    err = tracking_error(df)
    assert err["analytic_rmse_cm"] < 1.5 and err["learned_rmse_cm"] < 3.0
    # a user path as a DataFrame with 2 columns
    user = pd.DataFrame({"x": np.linspace(12, 28, 20), "y": np.full(20, 20.0)})
    out = follow_path(ik, user, alpha=0.0)
    assert len(out) == 20 and tracking_error(out)["analytic_max_cm"] < 4.0
    with pytest.raises(fgkin.DataError, match=r"\(N, 2\) or \(N, 3\)"):
        follow_path(ik, np.zeros((3, 5)))


def test_pose_evidence_reduces_the_counts_as_a_plain_sum_over_grid_cells(babble):
    """The chain a query sees, from BP on the learned star factors, against the
    direct sum over the active pose-grid cells of the joint soft counts."""
    arm, train, test = babble
    K, p = 8, 1e-6
    m = MarkovChainIK(K, pose_states=12, pseudo_count=p).fit(train.iloc[:20000])
    q = test[list(arm.pose)].to_numpy()[:20]
    q = q[np.all([(q[:, d] >= c.low) & (q[:, d] <= c.high) for d, c in enumerate(m.pose_codes_)], axis=0)]
    prior, trans, _ = m._reduce(q)
    pose, (t1, t2, t3) = m.pose_codes_, m.joint_codes_
    c12, c23 = (c.reshape(12**3, K, K) for c in fgkin.count_tables([pose + [t1, t2], pose + [t2, t3]],
                                                                    train.iloc[:20000]))
    zi, zw, nnz = encode_grid(pose, q)
    for b in range(len(q)):
        r12 = np.einsum("c,cij->ij", zw[b, :nnz[b]], c12[zi[b, :nnz[b]]])
        r23 = np.einsum("c,cij->ij", zw[b, :nnz[b]], c23[zi[b, :nnz[b]]])
        np.testing.assert_allclose(prior[b], r12.sum(axis=1) + p, rtol=1e-9)
        np.testing.assert_allclose(trans[b, 0], (r12 + p) / (r12.sum(axis=1, keepdims=True) + K * p), rtol=1e-9)
        np.testing.assert_allclose(trans[b, 1], (r23 + p) / (r23.sum(axis=1, keepdims=True) + K * p), rtol=1e-9)
