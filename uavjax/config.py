"""Typed configuration: small frozen sections, defaults in code, one override mechanism.

Every run is described by one `Config`. Values are changed only through `override`, which takes
dotted `section.field=value` strings (from the command line) or a nested dict (from a TOML or JSON
file). Derived quantities (substeps, steps per episode, ...) are computed by functions, never
stored. `validate` turns every bad value into a one-line `ConfigError` naming the field.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import pathlib
import tomllib
import typing
from dataclasses import dataclass, field

from uavjax.deploy.numpy_policy import SQUASHES as ACTOR_SQUASHES  # numpy only: the export's one definition
from uavjax.env.variants import variant_names  # plain data: the vehicle variants' names

SCENARIOS = ("fixed", "square", "circle", "blinking", "csv", "random")
REWARDS = ("linear", "exponential", "achievement", "exponential+achievement")
PD_MIX_SCHEDULES = ("off", "constant", "linear_decay", "exponential_decay")
ACTOR_PRIORS = ("none", "pd_ff")
SELECTIONS = ("auto", "pareto", "relative")
SCHEDULES = ("multistage", "one-stage")
REFINE_STARTS = ("trained", "better")
ACTOR_GRADIENTS = ("critic", "window", "both")
WINDOW_STARTS = ("continue", "fresh")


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
    flip_tilt_deg: float = 80.0  # beyond this tilt the vehicle counts as flipped (episode ends)


@dataclass(frozen=True)
class FlightStackConfig:
    """Cascade gains of the autopilot (velocity -> attitude -> body rate -> mixer)."""

    velocity_gain: float = 5.0  # 1/s, acceleration command per m/s of velocity error
    forward_position_gain: float = 1.5  # 1/s, holds the standoff along x
    max_accel_m_s2: float = 5.0
    max_command_tilt_deg: float = 30.0  # the largest tilt the velocity loop may command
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
    # precision: -w log(1 + error / scale), any kind (0 = off): keeps a steep gradient down to errors far
    # below the linear term's scale, so the critic can tell a 0.002 steady error from a 0.006 one
    precision_weight: float = 0.0
    precision_scale: float = 0.005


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
    tune_max_extensions: int = 4  # every gain grid (PD, prior, baselines): extensions of an axis whose best is its edge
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
    critic_layer_norm: bool = False  # LayerNorm after each hidden Dense of the critics (Ball et al. 2023, RLPD)
    # Q(s, a) = V(s) + A(s, a), two MLPs: the large state-only part of the value (approach vs hold) is fitted
    # by V, so its approximation error does not leak into dQ/da, the only thing the actor uses
    critic_split: bool = False
    # the pool's actor: a Polyak average of the online actor, updated at this rate on every actor step
    # (0 = the online actor itself); it smooths the snapshot-to-snapshot noise of SGD on the actor
    actor_ema_rate: float = 0.0
    # CAPS smoothness of the noise-free actor (Mysore et al. 2021), added to the actor loss; 0 = off.
    # temporal: weight * mean |pi(s) - pi(s')|^2 over each sampled transition's two observations;
    # spatial: weight * mean |pi(s) - pi(s + N(0, spatial_smoothness_std^2))|^2
    temporal_smoothness_weight: float = 0.0
    spatial_smoothness_weight: float = 0.0
    spatial_smoothness_std: float = 0.05  # observation units (the fields are normalised to about [-1, 1])
    # the actor's output into (-1, 1): "tanh", or "soft_clip" (identity on [-0.9, 0.9], then a tanh knee), under
    # which a residual actor's linear prior is the clipped PD+FF itself (uavjax/deploy/numpy_policy.squash)
    actor_squash: str = "tanh"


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
    vector_steps_per_epoch: int = 10  # vectorised env steps between host syncs (each num_envs transitions)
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
    # the CPU split into this many XLA devices before JAX starts (uavjax/training/xla_flags.py), so that a program
    # split over them (refine.devices) runs on that many cores at once; 1 = as XLA starts (no flag)
    host_devices: int = 1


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
    # the autopilot the policy flies behind (uavjax/env/randomization.py): factors on the flight stack's values.
    # Velocity loop gain g and attitude time constant t set its response: damping ~ 1 / sqrt(g t), bandwidth ~ sqrt(g / t)
    velocity_gain_scale: tuple[float, float] = (1.0, 1.0)  # on flight.velocity_gain
    attitude_time_constant_scale: tuple[float, float] = (1.0, 1.0)  # on 1 / flight.attitude_gain
    max_accel_scale: tuple[float, float] = (1.0, 1.0)  # on flight.max_accel_m_s2 (10: no cap in effect)
    tilt_cap_scale: tuple[float, float] = (1.0, 1.0)  # on tan(flight.max_command_tilt_deg) (100: 89 deg, no cap)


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
    # the relative selection's worst ratio also behind these vehicle variants (comma-separated names of
    # uavjax/env/variants.py), each on the scenario's episodes and reference; each variant adds its flights; "" = none
    selection_variants: str = ""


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
    time_budget_s: float = 0.0  # optimisation seconds per scenario (compile excluded); 0 = none. The first
    # chunk's time decides how many chunks fit, and the step schedule is shortened to them
    causal: bool = False  # the causal bound: the gradient through the state is cut at every target jump (bound.py)


@dataclass(frozen=True)
class RefineConfig:
    """Refinement of the trained actor by gradients through the simulator (uavjax/training/refine.py)."""

    iterations: int = 0  # Adam steps on the actor after TD3, a multiple of snapshot_every; 0 = off
    episodes: int = 24  # closed-loop training episodes per step, fresh each step (the training seed's stream)
    learning_rate: float = 1.5e-3  # Adam
    warmup_steps: int = 0  # the learning rate ramps up linearly over these first steps (0 = none)
    final_rate_fraction: float = 1.0  # then it decays (cosine) to this fraction of itself at the last step; 1 = none
    episode_seconds: float = 0.0  # each training episode is flown and scored over its first seconds; 0 = whole
    max_grad_norm: float = 1.0  # global-norm clip of each step's gradient
    snapshot_every: int = 20  # steps per compiled chunk; each chunk's actor joins the pool (stage "refine")
    reference_episodes: int = 64  # episodes of the starting actor that set each scenario's loss scale
    start: str = "trained"  # 'trained': TD3's final actor; 'better': its bare prior where that does as well (residual)
    devices: int = 1  # devices its episodes are split over (as train.devices): 1 = one, 0 = all of jax.devices()
    scenario_weights: dict[str, float] = field(
        default_factory=lambda: {"fixed": 1.0, "square": 1.0, "blinking": 1.0, "circle": 1.0, "random": 1.0})


@dataclass(frozen=True)
class LearnerConfig:
    """Where the actor's gradient comes from (training/window.py): TD3's critic, an H-step window flown through the
    simulator, or both (the window's return plus gamma^H times the target critics' value at its end)."""

    actor_gradient: str = "critic"  # 'critic': TD3 as published; 'window': truncated back-propagation; 'both'
    window_steps: int = 32  # H, env steps of each window
    window_start: str = "continue"  # 'continue': where the last window ended (whole episodes); 'fresh': new episodes
    window_envs: int = 0  # episodes flown per window; 0 = train.num_envs
    window_updates: int = 1  # actor steps on windows per epoch
    window_lr: float = 3e-3  # Adam step of the window's actor updates
    window_max_grad_norm: float = 1.0  # global-norm clip of each window gradient
    scenario_weights: dict[str, float] = field(  # the windows' episodes (TD3's stage draws its own)
        default_factory=lambda: {"fixed": 1.0, "square": 1.0, "blinking": 1.0, "circle": 1.0, "random": 1.0})


@dataclass(frozen=True)
class MPCConfig:
    """The model-predictive tracker (uavjax/evaluation/mpc.py): Adam on its next actions through the env, every step."""

    enabled: bool = False  # fly (and store) MPC and oracle MPC beside the classical baselines; stored ones always show
    horizon_steps: int = 10  # policy steps planned ahead
    iterations: int = 8  # Adam steps per replanning
    learning_rate: float = 0.1  # Adam step on the plan's pre-tanh actions
    replan_every: int = 1  # policy steps between replannings (the plan's next actions are flown in between)
    action_rate_weight: float = 0.0  # cost weight of the mean squared change of action over the horizon
    store_dir: str = ""  # where flown MPC results are stored; "" = ~/.cache/uavjax/mpc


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
    refine: RefineConfig = RefineConfig()
    learner: LearnerConfig = LearnerConfig()
    mpc: MPCConfig = MPCConfig()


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


def visible_half_extent_m(env: EnvConfig) -> tuple[float, float]:
    """|y|, |z| offsets from the centre where a target can be seen from inside the flight volume, m.

    The flight half extent plus the camera's half view at the standoff, standoff x tan(fov / 2).
    """
    return tuple(extent + env.standoff_m * math.tan(math.radians(fov) / 2)
                 for extent, fov in zip(env.flight_half_extent_m, (env.camera_hfov_deg, env.camera_vfov_deg)))


# ----------------------------------------------------------------------------- overrides

# Keys that were renamed (issue 13): an old key is refused in one line naming its replacement.
RENAMED_KEYS = {
    "env.max_tilt_deg": "env.flip_tilt_deg (the tilt beyond which the vehicle counts as flipped)",
    "flight.max_tilt_deg": "flight.max_command_tilt_deg (the largest tilt the velocity loop may command)",
    "train.steps_per_epoch": "train.vector_steps_per_epoch (vectorised env steps per epoch, each num_envs transitions)",
}


def _number(value) -> str:
    """A bound or value as text: integers in full up to 1e12, else 3 significant digits."""
    if isinstance(value, (int, float)) and not isinstance(value, bool) and abs(value) < 1e300 and \
            float(value).is_integer() and abs(value) < 1e12:
        return str(int(value))
    return f"{value:.3g}" if isinstance(value, int) and not isinstance(value, bool) else repr(value)


def _short(value) -> str:
    """repr of a value, cut to one short line."""
    if isinstance(value, int) and not isinstance(value, bool):
        return _number(value)
    if isinstance(value, tuple):
        return "(" + ", ".join(_short(v) for v in value) + ("," if len(value) == 1 else "") + ")"
    text = repr(value).replace("\n", " ")
    return text if len(text) <= 60 else text[:57] + "..."


def _type_name(annotation) -> str:
    if annotation in (int, float, str, bool):
        return {int: "an integer", float: "a number", str: "a string", bool: "true or false"}[annotation]
    origin, args = typing.get_origin(annotation), typing.get_args(annotation)
    if origin is tuple:
        what = "integers" if args[0] is int else "numbers"
        return f"a list of {what}" if Ellipsis in args else f"a list of {len(args)} {what}"
    return "a table of scenario: weight"


def _scalar(value, annotation):
    """One value as int, float, str or bool, strictly (no bool for numbers, no list for strings)."""
    if annotation is bool:
        if isinstance(value, bool):
            return value
        if isinstance(value, int) and value in (0, 1):
            return bool(value)
        if isinstance(value, str) and value.lower() in ("1", "true", "yes", "on", "0", "false", "no", "off"):
            return value.lower() in ("1", "true", "yes", "on")
        raise ValueError(value)
    if annotation is str:
        if not isinstance(value, str):
            raise TypeError(value)
        return value
    if isinstance(value, bool) or not isinstance(value, (int, float, str)):
        raise TypeError(value)
    if annotation is float:
        return float(value)
    if isinstance(value, int):
        return value
    if isinstance(value, str):
        try:
            return int(value)
        except ValueError:
            value = float(value)
    if not value.is_integer():  # also NaN and inf
        raise ValueError(value)
    return int(value)


def _coerce(value, annotation, name: str):
    """Turns a parsed value into the field's declared type, or raises ConfigError."""
    origin = typing.get_origin(annotation)
    try:
        if annotation in (int, float, str, bool):
            return _scalar(value, annotation)
        if origin is tuple:
            if isinstance(value, str):
                value = json.loads(value) if value.strip().startswith("[") else value.split(",")
            if not isinstance(value, (list, tuple)):
                raise TypeError(value)
            args = typing.get_args(annotation)
            if Ellipsis not in args and len(value) != len(args):
                raise ValueError(f"expected {len(args)} values, got {len(value)}")
            return tuple(_scalar(v, args[0]) for v in value)
        if origin is dict:
            if isinstance(value, str):
                value = json.loads(value) if value.strip().startswith("{") else dict(
                    (kv.split(":")[0].strip(), kv.split(":")[1]) for kv in value.split(",") if kv
                )
            if not isinstance(value, dict):
                raise TypeError(value)
            return {str(k): _scalar(v, float) for k, v in value.items()}
    except (ValueError, TypeError, IndexError, OverflowError, json.JSONDecodeError) as error:
        detail = f" ({error})" if isinstance(error, ValueError) and "expected" in str(error) else ""
        raise ConfigError(f"config {name}: cannot read {_short(value)} as {_type_name(annotation)}{detail}") from None
    raise ConfigError(f"config {name}: unsupported type {annotation}")


