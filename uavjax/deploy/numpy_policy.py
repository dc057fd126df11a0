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
import zipfile
import zlib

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


class PolicyFileError(ValueError):
    """A policy.npz that cannot be flown; the message names the file and what is wrong."""


def _read_arrays(path) -> dict:
    """Every array of the archive, read (so a flipped bit fails its CRC here), or PolicyFileError."""
    try:
        archive = np.load(path, allow_pickle=False)
        if not isinstance(archive, np.lib.npyio.NpzFile):
            raise PolicyFileError(f"{path}: a single array, not a policy archive (.npz)")
        with archive:
            return {name: archive[name] for name in archive.files}
    except PolicyFileError:
        raise
    except FileNotFoundError:
        raise PolicyFileError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise PolicyFileError(f"{path}: a folder, not a policy file") from None
    except (zipfile.BadZipFile, zlib.error, EOFError, OSError, ValueError, KeyError) as error:  # truncated, flipped, not a zip
        reason = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        message = f"{path}: not a readable policy archive (corrupt, or not an .npz: {reason[:160]})"
        raise PolicyFileError(message) from None


def _read_metadata(path, arrays: dict) -> dict:
    """The archive's metadata JSON object, checked for the action fields the forward pass needs."""
    if "metadata" not in arrays:
        raise PolicyFileError(f"{path}: no 'metadata' entry (not written by uavjax.export?)")
    try:
        metadata = json.loads(str(arrays["metadata"]))
    except json.JSONDecodeError as error:
        raise PolicyFileError(f"{path}: 'metadata' is not JSON ({error})") from None
    action = metadata.get("action") if isinstance(metadata, dict) else None
    speed = action.get("max_speed_m_s") if isinstance(action, dict) else None
    if isinstance(speed, bool) or not isinstance(speed, (int, float)) or not np.isfinite(speed) or speed <= 0:
        raise PolicyFileError(f"{path}: metadata has no positive finite action.max_speed_m_s (got {speed!r})")
    if action.get("squash", "tanh") not in SQUASHES:
        raise PolicyFileError(f"{path}: metadata action.squash {action.get('squash')!r} is not one of {SQUASHES}")
    return metadata


def _check_layers(path, kernels, biases, prior, metadata: dict) -> None:
    """Each layer's shapes chain from the observation to the action; every weight finite."""
    if not kernels:
        raise PolicyFileError(f"{path}: no kernel_0 (no actor layers)")
    obs_size = metadata.get("observation", {}).get("size") if isinstance(metadata.get("observation"), dict) else None
    width = obs_size if isinstance(obs_size, int) else kernels[0].shape[0] if kernels[0].ndim == 2 else None
    for index, (kernel, bias) in enumerate(zip(kernels, biases)):
        if kernel.ndim != 2 or kernel.shape[0] != width or bias.shape != kernel.shape[1:]:
            raise PolicyFileError(f"{path}: kernel_{index} {kernel.shape} / bias_{index} {bias.shape} do not follow a "
                                  f"layer of input width {width} (shapes (in, out) and (out,))")
        width = kernel.shape[1]
    action_size = metadata["action"].get("size", width)
    if width != action_size:
        raise PolicyFileError(f"{path}: the last layer gives {width} outputs, the action has {action_size}")
    if prior is not None and prior.shape != (kernels[0].shape[0], width):
        raise PolicyFileError(f"{path}: prior has shape {prior.shape}, expected {(kernels[0].shape[0], width)}")
    named = [(f"kernel_{i}", k) for i, k in enumerate(kernels)] + [(f"bias_{i}", b) for i, b in enumerate(biases)]
    for name, array in named + ([("prior", prior)] if prior is not None else []):
        if not np.issubdtype(array.dtype, np.floating) or not np.all(np.isfinite(array)):
            raise PolicyFileError(f"{path}: {name} holds non-finite or non-float weights (dtype {array.dtype})")


def load_policy(path) -> NumpyPolicy:
    """Reads a policy.npz written by `python -m uavjax.export`, checked (PolicyFileError names the file and fault)."""
    arrays = _read_arrays(path)
    metadata = _read_metadata(path, arrays)
    layers = sum(1 for name in arrays if name.startswith("kernel_"))
    missing = [name for i in range(layers) for name in (f"kernel_{i}", f"bias_{i}") if name not in arrays]
    if missing:
        raise PolicyFileError(f"{path}: missing {', '.join(missing)} (the layers must be numbered 0..{layers - 1})")
    kernels = [arrays[f"kernel_{i}"] for i in range(layers)]
    biases = [arrays[f"bias_{i}"] for i in range(layers)]
    prior = arrays.get("prior")
    _check_layers(path, kernels, biases, prior, metadata)
    return NumpyPolicy(kernels, biases, metadata, prior)
