"""Named presets: nested override dicts applied on top of the defaults in uavjax.config."""

from __future__ import annotations

from uavjax.config import Config, ConfigError, load_file, override

DEFAULT_PRESET = "cpu"

PRESETS: dict[str, dict] = {
    # The embedded default: trains on a 2-core laptop CPU in minutes. Fixed and moving targets in one stage, the
    # actor a residual on the PD+FF tracker tuned on this plant, a reward equal to the test metric plus a log term
    # steep near zero error, a LayerNorm critic, and the actor's gradient from 32-step windows flown through the
    # simulator with TD3's critics valuing each window's end (learner.actor_gradient=both; docs/method.md).
    "cpu": {
        "td3": {"hidden_sizes": [64, 64], "batch_size": 256, "buffer_size": 200_000, "gamma": 0.97, "tau": 0.01,
                "prior_weight": 1.0, "critic_layer_norm": True, "actor_ema_rate": 0.005, "actor_squash": "soft_clip"},
        "learner": {"actor_gradient": "both", "window_steps": 32, "window_updates": 4},
        # the two-phase refinement after TD3 (training/refine.py), off; refine.iterations=100 turns it on. The CPU
        # runs as two XLA devices (train.host_devices), the envs and the window's episodes split over both
        "refine": {"iterations": 0, "snapshot_every": 20, "episodes": 32, "learning_rate": 3e-3,
                   "episode_seconds": 5.0, "start": "better", "devices": 0},
        "train": {"num_envs": 32, "total_env_steps": 100_000, "vector_steps_per_epoch": 25, "updates_per_step": 4.0,
                  "warmup_env_steps": 2_000, "pd_mix_schedule": "off", "actor_prior": "pd_ff",
                  "checkpoint_buffer": True, "host_devices": 2, "devices": 0},
        "reward": {"kind": "linear", "error_scale": 0.05, "termination_penalty": 100.0, "precision_weight": 1.0},
        "curriculum": {"training_type": "FM", "schedule": "one-stage"},
        "pd": {"tune_kp": [4.0, 8.0, 12.0, 16.0, 24.0], "tune_kd": [0.4, 0.8, 1.2, 2.0], "tune_kff": [0.8, 1.0, 1.2]},
        "eval": {"selection_last_per_stage": 4},
    },
    # The method's default CPU run as it was shipped before the residual prior (exp+ach reward,
    # PD-mixed exploration, fixed targets only): kept for comparison.
    "cpu-method": {
        "td3": {"hidden_sizes": [64, 64], "batch_size": 256, "buffer_size": 200_000},
        "train": {"num_envs": 32, "total_env_steps": 300_000, "vector_steps_per_epoch": 25, "updates_per_step": 4.0,
                  "warmup_env_steps": 5_000, "pd_mix_steps": 150_000, "checkpoint_buffer": True},
        "curriculum": {"training_type": "F"},
    },
    # A few thousand steps: for smoke tests and trying the CLI.
    "tiny": {
        "td3": {"hidden_sizes": [16, 16], "batch_size": 32, "buffer_size": 4_096},
        "train": {"num_envs": 4, "total_env_steps": 800, "vector_steps_per_epoch": 10, "warmup_env_steps": 80,
                  "pd_mix_steps": 400, "snapshot_every_epochs": 2, "checkpoint_every_epochs": 5,
                  "checkpoint_buffer": True},
        "pd": {"tune_kp": [2.0, 6.0], "tune_kd": [0.1], "tune_episodes": 2},
        "env": {"episode_seconds": 2.0},
        "eval": {"episodes": 4},
    },
    # The method's experiment: fixed then moving targets, exponential + achievement reward,
    # PD-boosted exploration, the paper's network size and buffer.
    "method": {
        "td3": {"hidden_sizes": [256, 256], "batch_size": 256, "buffer_size": 1_000_000},
        "train": {"num_envs": 64, "total_env_steps": 2_000_000, "vector_steps_per_epoch": 25, "updates_per_step": 1.0},
        "curriculum": {"training_type": "FM", "schedule": "multistage"},
        "reward": {"kind": "exponential+achievement"},
    },
    # One GPU: the cpu preset's learning setup with 1024 envs, 16 critic updates per vector step on batches of
    # 1024, 3M env steps; the tanh squash (soft_clip was measured on CPU only).
    "gpu": {
        "td3": {"hidden_sizes": [256, 256], "batch_size": 1024, "buffer_size": 1_000_000, "gamma": 0.97, "tau": 0.01,
                "prior_weight": 1.0, "critic_layer_norm": True, "actor_ema_rate": 0.005},
        "train": {"num_envs": 1024, "total_env_steps": 3_000_000, "vector_steps_per_epoch": 10, "updates_per_step": 16.0,
                  "warmup_env_steps": 20_000, "pd_mix_schedule": "off", "actor_prior": "pd_ff",
                  "checkpoint_buffer": False, "snapshot_every_epochs": 10, "checkpoint_every_epochs": 100},
        "reward": {"kind": "linear", "error_scale": 0.05, "termination_penalty": 100.0, "precision_weight": 1.0},
        "curriculum": {"training_type": "FM", "schedule": "one-stage"},
        "pd": {"tune_episodes": 64},
        # the cpu preset's learner: one 32-step window of all 1024 envs per epoch (not yet measured on a GPU)
        "learner": {"actor_gradient": "both", "window_steps": 32, "window_updates": 1},
        "refine": {"iterations": 0, "snapshot_every": 20, "episodes": 256, "learning_rate": 3e-3,
                   "episode_seconds": 5.0, "start": "better", "devices": 0},
    },
}