def _field_types(section) -> dict[str, typing.Any]:
    return _class_field_types(type(section))


@functools.cache
def _class_field_types(section_class) -> dict[str, typing.Any]:
    hints = typing.get_type_hints(section_class)
    return {f.name: hints[f.name] for f in dataclasses.fields(section_class)}


def override(config: Config, changes) -> Config:
    """Returns a new Config with changes applied: a nested dict or an iterable of 'a.b=v' strings."""
    if isinstance(changes, dict):
        flat = []
        for section_name, values in changes.items():
            if not isinstance(values, dict):
                raise ConfigError(f"config file: '{section_name}' must be a section (a table), got {_short(values)}")
            flat.extend((f"{section_name}.{k}", v) for k, v in values.items())
    elif isinstance(changes, (list, tuple)):
        flat = []
        for item in changes:
            if not isinstance(item, str) or "=" not in item:
                raise ConfigError(f"override {_short(item)} is not of the form section.field=value")
            key, raw = item.split("=", 1)
            flat.append((key.strip(), raw.strip()))
    else:
        raise ConfigError(f"config overrides must be a table of sections or a list of section.field=value, "
                          f"got {_short(changes)}")
    sections = {f.name: getattr(config, f.name) for f in dataclasses.fields(config)}
    for key, value in flat:
        if key in RENAMED_KEYS:
            raise ConfigError(f"config key '{key}' was renamed: use {RENAMED_KEYS[key]}")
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
    """Reads a TOML or JSON config file into a nested dict of overrides (a table at the top level)."""
    path = pathlib.Path(path)
    if not path.is_file():
        raise ConfigError(f"config file not found: {path}" + (" (a directory)" if path.is_dir() else ""))
    try:
        text = path.read_text()
        values = json.loads(text) if path.suffix == ".json" else tomllib.loads(text)
    except (json.JSONDecodeError, tomllib.TOMLDecodeError, UnicodeDecodeError) as error:
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else type(error).__name__
        raise ConfigError(f"config file {path}: cannot parse ({first_line})") from None
    if not isinstance(values, dict):
        raise ConfigError(f"config file {path}: the top level must be a table of sections "
                          f"(e.g. {{\"train\": {{\"seed\": 1}}}}), got {type(values).__name__} {_short(values)}")
    return values


