"""Typed configuration: small frozen sections, defaults in code, one override mechanism.

Every run is described by one `Config`. Values are changed only through `override`, which takes
dotted `section.field=value` strings (from the command line) or a nested dict (from a TOML or JSON
file). Derived quantities (substeps, steps per episode, ...) are computed by functions, never
stored. `validate` turns every bad value into a one-line `ConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib
import tomllib
import typing
from dataclasses import dataclass, field

SCENARIOS = ("fixed", "square", "circle", "blinking", "csv", "random")
REWARDS = ("linear", "exponential", "achievement", "exponential+achievement")
PD_MIX_SCHEDULES = ("off", "constant", "linear_decay", "exponential_decay")
ACTOR_PRIORS = ("none", "pd_ff")
SELECTIONS = ("auto", "pareto", "relative")
SCHEDULES = ("multistage", "one-stage")


class ConfigError(ValueError):
    """A configuration value that cannot be used; the message names the field."""


@dataclass(frozen=True)
class EnvConfig:
    """The plant, camera, scenario and episode rules."""

    mjcf_path: str = "mjcf/quadrotor.xml"
    physics_rate_hz: float = 200.0
    policy_rate_hz: float = 25.0
    episode_seconds: float = 8.0
    standoff_m: float = 2.0  # distance from UAV to the target plane along x
    hover_height_m: float = 1.5  # centre of the tracking area
    max_speed_m_s: float = 1.0  # action +-1 maps to +-max_speed in y and z
    camera_hfov_deg: float = 70.0
    camera_vfov_deg: float = 55.0
    camera_stabilized: bool = True  # gimbal holds the camera level (roll/pitch compensated)
    start_jitter_m: float = 0.1  # UAV start: uniform +-jitter in y and z around the centre
    # per-episode target randomisation
    fixed_half_range_m: tuple[float, float] = (0.8, 0.5)  # +-y, +-z around the centre
    square_side_m: tuple[float, float] = (0.6, 1.2)  # uniform range of side length
    circle_radius_m: tuple[float, float] = (0.3, 0.6)
    target_speed_m_s: tuple[float, float] = (0.2, 0.5)  # square and circle speed range
    blink_period_s: tuple[float, float] = (2.0, 3.0)
    # blinking positions: +-y, +-z; small enough that a jump (at most twice this) stays inside the
    # field of view of a centred camera (half width at the 1.92 m camera depth: 1.34 m x 1.00 m)
    blink_half_range_m: tuple[float, float] = (0.6, 0.45)
    trajectory_csv: str = ""  # (t, y, z) waypoints relative to the centre; "" = none
    # random: smooth random paths (a sum of sinusoids per axis, uavjax/env/targets.py), never trained on by default
    random_half_range_m: tuple[float, float] = (0.6, 0.45)  # |y|, |z| bound of the path around the centre
    random_frequency_hz: tuple[float, float] = (0.05, 0.3)  # uniform range of each component's frequency
    random_max_speed_m_s: float = 0.5  # bound on the path's speed |v| (amplitudes scaled down to meet it)
    random_max_accel_m_s2: float = 1.0  # bound on the path's acceleration |a|
    scenario_weights: dict[str, float] = field(default_factory=lambda: {"fixed": 1.0})
    # episode completion
    tolerance: float = 0.05  # image-plane tolerance band (normalized offset) for "held"
    hold_seconds: float = 1.0  # time inside the band that counts as target held
    end_on_hold: bool = False  # terminate (success) once held
    lost_seconds: float = 1.0  # out of view this long -> target lost (termination where lost_terminates)
    # False: a lost target does not end the episode (no termination penalty either): the policy
    # learns to search / recover or hold still; only leaving the volume or flipping ends it
    lost_terminates: bool = True
    flight_half_extent_m: tuple[float, float] = (2.5, 1.4)  # |y|, |z - hover_height| limits
    max_tilt_deg: float = 80.0  # beyond this the vehicle counts as flipped


@dataclass(frozen=True)
class FlightStackConfig:
    """Cascade gains of the autopilot (velocity -> attitude -> body rate -> mixer)."""

    velocity_gain: float = 5.0  # 1/s, acceleration command per m/s of velocity error
    forward_position_gain: float = 1.5  # 1/s, holds the standoff along x
    max_accel_m_s2: float = 5.0
    max_tilt_deg: float = 30.0
    attitude_gain: float = 10.0  # 1/s, body-rate command per rad of attitude error
    yaw_gain: float = 4.0  # 1/s
    max_rate_rad_s: float = 6.0
    rate_gain: float = 60.0  # 1/s, angular acceleration per rad/s of rate error


@dataclass(frozen=True)
class RewardConfig:
    """The reward family; formulas in docs/method.md."""

    kind: str = "exponential+achievement"
    error_scale: float = 1.0  # linear term: -error / error_scale
    velocity_weight: float = 0.3
    velocity_scale_m_s: float = 0.5  # exp(-(|v|/scale)^2)
    accel_weight: float = 0.2
    accel_scale_m_s2: float = 2.0
    achievement_bands: tuple[float, ...] = (0.4, 0.2, 0.1, 0.05, 0.025)
    achievement_levels: tuple[float, ...] = (0.2, 0.2, 0.2, 0.2, 0.2)  # added on entering each band
    termination_penalty: float = 10.0
    action_rate_weight: float = 0.0  # -w |a_t - a_(t-1)|^2 on the normalized action, any kind (0 = off)


@dataclass(frozen=True)
class PDConfig:
    """PD tracker: velocity command = kp * image_offset + kd * d(image_offset)/dt (per axis)."""

    kp: float = 1.0
    kd: float = 0.05
    tune_kp: tuple[float, ...] = (1.0, 2.0, 4.0, 8.0, 12.0, 16.0, 24.0, 32.0)
    tune_kd: tuple[float, ...] = (0.0, 0.2, 0.4, 0.8, 1.2)
    tune_episodes: int = 16
    # feedforward gains of the PD+FF prior (training/prior.py) and of the PD+FF baseline (evaluation/baselines.py):
    # command += kff * target velocity / max speed
    tune_kff: tuple[float, ...] = (0.0, 0.5, 0.8, 1.0, 1.2)
    tune_max_extensions: int = 4  # baseline grids: geometric extensions of an axis whose best gain sits on its edge
    baseline_store: str = "~/.cache/uavjax/baselines"  # tuned baselines kept per plant and config hash; "" = off


@dataclass(frozen=True)
class TD3Config:
    """TD3 hyperparameters (Fujimoto et al. 2018 defaults where not noted)."""

    hidden_sizes: tuple[int, ...] = (256, 256)
    actor_lr: float = 3e-4
    critic_lr: float = 3e-4
    batch_size: int = 256
    buffer_size: int = 1_000_000
    gamma: float = 0.99
    tau: float = 0.005
    policy_noise: float = 0.2
    noise_clip: float = 0.5
    policy_delay: int = 2
    exploration_noise: float = 0.1
    max_grad_norm: float = 0.0  # 0 = no clipping
    # residual actors (train.actor_prior): keep the policy near its prior, TD3+BC style (Fujimoto & Gu
    # 2021): actor loss = -mean Q1 / mean|Q1| + prior_weight * mean |pi(s) - prior(s)|^2; 0 = plain TD3 loss
    prior_weight: float = 0.0
    actor_start_updates: int = 0  # critic-only updates first: the actor stays fixed until this many


@dataclass(frozen=True)
class CurriculumConfig:
    """Training type x schedule x reward staging."""

    training_type: str = "FM"  # F: fixed target only; FM: fixed then moving
    schedule: str = "multistage"  # or one-stage ("combinatory": all scenarios from the start)
    staged_reward: bool = False  # stage 1 error-only reward, stage 2 adds the dynamic terms
    stage1_fraction: float = 0.5  # share of the env steps spent in stage 1
    moving_weights: dict[str, float] = field(
        default_factory=lambda: {"fixed": 0.25, "square": 0.25, "circle": 0.25, "blinking": 0.25}
    )
    keep_buffer: bool = True


@dataclass(frozen=True)
class TrainConfig:
    """Loop sizes, exploration mix, logging and snapshots."""

    seed: int = 0
    num_envs: int = 64
    total_env_steps: int = 200_000
    steps_per_epoch: int = 10  # env steps per env between host syncs (x num_envs transitions)
    updates_per_step: float = 1.0  # gradient updates per vectorised env step
    warmup_env_steps: int = 5_000  # uniform-random actions (mixed with PD) before learning
    pd_mix_schedule: str = "linear_decay"
    pd_mix_start: float = 0.5  # probability that an env step takes the PD action
    pd_mix_end: float = 0.0
    pd_mix_steps: int = 100_000  # env steps over which the mix decays
    # "none": a plain actor; "pd_ff": the actor is tanh(PD+FF prior + MLP), the prior's gains tuned
    # on this plant at the start of the run (training/prior.py), so learning starts from that tracker
    actor_prior: str = "none"
    snapshot_every_epochs: int = 5
    checkpoint_every_epochs: int = 50
    checkpoint_buffer: bool = False
    devices: int = 1  # data-parallel devices (uavjax/training/sharding.py): 1 = one device, 0 = all of jax.devices()
    deterministic: bool = False  # GPU: XLA deterministic ops (uavjax/training/xla_flags.py), runs repeat across processes


@dataclass(frozen=True)
class DisturbanceConfig:
    """Wind, gusts and sensing faults (all off by default); see uavjax/env/disturbances.py."""

    wind_force_n: tuple[float, float] = (0.0, 0.0)  # steady wind magnitude range, N, random YZ direction
    gust_force_std_n: float = 0.0
    gust_time_constant_s: float = 0.5
    offset_noise_std: float = 0.0  # normalized image units
    dropout_probability: float = 0.0


MAX_LATENCY_STEPS = 8  # length of the env's action ring (static); randomization.latency_steps must fit


@dataclass(frozen=True)
class RandomizationConfig:
    """Per-episode plant and camera randomisation (all off by default); see uavjax/env/randomization.py."""

    mass_scale: tuple[float, float] = (1.0, 1.0)  # true mass / MJCF mass, uniform in (low, high)
    inertia_scale: tuple[float, float] = (1.0, 1.0)  # per axis, true / MJCF
    motor_time_constant_scale: tuple[float, float] = (1.0, 1.0)
    thrust_scale: tuple[float, float] = (1.0, 1.0)  # true / nominal thrust coefficient
    linear_drag_n_s_m: tuple[float, float] = (0.0, 0.0)  # drag force = -c v, N per m/s
    latency_steps: tuple[int, int] = (0, 0)  # control delay in whole policy steps, uniform integer
    camera_bias: tuple[float, float] = (0.0, 0.0)  # constant image-plane bias magnitude (normalized), random direction
    camera_pitch_error_deg: tuple[float, float] = (0.0, 0.0)  # camera mount pitch error magnitude, random sign


@dataclass(frozen=True)
class EvalConfig:
    """Validation and test episodes."""

    episodes: int = 64
    seed: int = 12345
    # agent selection (uavjax.select): "pareto" = the method's (arrival time, hold %) front; "relative" =
    # the best worst-scenario error ratio to the run's PD+FF prior (evaluation/relative_choice.py), by
    # successive halving from selection_first_episodes to selection_episodes validation episodes over
    # the last selection_last_per_stage snapshots of each stage; "auto" = relative for residual runs
    selection: str = "auto"
    selection_episodes: int = 128
    selection_first_episodes: int = 16
    selection_last_per_stage: int = 8


@dataclass(frozen=True)
class BoundConfig:
    """The optimal-control bound (uavjax/evaluation/bound.py): Adam on pre-tanh actions through the env."""

    iterations: int = 300  # most Adam steps per episode
    learning_rate: float = 0.03  # Adam step on the pre-tanh actions, cosine-decayed
    final_lr_fraction: float = 0.05  # the learning rate at the last iteration, as a fraction of the first
    warmup_fraction: float = 0.2  # share of the iterations over which the step ramps up linearly (0 = none)
    check_every: int = 20  # iterations per compiled chunk; convergence is judged over the last chunk
    tolerance: float = 2e-3  # converged: best error improved < this fraction over the last chunk, last iterate near it
    episodes: int = 0  # test episodes per scenario; 0 = eval.episodes
    store_dir: str = ""  # where bounds are stored; "" = ~/.cache/uavjax/bounds


@dataclass(frozen=True)
class Config:
    env: EnvConfig = EnvConfig()
    flight: FlightStackConfig = FlightStackConfig()
    reward: RewardConfig = RewardConfig()
    pd: PDConfig = PDConfig()
    td3: TD3Config = TD3Config()
    curriculum: CurriculumConfig = CurriculumConfig()
    train: TrainConfig = TrainConfig()
    eval: EvalConfig = EvalConfig()
    disturbance: DisturbanceConfig = DisturbanceConfig()
    randomization: RandomizationConfig = RandomizationConfig()
    bound: BoundConfig = BoundConfig()


# ----------------------------------------------------------------------------- derived values


def physics_substeps(env: EnvConfig) -> int:
    """Physics steps inside one policy (env) step."""
    return int(round(env.physics_rate_hz / env.policy_rate_hz))


def physics_dt(env: EnvConfig) -> float:
    """Physics time step in seconds."""
    return 1.0 / env.physics_rate_hz


def policy_dt(env: EnvConfig) -> float:
    """Policy (env step) period in seconds, an exact multiple of the physics step."""
    return physics_substeps(env) * physics_dt(env)


def episode_steps(env: EnvConfig) -> int:
    """Env steps in one episode before truncation."""
    return int(round(env.episode_seconds / policy_dt(env)))


# ----------------------------------------------------------------------------- overrides


def _coerce(value, annotation, name: str):
    """Turns a parsed value into the field's declared type, or raises ConfigError."""
    origin = typing.get_origin(annotation)
    try:
        if annotation is bool:
            if isinstance(value, str):
                if value.lower() in ("1", "true", "yes", "on"):
                    return True
                if value.lower() in ("0", "false", "no", "off"):
                    return False
                raise ValueError(value)
            return bool(value)
        if annotation in (int, float, str):
            if annotation is int and isinstance(value, float) and not value.is_integer():
                raise ValueError(value)
            if annotation is int and isinstance(value, str):
                return int(float(value)) if float(value).is_integer() else int(value)
            return annotation(value)
        if origin is tuple:
            if isinstance(value, str):
                value = json.loads(value) if value.strip().startswith("[") else value.split(",")
            args = typing.get_args(annotation)
            item_type = args[0]
            if len(args) == 2 and args[1] is not Ellipsis:
                if len(value) != 2:
                    raise ValueError(f"expected 2 values, got {len(value)}")
            return tuple(_coerce(v, item_type, name) for v in value)
        if origin is dict:
            if isinstance(value, str):
                value = json.loads(value) if value.strip().startswith("{") else dict(
                    (kv.split(":")[0], float(kv.split(":")[1])) for kv in value.split(",") if kv
                )
            return {str(k): float(v) for k, v in value.items()}
    except (ValueError, TypeError, IndexError, json.JSONDecodeError) as error:
        raise ConfigError(f"config {name}: cannot read {value!r} as {annotation} ({error})") from None
    raise ConfigError(f"config {name}: unsupported type {annotation}")


