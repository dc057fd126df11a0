"""A dependency-free (numpy only) forward pass of an exported uavjax actor.

    from uavjax.deploy.numpy_policy import load_policy
    policy = load_policy("RUN_DIR/export/policy.npz")
    action = policy(obs)                 # obs (..., 13) -> action (..., 2) in [-1, 1]
    velocity = action * policy.max_speed_m_s   # the velocity command (y, z) in m/s the env flies

The .npz holds the actor MLP as kernel_<i> (in, out) and bias_<i> (out,) arrays, i = 0..L-1
(relu after every layer but the last, tanh after the last), for a residual actor `prior`
(obs_dim, act_dim), a fixed linear policy added before the tanh, and `metadata`, a JSON string
(observation fields, action scale, the run's config, where the weights came from). This file
imports only numpy and the standard library, so it can be copied next to the .npz and used alone.
"""

from __future__ import annotations

import json

import numpy as np


def forward(kernels, biases, obs, prior=None):
    """The actor MLP: relu hidden layers, tanh output (plus obs @ prior before the tanh for a residual actor)."""
    x = obs = np.asarray(obs, np.float32)
    for index, (kernel, bias) in enumerate(zip(kernels, biases)):
        x = x @ kernel + bias
        if index == len(kernels) - 1:
            x = np.tanh(x if prior is None else x + obs @ prior)
        else:
            x = np.maximum(x, 0.0)
    return x


class NumpyPolicy:
    """An exported actor: call it on observations; metadata holds the rest of the export."""

    def __init__(self, kernels, biases, metadata: dict, prior=None):
        self.kernels = [np.asarray(k, np.float32) for k in kernels]
        self.biases = [np.asarray(b, np.float32) for b in biases]
        self.prior = None if prior is None else np.asarray(prior, np.float32)
        self.metadata = metadata
        self.max_speed_m_s = float(metadata["action"]["max_speed_m_s"])

    def __call__(self, obs):
        """Normalized action (..., 2) in [-1, 1] for observations (..., obs_dim)."""
        return forward(self.kernels, self.biases, obs, self.prior)


def load_policy(path) -> NumpyPolicy:
    """Reads a policy.npz written by `python -m uavjax.export`."""
    with np.load(path, allow_pickle=False) as archive:
        layers = sum(1 for name in archive.files if name.startswith("kernel_"))
        kernels = [archive[f"kernel_{i}"] for i in range(layers)]
        biases = [archive[f"bias_{i}"] for i in range(layers)]
        prior = archive["prior"] if "prior" in archive.files else None
        metadata = json.loads(str(archive["metadata"]))
    return NumpyPolicy(kernels, biases, metadata, prior)
