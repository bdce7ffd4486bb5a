"""SV-MAP on a 3-node chain: the engine alone, no images.

Three 2-D nodes linked by Gaussian joint potentials (each part's "end" is the
next part's "base"), each with a Gaussian likelihood around a noisy
measurement of a moving target; SV-MAP tracks the chain frame by frame.

    python docs/examples/svmap_chain.py
"""

import numpy as np

from svmap.inference import SVMAP
from svmap.model import ConstantVelocity, GaussianJointPotential, MarkovNetwork, Node

rng = np.random.default_rng(0)
observation_std = 1.0


def likelihood(target_index: int):
    def log_likelihood(x: np.ndarray, z: np.ndarray) -> np.ndarray:
        return -0.5 * np.sum((x - z[target_index]) ** 2, axis=1) / observation_std**2

    return log_likelihood


# constant-velocity dynamics: the parts move on by their last estimated velocity
nodes = [Node(f"part{i}", 2, likelihood(i), ConstantVelocity([0.3, 0.3])) for i in range(3)]
network = MarkovNetwork(nodes)
for i in range(2):  # neighbours share a point: x_i + (1, 0) = x_{i+1}
    network.add_edge(
        i, i + 1, GaussianJointPotential(np.eye(2), [1.0, 0.0], np.eye(2), [0.0, 0.0], 0.3)
    )

engine = SVMAP(network, rng, t_max=[[1.0, 1.0]] * 3, n_samples=50)
engine.initialize([np.array([float(i), 0.0]) for i in range(3)])
errors = []
for frame in range(10):
    centre = np.array([0.2 * frame, 0.1 * frame])
    truth = np.array([centre + [i, 0.0] for i in range(3)])
    z = truth + rng.normal(0, 0.3, (3, 2))  # one noisy measurement per part
    result = engine.step(z)
    error = np.linalg.norm(np.array(result.estimates) - truth, axis=1).max()
    errors.append(error)
    print(f"frame {frame}: part 0 at {np.round(result.estimates[0], 2)}, worst error {error:.2f}")
print(f"done: mean worst-part error {np.mean(errors):.2f} (measurement noise 0.3 per axis)")