def _field_types(section) -> dict[str, typing.Any]:
    hints = typing.get_type_hints(type(section))
    return {f.name: hints[f.name] for f in dataclasses.fields(section)}


def override(config: Config, changes) -> Config:
    """Returns a new Config with changes applied: a nested dict or an iterable of 'a.b=v' strings."""
    if isinstance(changes, dict):
        flat = []
        for section_name, values in changes.items():
            if not isinstance(values, dict):
                raise ConfigError(f"config file: '{section_name}' must be a section (a table)")
            flat.extend((f"{section_name}.{k}", v) for k, v in values.items())
    else:
        flat = []
        for item in changes:
            if "=" not in item:
                raise ConfigError(f"override '{item}' is not of the form section.field=value")
            key, raw = item.split("=", 1)
            flat.append((key.strip(), raw.strip()))
    sections = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    for key, value in flat:
        if key.count(".") != 1:
            raise ConfigError(f"unknown config key '{key}' (use section.field, sections: {', '.join(sections)})")
        section_name, field_name = key.split(".")
        if section_name not in sections:
            raise ConfigError(f"unknown config section '{section_name}' (known: {', '.join(sections)})")
        types = _field_types(sections[section_name])
        if field_name not in types:
            raise ConfigError(
                f"unknown config key '{key}' (known in {section_name}: {', '.join(types)})"
            )
        sections[section_name] = dataclasses.replace(
            sections[section_name], **{field_name: _coerce(value, types[field_name], key)}
        )
    new = Config(**sections)
    validate(new)
    return new


