"""The benchmark's "replay" protocol: every demonstration regenerated from its own context."""

import numpy as np

from fgkin_robots.sequences import base, register_learner
from fgkin_robots.sequences.base import trajectory_nrmse


def test_replay_protocol_scores_each_sequence_against_itself(tmp_path):
    from fgkin_robots.bench_sequences import run_sequences
    from fgkin_robots.dimitri import dimitri_gestures
    from fgkin_robots.mtrnn.learner import MTRNN

    params = dict(env_dims=("pan", "tilt"), n_fast=8, n_slow=4, horizon=2, n_epochs=20, random_state=0)
    register_learner("mtrnn-replay-test", lambda **kw: MTRNN(**{**params, **kw}), datasets=("dimitri",))
    try:
        df = run_sequences(False, tmp_path, learners=["mtrnn-replay-test", "mean"], datasets=["dimitri"],
                           progress=False)
    finally:
        base._REGISTRY.pop("mtrnn-replay-test")
    # the mean baseline has no context: it is not run on a replay data set
    assert set(df["learner"]) == {"mtrnn-replay-test"}
    assert sorted(df["fold"].astype(int)) == list(range(9))
    assert set(df["conditioning"]) == {"context"}
    # each row is the generation from learned state i against demonstration i
    demos = dimitri_gestures(0)
    m = MTRNN(**params).fit(demos)
    for i in (0, 4):
        gen = m.generate(demos.lengths[i], context=i)[list(demos.dims)].to_numpy()
        row = df[df["fold"].astype(int) == i].iloc[0]
        assert np.isclose(row["nrmse"], trajectory_nrmse(demos[i], gen), rtol=1e-9)
