"""A frame's prediction handed to ``step(observation, dynamics=...)``: the same
result as rewriting the nodes' dynamics, without touching the network, and
checked."""

import numpy as np
import pytest
from numpy.testing import assert_array_equal

from svmap.inference import MFMC, SVMAP, MiCT
from svmap.model import ConstantVelocity, GaussianJointPotential, MarkovNetwork, Node, RandomWalk


def _network():
    def bowl(i):
        return lambda x, z: -0.5 * np.sum((x - z[i]) ** 2, axis=1)

    nodes = [Node(f"n{i}", 2, bowl(i), RandomWalk([0.5, 0.5])) for i in range(3)]
    net = MarkovNetwork(nodes)
    for i in range(2):
        net.add_edge(
            i, i + 1, GaussianJointPotential(np.eye(2), np.zeros(2), np.eye(2), np.zeros(2), 1.0)
        )
    return net


def _engine(kind, net, seed=3):
    rng = np.random.default_rng(seed)
    if kind == "svmap":
        return SVMAP(net, rng, t_max=[[0.5, 0.5]] * 3, n_samples=20, steps=3)
    return (MFMC if kind == "mfmc" else MiCT)(net, rng, n_samples=20)


@pytest.mark.parametrize("kind", ["svmap", "mfmc", "mict"])
def test_frame_dynamics_equal_rewriting_the_nodes_and_leave_them_alone(kind):
    frames = [[np.full(2, v), np.full(2, v + 1), np.full(2, v + 2)] for v in (0.5, 1.0, 1.5)]
    per_frame = [
        [ConstantVelocity(sigma=[0.3 + 0.1 * i, 0.4], damping=0.5) for i in range(3)]
        for _ in frames
    ]
    handed_net, rewritten_net = _network(), _network()
    own = [node.dynamics for node in handed_net.nodes]
    handed, rewritten = _engine(kind, handed_net), _engine(kind, rewritten_net)
    for eng in (handed, rewritten):
        eng.initialize([np.zeros(2)] * 3)
    for z, dyn in zip(frames, per_frame, strict=True):
        a = handed.step(z, dynamics=dyn)
        for node, d in zip(rewritten_net.nodes, dyn, strict=True):
            node.dynamics = d  # the old way
        b = rewritten.step(z)
        for x, y in zip(a.estimates, b.estimates, strict=True):
            assert_array_equal(x, y)
        assert_array_equal(a.log_likelihoods, b.log_likelihoods)
    assert all(node.dynamics is d for node, d in zip(handed_net.nodes, own, strict=True))
    # without the argument the nodes' own dynamics are used again
    handed.step(frames[0])
    pairs = zip(handed._frame_dynamics, handed_net.nodes, strict=True)
    assert all(d is node.dynamics for d, node in pairs)


def test_frame_dynamics_are_checked():
    eng = _engine("svmap", _network())
    eng.initialize([np.zeros(2)] * 3)
    z = [np.zeros(2)] * 3
    with pytest.raises(ValueError, match="3 dynamics"):
        eng.step(z, dynamics=[RandomWalk([1.0, 1.0])] * 2)
    with pytest.raises(ValueError, match="wrong dimension"):
        eng.step(z, dynamics=[RandomWalk([1.0, 1.0, 1.0])] * 3)
    with pytest.raises(TypeError, match="predict"):
        eng.step(z, dynamics=[object()] * 3)
    with pytest.raises(RuntimeError, match="initialize"):
        _engine("mict", _network()).step(z, dynamics=[RandomWalk([1.0, 1.0])] * 3)
