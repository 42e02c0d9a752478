"""Slow, obviously correct twins of the engine: brute-force enumeration."""

import itertools

import numpy as np


def joint(graph, evidence=None):
    """Full joint table (unnormalised) over the graph's variables in order, with
    hard evidence (name -> state) or soft evidence (name -> likelihood vector)."""
    names = list(graph.variables)
    cards = [graph.variables[n].cardinality for n in names]
    p = np.ones(cards)
    for f in graph.factors:
        axes = [names.index(v) for v in f.variables]
        shape = [1] * len(names)
        for a, k in zip(axes, f.values.shape):
            shape[a] = k
        order = np.argsort(axes)
        p = p * np.transpose(f.values, order).reshape(shape)
    for n, val in (evidence or {}).items():
        a = names.index(n)
        lik = np.zeros(cards[a])
        if np.ndim(val) == 0:
            lik[int(val)] = 1.0
        else:
            lik = np.asarray(val, float)
        shape = [1] * len(names)
        shape[a] = cards[a]
        p = p * lik.reshape(shape)
    return names, p


def marginals(graph, evidence=None):
    names, p = joint(graph, evidence)
    z = p.sum()
    out = {}
    for i, n in enumerate(names):
        axes = tuple(j for j in range(len(names)) if j != i)
        out[n] = p.sum(axis=axes) / z
    return out, np.log(z)


def map_state(graph, evidence=None):
    names, p = joint(graph, evidence)
    idx = np.unravel_index(np.argmax(p), p.shape)
    return {n: int(i) for n, i in zip(names, idx)}, np.log(p.max()), p


def log_score(graph, state):
    s = 0.0
    for f in graph.factors:
        v = f.values[tuple(int(state[n]) for n in f.variables)]
        s += np.log(v) if v > 0 else -np.inf
    return s


def all_states(graph):
    names = list(graph.variables)
    for combo in itertools.product(*[range(graph.variables[n].cardinality) for n in names]):
        yield dict(zip(names, combo))