def to_dict(config: Config) -> dict:
    """The config as plain nested dicts and lists (JSON-ready)."""
    return json.loads(json.dumps(dataclasses.asdict(config)))


# randomization leaves added after the package's stores (uavjax/stores) were keyed: store keys leave them out at
# their defaults, so a store keeps matching the configs it was made for
LATER_RANDOMIZATION = ("velocity_gain_scale", "attitude_time_constant_scale", "max_accel_scale", "tilt_cap_scale")


def keyed_randomization(config: Config) -> dict:
    """The randomization section as store keys record it: LATER_RANDOMIZATION leaves left out at their defaults."""
    values, defaults = to_dict(config)["randomization"], to_dict(Config())["randomization"]
    return {k: v for k, v in values.items() if k not in LATER_RANDOMIZATION or v != defaults[k]}


def from_dict(values: dict) -> Config:
    """Rebuilds a Config from to_dict's output (as saved in a run directory)."""
    return override(Config(), values)


# ----------------------------------------------------------------------------- validation

# Memory limits (see docs/method.md "What is validated"). Measured: one env's state is ~3.4 kB
# (MJX data of the 4-actuator quadrotor); a replay transition ~110 B (2 observations of 11 float32,
# action, reward, flags); an evaluation Trace step 36 B per episode and controller.
MAX_BATCH_ENVS = 2 ** 20  # envs stepped at once by one vmapped call: the largest batch measured on one H100 (STACK.md)
MAX_BUFFER_TRANSITIONS = 100_000_000  # ~11 GB of device memory at ~110 B a transition
MAX_TRACE_STEPS = 2 ** 25  # eval.episodes x episode steps: 1.2 GB of Trace per controller and scenario
MAX_SEED = 2 ** 31 - 1  # PRNG seeds are 32-bit on every backend
HOUR_S = 3600.0