def load_file(path: str | pathlib.Path) -> dict:
    """Reads a TOML or JSON config file into a nested dict of overrides."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}")
    try:
        if path.suffix == ".json":
            return json.loads(path.read_text())
        return tomllib.loads(path.read_text())
    except (json.JSONDecodeError, tomllib.TOMLDecodeError) as error:
        raise ConfigError(f"config file {path}: cannot parse ({error})") from None


def to_dict(config: Config) -> dict:
    """The config as plain nested dicts and lists (JSON-ready)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


def from_dict(values: dict) -> Config:
    """Rebuilds a Config from to_dict's output (as saved in a run directory)."""
    return override(Config(), values)


# ----------------------------------------------------------------------------- validation


def _positive(name: str, value: float) -> None:
    if not (isinstance(value, (int, float)) and math.isfinite(value) and value > 0):
        raise ConfigError(f"config {name} must be positive, got {value}")


def _non_negative(name: str, value: float) -> None:
    if not (math.isfinite(value) and value >= 0):
        raise ConfigError(f"config {name} must be >= 0, got {value}")


def _range(name: str, pair: tuple[float, float]) -> None:
    low, high = pair
    if not (0 <= low <= high):
        raise ConfigError(f"config {name} must be a range (low, high) with 0 <= low <= high, got {pair}")


