"""The quadrotor's static model: MJCF -> mujoco.MjModel, every name lookup, the actuator layout.

All names of bodies and sites that the rest of uavjax uses live here, and the physical quantities
the flight stack needs (mass, inertia, actuator geometry and spin directions, control limits, motor
time constants) are read from the model, not typed twice. Two actuator layouts are recognised from
the actuators' gear vectors (docs/own_quadrotor.md):

- "rotors": four actuators on sites, each a force along body z (gear "0 0 1 0 0 k", k the yaw
  reaction torque per newton, its sign the spin direction), e.g. mjcf/quadrotor.xml, Skydio X2;
- "wrench": one collective-thrust actuator (force along body z) and three body-moment actuators
  (gear "0 0 0 1 0 0" etc.), e.g. mjcf/micro_quadrotor.xml, Bitcraze Crazyflie 2.

Either way `allocation` maps actuator controls to the body wrench [collective N, roll, pitch, yaw
N m] about the centre of mass and `mixer` is its inverse, so the flight stack needs no branch.
Imports no JAX (the C-engine reference loop uses it too).
"""

from __future__ import annotations

import dataclasses
import hashlib
import importlib.resources
import pathlib
import shutil

import mujoco
import numpy as np

BODY = "quadrotor"
TARGET_BODY = "target"
CAMERA_SITE = "camera"
CHASE_CAMERA = "chase"  # optional world camera the evaluation's video renders from (uavjax/reporting/video.py)
LAYOUT_HELP = "need 4 actuators on sites with gear along body z, or thrust + 3 moments"
_FILTERS = (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT))


class ModelError(ValueError):
    """An MJCF file that is missing or lacks what the flight stack needs."""


@dataclasses.dataclass(frozen=True)
class QuadrotorModel:
    """Static facts about the plant, read once from the MJCF (numpy arrays, never traced)."""

    path: str
    mj_model: mujoco.MjModel
    body_id: int
    target_mocap_id: int
    camera_site_id: int
    layout: str  # "rotors" (per-rotor thrust) or "wrench" (collective thrust + 3 body moments)
    mass_kg: float
    inertia_kg_m2: np.ndarray  # (3,) principal moments
    inertia_axes: np.ndarray  # (3, 3) principal axes in the body frame, as columns (identity for a diagonal <inertial>)
    com_offset_m: np.ndarray  # (3,) centre of mass in the body frame (body origin = the free joint's position)
    rotor_positions_m: np.ndarray  # (4, 3) rotor sites relative to the centre of mass, body frame; (0, 3) for "wrench"
    yaw_torque_per_newton_m: np.ndarray  # (4,) yaw reaction per newton (sign = spin direction); (0,) for "wrench"
    ctrl_range: np.ndarray  # (4, 2) actuator ctrlrange (N for thrust, N m for moments)
    motor_time_constant_s: np.ndarray  # (4,) first-order actuator lag, 0 where the actuator has no dynamics
    camera_offset_m: np.ndarray  # (3,) camera site in the body frame
    allocation: np.ndarray  # (4, 4): [collective thrust, roll, pitch, yaw torque] = allocation @ ctrl
    mixer: np.ndarray  # (4, 4): inverse of allocation
    hover_ctrl: np.ndarray  # (4,) the controls that balance gravity at level attitude
    hover_act: np.ndarray  # (na,) actuator activations at hover (empty without actuator dynamics)

    @property
    def timestep_s(self) -> float:
        """The MJCF's physics timestep in seconds."""
        return float(self.mj_model.opt.timestep)

    @property
    def hover_thrust_n(self) -> float:
        """Per-rotor share of the weight (N), for either layout."""
        return self.mass_kg * 9.81 / 4.0

    @property
    def max_thrust_n(self) -> float:
        """Largest total thrust (N) the actuators can produce at level attitude."""
        return float(np.sum(np.maximum(self.allocation[0], 0.0) * self.ctrl_range[:, 1]))


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str, path: str, what: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise ModelError(f"MJCF {path}: no {what} named '{name}' (the flight stack needs it)")
    return index