@dataclass(frozen=True)
class Rule:
    """Allowed values of one field (for tuples: of each element): a closed or half-open interval or choices."""

    low: float | None = None
    high: float | None = None
    why: str = ""
    low_open: bool = False  # low itself not allowed
    high_open: bool = False
    ordered: bool = False  # a (low, high) range: first element <= second
    max_items: int = 64  # length limit of variable-length tuples
    choices: tuple[str, ...] = ()


def _positive(high, why="", **kw) -> Rule:
    return Rule(0, high, why, low_open=True, **kw)


def _at_least_zero(high, why="", **kw) -> Rule:
    return Rule(0, high, why, **kw)


_LENGTH = _positive(100.0, "m; larger is outside any flight volume this trainer simulates")
_GAIN = _positive(1e4, "1/s; a loop gain above 1e4 is unstable even at the highest physics rate allowed, 10 kHz")
_FACTOR = _positive(100.0, "true / nominal factors", ordered=True)
_WEIGHTS = _at_least_zero(1e6, "relative scenario weights")

RULES: dict[str, Rule] = {
    "env.mjcf_path": Rule(why="path of the plant's MJCF file", low=1),  # low: at least one character
    "env.physics_rate_hz": _positive(10_000.0, "Hz; above 10 kHz the substep scan grows with no accuracy gain"),
    "env.policy_rate_hz": _positive(1_000.0, "Hz; at most the physics rate"),
    "env.episode_seconds": _positive(HOUR_S, "s; evaluation traces grow with the episode length"),
    "env.standoff_m": _LENGTH,
    "env.hover_height_m": _positive(1000.0, "m"),
    "env.max_speed_m_s": _positive(100.0, "m/s, the velocity command of a full action"),
    "env.camera_hfov_deg": _positive(170.0, "deg; the pinhole image plane needs fov < 180", high_open=True),
    "env.camera_vfov_deg": _positive(170.0, "deg; the pinhole image plane needs fov < 180", high_open=True),
    "env.camera_stabilized": Rule(),
    "env.start_jitter_m": _at_least_zero(100.0, "m"),
    "env.fixed_half_range_m": _LENGTH,
    "env.square_side_m": _positive(100.0, "m, a (low, high) range", ordered=True),
    "env.circle_radius_m": _positive(100.0, "m, a (low, high) range", ordered=True),
    "env.target_speed_m_s": _at_least_zero(100.0, "m/s, a (low, high) range", ordered=True),
    "env.blink_period_s": _positive(HOUR_S, "s, a (low, high) range", ordered=True),
    "env.blink_half_range_m": _LENGTH,
    "env.random_half_range_m": _LENGTH,
    "env.random_frequency_hz": _positive(100.0, "Hz, a (low, high) range of the path's sinusoid frequencies",
                                         ordered=True),
    "env.random_max_speed_m_s": _positive(100.0, "m/s, bound on the random path's speed"),
    "env.random_max_accel_m_s2": _positive(1000.0, "m/s^2, bound on the random path's acceleration"),
    "env.trajectory_csv": Rule(why="path of a t,y,z CSV or empty"),
    "env.scenario_weights": _WEIGHTS,
    "env.tolerance": _positive(1.0, "normalized image offset, 1 = image edge"),
    "env.hold_seconds": _positive(HOUR_S, "s"),
    "env.end_on_hold": Rule(),
    "env.lost_seconds": _positive(HOUR_S, "s"),
    "env.flight_half_extent_m": _positive(1000.0, "m"),
    "env.flip_tilt_deg": _positive(180.0, "deg from upright"),
    "env.lost_terminates": Rule(),
    "flight.velocity_gain": _GAIN,
    "flight.forward_position_gain": _GAIN,
    "flight.max_accel_m_s2": _positive(1000.0, "m/s^2"),
    "flight.max_command_tilt_deg": _positive(90.0, "deg; a tilt command of 90 deg or more has no vertical thrust",
                                             high_open=True),
    "flight.attitude_gain": _GAIN,
    "flight.yaw_gain": _GAIN,
    "flight.max_rate_rad_s": _positive(1000.0, "rad/s"),
    "flight.rate_gain": _GAIN,
    "reward.kind": Rule(choices=REWARDS),
    "reward.error_scale": _positive(1e3),
    "reward.velocity_weight": _at_least_zero(1e3),
    "reward.velocity_scale_m_s": _positive(100.0, "m/s"),
    "reward.accel_weight": _at_least_zero(1e3),
    "reward.accel_scale_m_s2": _positive(1000.0, "m/s^2"),
    "reward.achievement_bands": _positive(10.0, "normalized image error bands, decreasing", max_items=32),
    "reward.achievement_levels": _at_least_zero(1e3, "reward added on entering each band", max_items=32),
    "reward.termination_penalty": _at_least_zero(1e6),
    "reward.action_rate_weight": _at_least_zero(1e3, "0 = off"),
    "reward.precision_weight": _at_least_zero(1e3, "0 = off"),
    "reward.precision_scale": _positive(10.0, "normalized image error where the log term bends"),
    "pd.kp": _at_least_zero(1e3, "m/s per normalized offset"),
    "pd.kd": _at_least_zero(1e3, "m per normalized offset"),
    "pd.tune_kp": _at_least_zero(1e3, "grid of PD gains", max_items=1024),
    "pd.tune_kd": _at_least_zero(1e3, "grid of PD gains", max_items=1024),
    "pd.tune_kff": _at_least_zero(100.0, "grid of feedforward gains", max_items=1024),
    "pd.tune_episodes": Rule(1, MAX_BATCH_ENVS, "episodes per gain pair; the grid x episodes run at once"),
    "pd.tune_max_extensions": Rule(0, 16, "geometric extensions of a gain grid axis whose best gain sits on its edge"),
    "pd.baseline_store": Rule(why="folder of the tuned-baseline cache, \"\" = off (no store read, not even the package's)"),
    "td3.hidden_sizes": Rule(1, 4096, "layer widths; parameters grow with width squared", max_items=8),
    "td3.actor_lr": _positive(1.0),
    "td3.critic_lr": _positive(1.0),
    "td3.batch_size": Rule(1, MAX_BATCH_ENVS, "transitions per gradient step"),
    "td3.buffer_size": Rule(1, MAX_BUFFER_TRANSITIONS, "transitions; ~110 B each on the device, ~11 GB at the limit"),
    "td3.gamma": Rule(0, 1, high_open=True),
    "td3.tau": _positive(1.0),
    "td3.policy_noise": _at_least_zero(10.0, "in action units, actions lie in [-1, 1]"),
    "td3.noise_clip": _at_least_zero(10.0, "in action units"),
    "td3.policy_delay": Rule(1, 1000, "critic updates per actor update"),
    "td3.exploration_noise": _at_least_zero(10.0, "in action units, actions lie in [-1, 1]"),
    "td3.max_grad_norm": _at_least_zero(1e6, "0 = no clipping"),
    "td3.prior_weight": _at_least_zero(1e6, "0 = the plain TD3 actor loss"),
    "td3.actor_start_updates": Rule(0, 1e12, "critic-only updates before the actor learns"),
    "td3.critic_layer_norm": Rule(),
    "td3.critic_split": Rule(),
    "td3.actor_ema_rate": Rule(0, 1, "Polyak rate per actor step; 0 = off (the pool snapshots the online actor)"),
    "td3.temporal_smoothness_weight": _at_least_zero(1e6, "CAPS temporal term of the actor loss; 0 = off"),
    "td3.spatial_smoothness_weight": _at_least_zero(1e6, "CAPS spatial term of the actor loss; 0 = off"),
    "td3.spatial_smoothness_std": _positive(10.0, "observation units; the fields lie in about [-1, 1]"),
    "td3.actor_squash": Rule(choices=ACTOR_SQUASHES),
    "curriculum.training_type": Rule(choices=("F", "FM")),
    "curriculum.schedule": Rule(choices=SCHEDULES),
    "curriculum.staged_reward": Rule(),
    "curriculum.stage1_fraction": _positive(1.0, "share of the env steps"),
    "curriculum.moving_weights": _WEIGHTS,
    "curriculum.keep_buffer": Rule(),
    "train.seed": Rule(0, MAX_SEED, "a 32-bit PRNG seed"),
    "train.num_envs": Rule(1, MAX_BATCH_ENVS, "parallel envs, ~3.4 kB of state each; the largest batch measured"),
    "train.total_env_steps": Rule(1, 1e12, "transitions; 1e12 is years on one GPU"),
    "train.vector_steps_per_epoch": Rule(1, 100_000, "the compiled epoch's scan length"),
    "train.updates_per_step": _at_least_zero(1000.0, "gradient updates per vectorised env step"),
    "train.warmup_env_steps": Rule(0, 1e12, "transitions"),
    "train.pd_mix_schedule": Rule(choices=PD_MIX_SCHEDULES),
    "train.actor_prior": Rule(choices=ACTOR_PRIORS),
    "train.pd_mix_start": Rule(0, 1, "a probability"),
    "train.pd_mix_end": Rule(0, 1, "a probability"),
    "train.pd_mix_steps": Rule(0, 1e12, "transitions"),
    "train.snapshot_every_epochs": Rule(1, 1e9, "epochs"),
    "train.checkpoint_every_epochs": Rule(1, 1e9, "epochs"),
    "train.checkpoint_buffer": Rule(),
    "train.devices": Rule(0, 4096, "0 = all devices"),
    "train.deterministic": Rule(),
    "train.host_devices": Rule(1, 4096, "CPU devices (XLA's host platform), 1 = as XLA starts"),
    "eval.episodes": Rule(1, MAX_BATCH_ENVS, "episodes per scenario, run at once, ~3.4 kB of env state each"),
    "eval.seed": Rule(0, MAX_SEED, "a 32-bit PRNG seed"),
    "eval.selection": Rule(choices=SELECTIONS),
    "eval.selection_episodes": Rule(1, MAX_BATCH_ENVS, "validation episodes per snapshot in the last halving round"),
    "eval.selection_first_episodes": Rule(1, MAX_BATCH_ENVS, "validation episodes per snapshot in the first round"),
    "eval.selection_last_per_stage": Rule(1, 1e6, "snapshots of each stage that enter the halving"),
    "eval.selection_variants": Rule(why="comma-separated vehicle variants of uavjax/env/variants.py, '' = none"),
    "disturbance.wind_force_n": _at_least_zero(1000.0, "N, a (low, high) range", ordered=True),
    "disturbance.gust_force_std_n": _at_least_zero(1000.0, "N"),
    "disturbance.gust_time_constant_s": _positive(HOUR_S, "s"),
    "disturbance.offset_noise_std": _at_least_zero(10.0, "normalized image units"),
    "disturbance.dropout_probability": Rule(0, 1, "a probability"),
    "bound.iterations": Rule(1, 1e6, "Adam steps per episode"),
    "bound.learning_rate": _positive(10.0, "Adam step on the pre-tanh actions"),
    "bound.final_lr_fraction": _positive(1.0, "of the first learning rate"),
    "bound.warmup_fraction": Rule(0, 1, "share of the iterations, 0 = none"),
    "bound.check_every": Rule(1, 1e6, "iterations per compiled chunk"),
    "bound.tolerance": _positive(1.0, "relative improvement per chunk"),
    "bound.episodes": Rule(0, MAX_BATCH_ENVS, "test episodes per scenario, 0 = eval.episodes"),
    "bound.store_dir": Rule(why="folder of stored bounds, '' = ~/.cache/uavjax/bounds"),
    "bound.time_budget_s": Rule(0, 1e6, "optimisation seconds per scenario, 0 = none"),
    "bound.causal": Rule(),
    "mpc.enabled": Rule(),
    "mpc.horizon_steps": Rule(1, 1000, "policy steps planned ahead"),
    "mpc.iterations": Rule(1, 1e4, "Adam steps per replanning"),
    "mpc.learning_rate": _positive(10.0, "Adam step on the pre-tanh actions"),
    "mpc.replan_every": Rule(1, 1000, "policy steps between replannings"),
    "mpc.action_rate_weight": _at_least_zero(1e6, "cost weight of the squared action change"),
    "mpc.store_dir": Rule(why="folder of stored MPC results, '' = ~/.cache/uavjax/mpc"),
    "refine.iterations": Rule(0, 1e6, "Adam steps on the actor after TD3, 0 = off"),
    "refine.episodes": Rule(1, MAX_BATCH_ENVS, "closed-loop episodes per step (over refine.episode_seconds of each)"),
    "refine.learning_rate": _positive(1.0, "Adam step on the actor's parameters"),
    "refine.max_grad_norm": _positive(1e6, "global norm of one step's gradient"),
    "refine.warmup_steps": Rule(0, 1e6, "steps over which the learning rate ramps up from 0"),
    "refine.final_rate_fraction": Rule(0, 1, "the learning rate's fraction left at the last step (cosine decay)"),
    "refine.episode_seconds": Rule(0, HOUR_S, "s of each training episode flown and scored (0 = the whole episode)"),
    "refine.snapshot_every": Rule(1, 1e6, "steps per compiled chunk and pool snapshot"),
    "refine.reference_episodes": Rule(1, MAX_BATCH_ENVS, "episodes that set the per-scenario loss scale"),
    "refine.start": Rule(choices=REFINE_STARTS),
    "refine.devices": Rule(0, 4096, "0 = all devices"),
    "refine.scenario_weights": _WEIGHTS,
    "learner.actor_gradient": Rule(choices=ACTOR_GRADIENTS),
    "learner.window_steps": Rule(1, 10_000, "env steps back-propagated through per window"),
    "learner.window_start": Rule(choices=WINDOW_STARTS),
    "learner.window_envs": Rule(0, MAX_BATCH_ENVS, "episodes per window; 0 = train.num_envs"),
    "learner.window_updates": Rule(1, 10_000, "actor steps on windows per epoch"),
    "learner.window_lr": _positive(1.0, "Adam step on the actor's parameters"),
    "learner.window_max_grad_norm": _positive(1e6, "global norm of one window gradient"),
    "learner.scenario_weights": _WEIGHTS,
    "randomization.mass_scale": _FACTOR,
    "randomization.inertia_scale": _FACTOR,
    "randomization.motor_time_constant_scale": _FACTOR,
    "randomization.thrust_scale": _FACTOR,
    "randomization.linear_drag_n_s_m": _at_least_zero(1000.0, "N per m/s, a (low, high) range", ordered=True),
    "randomization.latency_steps": _at_least_zero(MAX_LATENCY_STEPS, "whole policy steps, the env's action ring",
                                                  ordered=True),
    "randomization.camera_bias": _at_least_zero(1.0, "normalized image units, a (low, high) range", ordered=True),
    "randomization.camera_pitch_error_deg": _at_least_zero(45.0, "deg, a (low, high) range", ordered=True,
                                                           high_open=True),
    "randomization.velocity_gain_scale": _FACTOR,
    "randomization.attitude_time_constant_scale": _FACTOR,
    "randomization.max_accel_scale": _FACTOR,
    "randomization.tilt_cap_scale": _FACTOR,
}


