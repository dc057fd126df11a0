"""A dependency-free (numpy only) forward pass of an exported uavjax actor.

    from uavjax.deploy.numpy_policy import load_policy
    policy = load_policy("RUN_DIR/export/policy.npz")
    action = policy(obs)                 # obs (..., 13) -> action (..., 2) in [-1, 1]
    velocity = action * policy.max_speed_m_s   # the velocity command (y, z) in m/s the env flies

The .npz holds the actor MLP as kernel_<i> (in, out) and bias_<i> (out,) arrays, i = 0..L-1
(relu after every layer but the last, the output squash after the last: tanh, or soft_clip, see
`squash`), for a residual actor `prior` (obs_dim, act_dim), a fixed linear policy added before the
squash, and `metadata`, a JSON string (observation fields, action scale and squash, the run's
config, where the weights came from). This file
imports only numpy and the standard library, so it can be copied next to the .npz and used alone.
"""

from __future__ import annotations

import json

import numpy as np


SQUASHES = ("tanh", "soft_clip")
SOFT_CLIP_KNEE = 0.9  # soft_clip is the identity on [-knee, knee]


def squash(x, kind: str = "tanh", xp=np):
    """The actor's output nonlinearity into (-1, 1): tanh(x), or soft_clip: the identity on [-0.9, 0.9],
    then 0.9 + 0.1 tanh((|x| - 0.9) / 0.1) with x's sign (slope 1 at the knee, so a linear prior is exact
    there). xp: the array module (numpy here; jax.numpy in the trainer)."""
    if kind == "tanh":
        return xp.tanh(x)
    if kind != "soft_clip":
        raise ValueError(f"unknown actor squash {kind!r}; one of {SQUASHES}")
    inner = xp.clip(x, -SOFT_CLIP_KNEE, SOFT_CLIP_KNEE)
    return inner + (1.0 - SOFT_CLIP_KNEE) * xp.tanh((x - inner) / (1.0 - SOFT_CLIP_KNEE))


def forward(kernels, biases, obs, prior=None, squash_kind: str = "tanh"):
    """The actor MLP: relu hidden layers, squashed output (plus obs @ prior before the squash for a residual actor)."""
    x = obs = np.asarray(obs, np.float32)
    for index, (kernel, bias) in enumerate(zip(kernels, biases)):
        x = x @ kernel + bias
        if index == len(kernels) - 1:
            x = squash(x if prior is None else x + obs @ prior, squash_kind).astype(np.float32)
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
        self.squash = metadata["action"].get("squash", "tanh")  # exports before the option: tanh

    def __call__(self, obs):
        """Normalized action (..., 2) in [-1, 1] for observations (..., obs_dim)."""
        return forward(self.kernels, self.biases, obs, self.prior, self.squash)


def load_policy(path) -> NumpyPolicy:
    """Reads a policy.npz written by `python -m uavjax.export`."""
    with np.load(path, allow_pickle=False) as archive:
        layers = sum(1 for name in archive.files if name.startswith("kernel_"))
        kernels = [archive[f"kernel_{i}"] for i in range(layers)]
        biases = [archive[f"bias_{i}"] for i in range(layers)]
        prior = archive["prior"] if "prior" in archive.files else None
        metadata = json.loads(str(archive["metadata"]))
    return NumpyPolicy(kernels, biases, metadata, prior)