PACKAGE_MJCF = "mjcf"  # the MJCF files ship as package data uavjax/mjcf/ (pyproject maps it to the top-level mjcf/)
CHECKOUT_ROOT = pathlib.Path(__file__).resolve().parents[2]  # a source checkout, where uavjax/mjcf/ is not built
RUN_MJCF = "model.xml"  # a run directory's copy of the MJCF it was trained on


def packaged_mjcf_dir() -> pathlib.Path:
    """The folder of the MJCF files that ship with uavjax (installed package data, else the checkout's mjcf/)."""
    installed = pathlib.Path(str(importlib.resources.files("uavjax").joinpath(PACKAGE_MJCF)))
    return installed if installed.is_dir() else CHECKOUT_ROOT / "mjcf"


def resolve_mjcf(path: str | pathlib.Path) -> pathlib.Path:
    """An MJCF path: absolute as given; relative in the working directory, else among the packaged files."""
    path = pathlib.Path(path)
    if path.is_absolute() or path.is_file():
        return path
    parts = path.parts[1:] if path.parts and path.parts[0] == "mjcf" else path.parts  # "mjcf/quadrotor.xml"
    packaged = packaged_mjcf_dir().joinpath(*parts) if parts else path
    return packaged if packaged.is_file() else path


def file_sha256(path: str | pathlib.Path | None) -> str:
    """sha256 hex digest of a file's bytes ("" for no path or a file that cannot be read)."""
    if not path:
        return ""
    try:
        return hashlib.sha256(pathlib.Path(path).read_bytes()).hexdigest()
    except OSError:
        return ""


def copy_mjcf_into(run_dir: str | pathlib.Path, path: str | pathlib.Path) -> pathlib.Path | None:
    """Copies the MJCF to run_dir/model.xml so the run is self-contained; None if the copy cannot stand alone.

    An MJCF that loads other files by relative path (meshes, <include>) does not load from the copy;
    such a run keeps referring to the original path.
    """
    source, target = resolve_mjcf(path), pathlib.Path(run_dir) / RUN_MJCF
    if not source.is_file():
        raise ModelError(f"MJCF file not found: {source}")
    staged = target.with_name(f".{RUN_MJCF}.partial")
    shutil.copyfile(source, staged)
    try:
        mujoco.MjModel.from_xml_path(str(staged))
    except ValueError:
        staged.unlink()
        return None
    staged.replace(target)
    return target


def run_mjcf(run_dir: str | pathlib.Path, path: str | pathlib.Path) -> str:
    """The MJCF a run's consumers load: its copy run_dir/model.xml (absolute), else the saved path (older runs)."""
    copy = pathlib.Path(run_dir) / RUN_MJCF
    return str(copy.resolve()) if copy.is_file() else str(path)


def _quat_matrix(quat: np.ndarray) -> np.ndarray:
    matrix = np.zeros(9)
    mujoco.mju_quat2Mat(matrix, np.asarray(quat, np.float64))
    return matrix.reshape(3, 3)


def _actuator_wrench(model: mujoco.MjModel, actuator: int, body_id: int, name: str) -> tuple[np.ndarray, np.ndarray]:
    """(force, torque about the centre of mass), body frame, per unit control of one actuator."""
    label = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, actuator) or f"#{actuator}"
    if model.actuator_trntype[actuator] != mujoco.mjtTrn.mjTRN_SITE:
        raise ModelError(f"MJCF {name}: actuator '{label}' does not act on a site ({LAYOUT_HELP})")
    site = int(model.actuator_trnid[actuator, 0])
    if model.site_bodyid[site] != body_id:
        raise ModelError(f"MJCF {name}: actuator '{label}' acts on a site outside body '{BODY}'")
    if not model.actuator_ctrllimited[actuator]:
        raise ModelError(f"MJCF {name}: actuator '{label}' needs a ctrlrange (thrust or moment limits)")
    if int(model.actuator_dyntype[actuator]) not in (int(mujoco.mjtDyn.mjDYN_NONE), *_FILTERS):
        raise ModelError(f"MJCF {name}: actuator '{label}' has dynamics other than a first-order filter")
    if model.actuator_gaintype[actuator] != mujoco.mjtGain.mjGAIN_FIXED or \
            model.actuator_biastype[actuator] != mujoco.mjtBias.mjBIAS_NONE:
        raise ModelError(f"MJCF {name}: actuator '{label}' must be a plain motor (fixed gain, no bias)")
    gain = float(model.actuator_gainprm[actuator, 0])
    gear = model.actuator_gear[actuator] * gain
    rotation = _quat_matrix(model.site_quat[site])
    arm = model.site_pos[site] - model.body_ipos[body_id]
    force = rotation @ gear[:3]
    torque = rotation @ gear[3:] + np.cross(arm, force)
    return force, torque