# Training for robustness: the cpu preset with every randomisation and disturbance on (ranges
# around the MJCF's nominal plant; see docs/method.md "Domain randomisation").
ROBUST_RANGES: dict[str, dict] = {
    "randomization": {"mass_scale": [0.8, 1.2], "inertia_scale": [0.8, 1.2], "motor_time_constant_scale": [0.7, 1.5],
                      "thrust_scale": [0.9, 1.1], "linear_drag_n_s_m": [0.0, 0.3], "latency_steps": [0, 2],
                      "camera_bias": [0.0, 0.03], "camera_pitch_error_deg": [0.0, 2.0]},
    "disturbance": {"wind_force_n": [0.0, 0.5], "gust_force_std_n": 0.25, "offset_noise_std": 0.01,
                    "dropout_probability": 0.1},
}
PRESETS["robust"] = {**PRESETS["cpu"], **ROBUST_RANGES}

# Training across autopilots (issue 31): each episode flies behind another velocity loop (gain x0.5-3 over an attitude
# loop 1-4x slower: small-step overshoot from none to about 60%, the nominal inside), command latency of 0-3 policy
# steps, acceleration and tilt caps from the nominal to none; the relative selection judges each snapshot also behind
# the transfer table's 60%-overshoot, half-bandwidth and double-latency vehicles (eval.selection_variants).
AUTOPILOT_ENVELOPE: dict[str, dict] = {
    "randomization": {"velocity_gain_scale": [0.5, 3.0], "attitude_time_constant_scale": [1.0, 4.0],
                      "max_accel_scale": [1.0, 10.0], "tilt_cap_scale": [1.0, 100.0], "latency_steps": [0, 3]},
    "eval": {"selection_variants": "overshoot_60,half_bandwidth,double_latency"},
}


def _with_envelope(name: str) -> dict:
    """A preset's sections with the autopilot envelope merged in (its eval section kept, selection_variants added)."""
    base = PRESETS[name]
    return {**base, "randomization": AUTOPILOT_ENVELOPE["randomization"],
            "eval": {**base.get("eval", {}), **AUTOPILOT_ENVELOPE["eval"]}}


PRESETS["envelope"] = _with_envelope("cpu")
PRESETS["gpu-envelope"] = _with_envelope("gpu")


def preset(name: str) -> Config:
    """The Config of a named preset."""
    if not isinstance(name, str) or name not in PRESETS:
        raise ConfigError(f"unknown preset {name!r} (known: {', '.join(PRESETS)})")
    return override(Config(), PRESETS[name])


# Experiment sizes: the one table of the experiment runner (experiments/run_experiment.py) and the
# benchmarks (benchmarks/time_to_solve.py and those built on it), applied on top of preset cpu-method
# (the method's learning setup: these scripts compare the method's agent types, without the residual prior).
SIZES: dict[str, dict] = {
    "gpu": {"td3": {"hidden_sizes": [256, 256], "batch_size": 1024, "buffer_size": 1_000_000},
            "train": {"num_envs": 1024, "total_env_steps": 3_000_000, "vector_steps_per_epoch": 10, "updates_per_step": 8.0,
                      "warmup_env_steps": 50_000, "pd_mix_steps": 1_000_000, "snapshot_every_epochs": 5},
            "pd": {"tune_episodes": 64}, "eval": {"episodes": 64}},
    "cpu": {"td3": {"hidden_sizes": [64, 64], "batch_size": 256, "buffer_size": 200_000},
            "train": {"num_envs": 32, "total_env_steps": 300_000, "vector_steps_per_epoch": 25, "updates_per_step": 4.0,
                      "warmup_env_steps": 5_000, "pd_mix_steps": 150_000, "snapshot_every_epochs": 10},
            "eval": {"episodes": 64}},
    "smoke": {"td3": {"hidden_sizes": [16, 16], "batch_size": 32, "buffer_size": 4096},
              "train": {"num_envs": 4, "total_env_steps": 160, "vector_steps_per_epoch": 10, "warmup_env_steps": 40,
                        "pd_mix_steps": 100, "snapshot_every_epochs": 1},
              "env": {"episode_seconds": 2.0},
              "pd": {"tune_kp": [4.0, 8.0], "tune_kd": [0.2], "tune_episodes": 2}, "eval": {"episodes": 3}},
}