def _interval(rule: Rule) -> str:
    low = "(" if rule.low_open else "["
    high = ")" if rule.high_open else "]"
    return f"{low}{_number(rule.low)}, {_number(rule.high)}{high}"


def _number_ok(value, integer: bool, rule: Rule) -> bool:
    """value is an int (or, unless integer, a float), finite and inside the rule's interval."""
    if isinstance(value, bool) or not isinstance(value, int if integer else (int, float)):
        return False
    if not (abs(value) < 1e300 and math.isfinite(value)):  # also ints too large for a float
        return False
    if rule.low is not None and (value < rule.low or (rule.low_open and value == rule.low)):
        return False
    return rule.high is None or not (value > rule.high or (rule.high_open and value == rule.high))


def _check_value(name: str, value, annotation, rule: Rule) -> None:
    """One field against its declared type and rule; raises a one-line ConfigError."""
    def refuse(what: str):
        why = f" ({rule.why})" if rule.why else ""
        raise ConfigError(f"config {name} must be {what}{why}, got {_short(value)}")

    origin = typing.get_origin(annotation)
    if annotation is bool:
        if not isinstance(value, bool):
            refuse("true or false")
    elif annotation is str:
        if not isinstance(value, str):
            refuse("a string")
        if rule.choices and value not in rule.choices:
            raise ConfigError(f"unknown {name} {_short(value)} (known: {', '.join(rule.choices)})")
        if len(value) > 4096 or len(value) < (rule.low or 0):
            refuse(f"a string of {int(rule.low or 0)} to 4096 characters")
    elif annotation in (int, float):
        kind = "an integer" if annotation is int else "a finite number"
        if not _number_ok(value, annotation is int, rule):
            refuse(f"{kind} in {_interval(rule)}")
    elif origin is tuple:
        args = typing.get_args(annotation)
        kind = "integers" if args[0] is int else "finite numbers"
        if not isinstance(value, tuple):
            refuse(f"a list of {kind}")
        if Ellipsis in args and not 1 <= len(value) <= rule.max_items:
            refuse(f"a list of 1 to {rule.max_items} {kind}")
        if Ellipsis not in args and len(value) != len(args):
            refuse(f"a list of {len(args)} {kind}")
        if not all(_number_ok(item, args[0] is int, rule) for item in value):
            refuse(f"{kind} in {_interval(rule)}")
        if rule.ordered and value[0] > value[1]:
            refuse(f"a range (low, high) with low <= high, each in {_interval(rule)}")
    elif origin is dict:
        if not isinstance(value, dict):
            refuse("a table of scenario: weight")
        for scenario, weight in value.items():
            if scenario not in SCENARIOS:
                raise ConfigError(f"unknown scenario {_short(scenario)} in {name} (known: {', '.join(SCENARIOS)})")
            if not _number_ok(weight, False, rule):
                raise ConfigError(f"config {name}[{scenario}] must be a finite number in {_interval(rule)} "
                                  f"({rule.why}), got {_short(weight)}")
        if sum(value.values()) <= 0:
            raise ConfigError(f"config {name} must give some scenario a positive weight")
    else:
        raise ConfigError(f"config {name}: unsupported type {annotation}")