def allocation_is_singular(allocation: np.ndarray, tolerance: float = 1e-9) -> bool:
    """True if the (4, 4) allocation cannot make independent thrust, roll, pitch and yaw, at any scale.

    Rows (thrust in N, torques in N m) and columns (one actuator each, any gear) are scaled to unit
    largest entry first, so a Crazyflie 2's 1e-5 N m moment gears count as well as unit gears: only the
    geometry (directions, spin signs) decides, through the reciprocal condition number.
    """
    scaled = np.asarray(allocation, np.float64)
    for axis in (1, 0):
        peak = np.abs(scaled).max(axis=axis, keepdims=True)
        if np.any(peak == 0):
            return True  # a wrench component no actuator makes, or an actuator that makes nothing
        scaled = scaled / peak
    singular_values = np.linalg.svd(scaled, compute_uv=False)
    return bool(singular_values[-1] < tolerance * singular_values[0])


def _layout(model: mujoco.MjModel, body_id: int, name: str) -> tuple[str, np.ndarray]:
    """The actuator layout and its (4, 4) allocation, or a ModelError saying what is missing."""
    columns, thrust, moment, other = [], [], [], []
    for actuator in range(model.nu):
        force, torque = _actuator_wrench(model, actuator, body_id, name)
        label = mujoco.mj_id2name(model, mujoco.mjtObj.mjOBJ_ACTUATOR, actuator) or f"#{actuator}"
        scale = max(np.abs(force).max(), np.abs(torque).max(), 1e-12)
        if np.abs(force[:2]).max() < 1e-9 * scale and force[2] > 0:
            thrust.append(label)
        elif np.abs(force).max() < 1e-9 * scale and np.abs(torque).max() > 0:
            moment.append(label)
        else:
            other.append(label)
        columns.append(np.concatenate([force[2:], torque]))
    if model.nu == 4 and not other and len(thrust) == 4:
        layout = "rotors"
    elif model.nu == 4 and not other and len(thrust) == 1 and len(moment) == 3:
        layout = "wrench"
    else:
        found = (f"{len(thrust)} thrust ({', '.join(thrust) or '-'}), {len(moment)} moment ({', '.join(moment) or '-'}), "
                 f"{len(other)} other ({', '.join(other) or '-'})")
        raise ModelError(f"MJCF {name}: no rotor thrust actuators and no body-wrench actuators ({LAYOUT_HELP}); "
                         f"found {found}")
    allocation = np.stack(columns, axis=1)
    if allocation_is_singular(allocation):
        hint = (" (spin directions: diagonally opposite rotors need the same sign of gear[5])" if layout == "rotors"
                else " (the moment actuators must act about three different body axes)")
        raise ModelError(f"MJCF {name}: the {layout} actuators cannot produce independent thrust, roll, pitch and yaw"
                         + hint)
    return layout, allocation


def mujoco_message(error: BaseException) -> str:
    """MuJoCo's whole error message on one line (its parse errors put the line number and the problem on the
    second line, after "XML parse error N:")."""
    return " ".join(str(error).split())[:400] or "parse error"