# The project's own learner (a preset's learning setup: the residual actor on the PD+FF prior, the refinement,
# the relative selection) at each experiment size: (preset, changes). benchmarks/time_to_solve.py times it and
# experiments/run_experiment.py runs it beside the method's agent types.
LEARNER_SIZES: dict[str, tuple[str, dict]] = {
    "gpu": ("gpu", {}),
    "cpu": ("cpu", {}),
    "smoke": ("cpu", {"td3": {"hidden_sizes": [16, 16], "batch_size": 32, "buffer_size": 4096},
                      "train": {"num_envs": 4, "total_env_steps": 240, "vector_steps_per_epoch": 10,
                                "warmup_env_steps": 40, "snapshot_every_epochs": 1},
                      "env": {"episode_seconds": 2.0},
                      "pd": {"tune_kp": [4.0, 8.0], "tune_kd": [0.8], "tune_kff": [1.0], "tune_episodes": 2,
                             "tune_max_extensions": 1},
                      "eval": {"episodes": 3, "selection_episodes": 4, "selection_first_episodes": 2},
                      # the two-phase path (TD3's critic, then the refinement), whose smoke the time-to-solve test reads
                      "learner": {"actor_gradient": "critic"},
                      "refine": {"iterations": 2, "snapshot_every": 1, "episodes": 2, "reference_episodes": 2}}),
}


def learner_config(size: str, *changes) -> Config:
    """The project's learner at an experiment size (LEARNER_SIZES), then each change (dict or --set list)."""
    if size not in LEARNER_SIZES:
        raise ConfigError(f"unknown size '{size}' (known: {', '.join(LEARNER_SIZES)})")
    name, size_changes = LEARNER_SIZES[size]
    config = override(preset(name), size_changes)
    for change in changes:
        config = override(config, change)
    return config

# The residual sweep's sizes (benchmarks/residual_sweep.py, issue 15's measurement), also on top of preset
# cpu-method; the sweep's variants add the residual learning setup.
RESIDUAL_SWEEP_SIZES: dict[str, dict] = {
    "gpu": {"td3": {"hidden_sizes": [256, 256], "batch_size": 1024, "buffer_size": 1_000_000},
            "train": {"num_envs": 1024, "total_env_steps": 3_000_000, "vector_steps_per_epoch": 10,
                      "updates_per_step": 16.0, "warmup_env_steps": 20_000, "snapshot_every_epochs": 10,
                      "checkpoint_every_epochs": 1000, "checkpoint_buffer": False},
            "pd": {"tune_episodes": 64}},
    "cpu": {"pd": {"tune_kp": [4.0, 8.0, 12.0, 16.0, 24.0], "tune_kd": [0.4, 0.8, 1.2, 2.0], "tune_kff": [0.8, 1.0, 1.2]},
            "train": {"total_env_steps": 200_000}},
    "smoke": {"td3": {"hidden_sizes": [16, 16], "batch_size": 32, "buffer_size": 4096},
              "train": {"num_envs": 4, "total_env_steps": 800, "vector_steps_per_epoch": 10, "warmup_env_steps": 80,
                        "snapshot_every_epochs": 5, "checkpoint_every_epochs": 1000},
              "pd": {"tune_kp": [4.0, 8.0], "tune_kd": [0.8], "tune_kff": [1.0], "tune_episodes": 2},
              "env": {"episode_seconds": 2.0}},
}


def sized(size: str, *changes, sizes: dict[str, dict] = SIZES) -> Config:
    """The size's config (preset cpu-method + sizes[size]; SIZES or RESIDUAL_SWEEP_SIZES), then each change
    (dict or --set list)."""
    if size not in sizes:
        raise ConfigError(f"unknown size '{size}' (known: {', '.join(sizes)})")
    config = override(preset("cpu-method"), sizes[size])
    for change in changes:
        config = override(config, change)
    return config


def build_config(preset_name: str | None = None, config_file: str | None = None, sets=(),
                 default: str = DEFAULT_PRESET) -> Config:
    """Preset, then config file, then --set overrides (the one override mechanism).

    A config file may name its base preset (top-level `preset = "method"`); preset_name takes precedence.
    """
    values = load_file(config_file) if config_file else {}
    named = values.pop("preset", None)
    if named is not None and not isinstance(named, str):
        raise ConfigError(f"config file {config_file}: 'preset' must be one preset name (known: {', '.join(PRESETS)}), "
                          f"got {named!r}"[:300])
    if named is not None and named not in PRESETS:
        raise ConfigError(f"config file {config_file}: unknown preset {named!r} (known: {', '.join(PRESETS)})"[:300])
    return override(override(preset(preset_name or named or default), values), list(sets))