def validate(config: Config) -> None:
    """Raises ConfigError (one line, naming the field) for any value the code cannot use."""
    env, reward, td3, train, cur = config.env, config.reward, config.td3, config.train, config.curriculum
    for name in ("physics_rate_hz", "policy_rate_hz", "episode_seconds", "standoff_m",
                 "hover_height_m", "max_speed_m_s", "tolerance", "hold_seconds", "lost_seconds"):
        _positive(f"env.{name}", getattr(env, name))
    if env.policy_rate_hz > env.physics_rate_hz:
        raise ConfigError(
            f"config env.policy_rate_hz ({env.policy_rate_hz}) must not exceed env.physics_rate_hz ({env.physics_rate_hz})"
        )
    ratio = env.physics_rate_hz / env.policy_rate_hz
    if abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(
            f"config env.physics_rate_hz / env.policy_rate_hz must be a whole number of substeps, got {ratio:.3f}"
        )
    for name in ("camera_hfov_deg", "camera_vfov_deg"):
        value = getattr(env, name)
        if not 0 < value < 170:
            raise ConfigError(f"config env.{name} must be in (0, 170) degrees, got {value}")
    for name in ("fixed_half_range_m", "blink_half_range_m", "flight_half_extent_m"):
        for v in getattr(env, name):
            _positive(f"env.{name}", v)
    for name in ("random_half_range_m",):
        for v in getattr(env, name):
            _positive(f"env.{name}", v)
    for name in ("random_max_speed_m_s", "random_max_accel_m_s2"):
        _positive(f"env.{name}", getattr(env, name))
    for name in ("square_side_m", "circle_radius_m", "target_speed_m_s", "blink_period_s", "random_frequency_hz"):
        _range(f"env.{name}", getattr(env, name))
    if env.random_frequency_hz[0] <= 0:
        raise ConfigError(f"config env.random_frequency_hz must be positive, got {env.random_frequency_hz}")
    if env.blink_period_s[0] <= 0:
        raise ConfigError(f"config env.blink_period_s must be positive, got {env.blink_period_s}")
    for weights_name, weights in (("env.scenario_weights", env.scenario_weights),
                                  ("curriculum.moving_weights", cur.moving_weights)):
        for name, w in weights.items():
            if name not in SCENARIOS:
                raise ConfigError(f"unknown scenario '{name}' in {weights_name} (known: {', '.join(SCENARIOS)})")
            _non_negative(f"{weights_name}[{name}]", w)
        if sum(weights.values()) <= 0:
            raise ConfigError(f"config {weights_name} must give some scenario a positive weight")
        if weights.get("csv", 0) > 0 and not env.trajectory_csv:
            raise ConfigError(f"config {weights_name} uses scenario 'csv' but env.trajectory_csv is empty")
    if reward.kind not in REWARDS:
        raise ConfigError(f"unknown reward '{reward.kind}' (known: {', '.join(REWARDS)})")
    for name in ("error_scale", "velocity_scale_m_s", "accel_scale_m_s2"):
        _positive(f"reward.{name}", getattr(reward, name))
    if len(reward.achievement_bands) != len(reward.achievement_levels) or not reward.achievement_bands:
        raise ConfigError("config reward.achievement_bands and reward.achievement_levels must have the same, non-zero length")
    if any(b <= 0 for b in reward.achievement_bands) or list(reward.achievement_bands) != sorted(
        reward.achievement_bands, reverse=True
    ):
        raise ConfigError(f"config reward.achievement_bands must be positive and decreasing, got {reward.achievement_bands}")
    for name in ("actor_lr", "critic_lr", "tau", "batch_size", "buffer_size", "policy_delay"):
        _positive(f"td3.{name}", getattr(td3, name))
    if not 0 <= td3.gamma < 1:
        raise ConfigError(f"config td3.gamma must be in [0, 1), got {td3.gamma}")
    if any(h <= 0 for h in td3.hidden_sizes) or not td3.hidden_sizes:
        raise ConfigError(f"config td3.hidden_sizes must be positive widths, got {td3.hidden_sizes}")
    for name in ("num_envs", "total_env_steps", "steps_per_epoch", "snapshot_every_epochs",
                 "checkpoint_every_epochs"):
        _positive(f"train.{name}", getattr(train, name))
    _non_negative("train.updates_per_step", train.updates_per_step)
    if train.devices < 0:
        raise ConfigError(f"config train.devices must be >= 0 (0 = all devices), got {train.devices}")
    _non_negative("train.warmup_env_steps", train.warmup_env_steps)
    if train.actor_prior not in ACTOR_PRIORS:
        raise ConfigError(f"config train.actor_prior must be one of {', '.join(ACTOR_PRIORS)}, got '{train.actor_prior}'")
    if train.pd_mix_schedule not in PD_MIX_SCHEDULES:
        raise ConfigError(
            f"unknown train.pd_mix_schedule '{train.pd_mix_schedule}' (known: {', '.join(PD_MIX_SCHEDULES)})"
        )
    for name in ("pd_mix_start", "pd_mix_end"):
        value = getattr(train, name)
        if not 0 <= value <= 1:
            raise ConfigError(f"config train.{name} must be in [0, 1], got {value}")
    if td3.buffer_size < td3.batch_size:
        raise ConfigError(f"config td3.buffer_size ({td3.buffer_size}) must be >= td3.batch_size ({td3.batch_size})")
    if cur.training_type not in ("F", "FM"):
        raise ConfigError(f"unknown curriculum.training_type '{cur.training_type}' (known: F, FM)")
    if cur.schedule not in SCHEDULES:
        raise ConfigError(f"unknown curriculum.schedule '{cur.schedule}' (known: {', '.join(SCHEDULES)})")
    if not 0 < cur.stage1_fraction <= 1:
        raise ConfigError(f"config curriculum.stage1_fraction must be in (0, 1], got {cur.stage1_fraction}")
    _positive("eval.episodes", config.eval.episodes)
    pd = config.pd
    for name in ("tune_kp", "tune_kd", "tune_kff"):
        values = getattr(pd, name)
        if not values or any(v < 0 for v in values) or list(values) != sorted(set(values)):
            raise ConfigError(f"config pd.{name} must be non-negative, strictly increasing and non-empty, got {values}")
    _positive("pd.tune_episodes", pd.tune_episodes)
    _non_negative("pd.tune_max_extensions", pd.tune_max_extensions)
    if config.eval.selection not in SELECTIONS:
        raise ConfigError(f"config eval.selection must be one of {', '.join(SELECTIONS)}, got '{config.eval.selection}'")
    for name in ("selection_episodes", "selection_first_episodes", "selection_last_per_stage"):
        _positive(f"eval.{name}", getattr(config.eval, name))
    if config.eval.selection_first_episodes > config.eval.selection_episodes:
        raise ConfigError("config eval.selection_first_episodes must not exceed eval.selection_episodes")
    dist = config.disturbance
    _range("disturbance.wind_force_n", dist.wind_force_n)
    _non_negative("disturbance.gust_force_std_n", dist.gust_force_std_n)
    _non_negative("disturbance.offset_noise_std", dist.offset_noise_std)
    _positive("disturbance.gust_time_constant_s", dist.gust_time_constant_s)
    if not 0 <= dist.dropout_probability <= 1:
        raise ConfigError(f"config disturbance.dropout_probability must be in [0, 1], got {dist.dropout_probability}")
    bound = config.bound
    for name in ("iterations", "learning_rate", "check_every", "tolerance"):
        _positive(f"bound.{name}", getattr(bound, name))
    if not 0 < bound.final_lr_fraction <= 1:
        raise ConfigError(f"config bound.final_lr_fraction must be in (0, 1], got {bound.final_lr_fraction}")
    if not 0 <= bound.warmup_fraction <= 1:
        raise ConfigError(f"config bound.warmup_fraction must be in [0, 1], got {bound.warmup_fraction}")
    if bound.episodes < 0:
        raise ConfigError(f"config bound.episodes must be >= 0 (0 = eval.episodes), got {bound.episodes}")
    rand = config.randomization
    for name in ("mass_scale", "inertia_scale", "motor_time_constant_scale", "thrust_scale"):
        _range(f"randomization.{name}", getattr(rand, name))
        if getattr(rand, name)[0] <= 0:
            raise ConfigError(f"config randomization.{name} must be positive factors, got {getattr(rand, name)}")
    for name in ("linear_drag_n_s_m", "camera_bias", "camera_pitch_error_deg", "latency_steps"):
        _range(f"randomization.{name}", getattr(rand, name))
    if rand.latency_steps[1] > MAX_LATENCY_STEPS:
        raise ConfigError(f"config randomization.latency_steps must be at most {MAX_LATENCY_STEPS} steps, "
                          f"got {rand.latency_steps}")
    if rand.camera_pitch_error_deg[1] >= 45:
        raise ConfigError(f"config randomization.camera_pitch_error_deg must be below 45, got {rand.camera_pitch_error_deg}")