def load_quadrotor(path: str | pathlib.Path, timestep_s: float | None = None) -> QuadrotorModel:
    """Loads and checks a quadrotor MJCF; timestep_s overrides the file's physics step."""
    path = resolve_mjcf(path)
    if not path.is_file():
        raise ModelError(f"MJCF file not found: {path}")
    try:
        mj_model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as error:
        raise ModelError(f"MJCF {path}: {mujoco_message(error)}") from None
    if timestep_s is not None:
        mj_model.opt.timestep = timestep_s
    name = str(path)
    body_id = _id(mj_model, mujoco.mjtObj.mjOBJ_BODY, BODY, name, "body")
    if mj_model.body_jntnum[body_id] != 1 or mj_model.jnt_type[mj_model.body_jntadr[body_id]] != mujoco.mjtJoint.mjJNT_FREE:
        raise ModelError(f"MJCF {name}: body '{BODY}' must have exactly one free joint")
    if mj_model.nq != 7:
        raise ModelError(f"MJCF {name}: expected only the quadrotor's free joint (nq=7), got nq={mj_model.nq}")
    target_body = _id(mj_model, mujoco.mjtObj.mjOBJ_BODY, TARGET_BODY, name, "body")
    target_mocap_id = int(mj_model.body_mocapid[target_body])
    if target_mocap_id < 0:
        raise ModelError(f"MJCF {name}: body '{TARGET_BODY}' must be a mocap body")
    camera_site_id = _id(mj_model, mujoco.mjtObj.mjOBJ_SITE, CAMERA_SITE, name, "site")
    if mj_model.site_bodyid[camera_site_id] != body_id:
        raise ModelError(f"MJCF {name}: site '{CAMERA_SITE}' must be on body '{BODY}'")

    layout, allocation = _layout(mj_model, body_id, name)
    mixer = np.linalg.inv(allocation)
    mass = float(mj_model.body_mass[body_id])
    ctrl_range = mj_model.actuator_ctrlrange[:4].copy()
    hover_ctrl = mixer @ np.array([mass * 9.81, 0.0, 0.0, 0.0])
    if np.any(hover_ctrl < ctrl_range[:, 0] - 1e-9) or np.any(hover_ctrl > ctrl_range[:, 1] + 1e-9):
        raise ModelError(f"MJCF {name}: cannot hover within the actuators' ctrlrange (hover needs ctrl "
                         f"{np.round(hover_ctrl, 6).tolist()}, ctrlrange {ctrl_range.tolist()})")
    hover_act = np.zeros(mj_model.na)
    time_constants = np.zeros(4)
    for actuator in range(4):
        if int(mj_model.actuator_dyntype[actuator]) in _FILTERS:
            time_constants[actuator] = mj_model.actuator_dynprm[actuator, 0]
            hover_act[mj_model.actuator_actadr[actuator]] = hover_ctrl[actuator]
    sites = mj_model.actuator_trnid[:4, 0]
    rotors = layout == "rotors"
    return QuadrotorModel(
        path=name,
        mj_model=mj_model,
        body_id=body_id,
        target_mocap_id=target_mocap_id,
        camera_site_id=camera_site_id,
        layout=layout,
        mass_kg=mass,
        inertia_kg_m2=mj_model.body_inertia[body_id].copy(),
        inertia_axes=_quat_matrix(mj_model.body_iquat[body_id]),
        com_offset_m=mj_model.body_ipos[body_id].copy(),
        rotor_positions_m=(mj_model.site_pos[sites] - mj_model.body_ipos[body_id]) if rotors else np.zeros((0, 3)),
        yaw_torque_per_newton_m=allocation[3] / allocation[0] if rotors else np.zeros(0),
        ctrl_range=ctrl_range,
        motor_time_constant_s=time_constants,
        camera_offset_m=mj_model.site_pos[camera_site_id].copy(),
        allocation=allocation,
        mixer=mixer,
        hover_ctrl=hover_ctrl,
        hover_act=hover_act,
    )