def validate_fields(config: Config) -> None:
    """Every field of every section against its type and its entry in RULES (one line per refusal)."""
    for section in dataclasses.fields(config):
        values = getattr(config, section.name)
        for name, annotation in _field_types(values).items():
            key = f"{section.name}.{name}"
            _check_value(key, getattr(values, name), annotation, RULES[key])


def check_episode_batch(name: str, episodes: int, env: EnvConfig, batch: int = 1, batch_of: str = "") -> None:
    """Refuses an episode count whose simultaneous envs (x batch controllers) or traces would not fit in memory."""
    steps = episode_steps(env)
    if isinstance(episodes, bool) or not isinstance(episodes, int) or not 1 <= episodes * batch <= MAX_BATCH_ENVS:
        per = f" x {batch} {batch_of}" if batch > 1 else ""
        raise ConfigError(f"{name} = {episodes}{per} must give 1 to {MAX_BATCH_ENVS} episodes run at once "
                          f"(~3.4 kB of env state each, the largest batch measured on one GPU)")
    if batch == 1 and episodes * steps > MAX_TRACE_STEPS:
        raise ConfigError(f"{name} = {episodes} episodes x {steps} steps exceeds {MAX_TRACE_STEPS} traced steps "
                          f"(36 B each per controller: 1.2 GB); at most {MAX_TRACE_STEPS // steps} episodes "
                          f"of this length")


def validate(config: Config) -> None:
    """Raises ConfigError (one line, naming the field and what is allowed) for any value the code cannot use."""
    validate_fields(config)
    env, reward, td3, train, cur, pd = (config.env, config.reward, config.td3, config.train, config.curriculum,
                                        config.pd)
    if env.policy_rate_hz > env.physics_rate_hz:
        raise ConfigError(
            f"config env.policy_rate_hz ({env.policy_rate_hz}) must not exceed env.physics_rate_hz ({env.physics_rate_hz})"
        )
    ratio = env.physics_rate_hz / env.policy_rate_hz
    if abs(ratio - round(ratio)) > 1e-6:
        raise ConfigError(
            f"config env.physics_rate_hz / env.policy_rate_hz must be a whole number of substeps, got {ratio:.3f}"
        )
    if episode_steps(env) < 1:
        raise ConfigError(f"config env.episode_seconds ({env.episode_seconds}) must last at least one policy step "
                          f"({policy_dt(env):.4g} s)")
    for weights_name, weights in (("env.scenario_weights", env.scenario_weights),
                                  ("curriculum.moving_weights", cur.moving_weights),
                                  ("refine.scenario_weights", config.refine.scenario_weights),
                                  ("learner.scenario_weights", config.learner.scenario_weights)):
        if weights.get("csv", 0) > 0 and not env.trajectory_csv:
            raise ConfigError(f"config {weights_name} uses scenario 'csv' but env.trajectory_csv is empty")
    if len(reward.achievement_bands) != len(reward.achievement_levels):
        raise ConfigError("config reward.achievement_bands and reward.achievement_levels must have the same, "
                          "non-zero length")
    if list(reward.achievement_bands) != sorted(set(reward.achievement_bands), reverse=True):
        raise ConfigError(f"config reward.achievement_bands must be positive and decreasing, got {reward.achievement_bands}")
    if td3.buffer_size < td3.batch_size:
        raise ConfigError(f"config td3.buffer_size ({td3.buffer_size}) must be >= td3.batch_size ({td3.batch_size})")
    if td3.buffer_size < train.num_envs:
        raise ConfigError(f"config td3.buffer_size ({td3.buffer_size}) must be >= train.num_envs ({train.num_envs}): "
                          "each vectorised step inserts num_envs transitions")
    updates = train.vector_steps_per_epoch * train.updates_per_step
    if updates > 1e6:
        raise ConfigError(f"config train.vector_steps_per_epoch x train.updates_per_step = {updates:g} gradient "
                          "updates per epoch must be at most 1e6 (one compiled scan between host syncs)")
    if train.actor_prior == "none":
        check_episode_batch("config pd.tune_episodes", pd.tune_episodes, env, len(pd.tune_kp) * len(pd.tune_kd),
                            "gain pairs (pd.tune_kp x pd.tune_kd)")
    else:  # the prior's grid search (training/prior.py) also runs over pd.tune_kff
        check_episode_batch("config pd.tune_episodes", pd.tune_episodes, env,
                            len(pd.tune_kp) * len(pd.tune_kd) * len(pd.tune_kff), "gains (pd.tune_kp x kd x kff)")
    check_episode_batch("config eval.episodes", config.eval.episodes, env)
    for name in ("tune_kp", "tune_kd", "tune_kff"):  # every gain search widens its grid at the edge: it must be ordered
        values = getattr(pd, name)
        if list(values) != sorted(set(values)):
            raise ConfigError(f"config pd.{name} must be strictly increasing, got {values}")
    if config.refine.iterations % config.refine.snapshot_every:
        raise ConfigError(f"config refine.iterations ({config.refine.iterations}) must be a multiple of "
                          f"refine.snapshot_every ({config.refine.snapshot_every}): the steps run in whole chunks")
    try:
        variant_names(config.eval.selection_variants)
    except ValueError as error:
        raise ConfigError(f"config eval.selection_variants: {error}") from None
    if config.eval.selection_first_episodes > config.eval.selection_episodes:
        raise ConfigError("config eval.selection_first_episodes must not exceed eval.selection_episodes")
