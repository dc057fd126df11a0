"""The quadrotor's static model: MJCF -> mujoco.MjModel -> mjx.Model, and every name lookup.

All names of bodies, sites, actuators and sensors that the rest of uavjax uses live here, and
the physical quantities the flight stack needs (mass, inertia, rotor geometry, thrust limits,
motor time constant) are read from the model, not typed twice.
"""

from __future__ import annotations

import dataclasses
import pathlib

import mujoco
import numpy as np

BODY = "quadrotor"
TARGET_BODY = "target"
ROTOR_SITES = ("rotor1", "rotor2", "rotor3", "rotor4")
CAMERA_SITE = "camera"
GYRO = "gyro"
ACCELEROMETER = "accelerometer"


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
    mass_kg: float
    inertia_kg_m2: np.ndarray  # (3,) principal moments, body axes
    rotor_positions_m: np.ndarray  # (4, 3) in the body frame
    yaw_torque_per_newton_m: np.ndarray  # (4,) gear[5] of each rotor actuator
    max_thrust_n: np.ndarray  # (4,)
    motor_time_constant_s: np.ndarray  # (4,)
    camera_offset_m: np.ndarray  # (3,) camera site in the body frame
    allocation: np.ndarray  # (4, 4): [collective thrust, roll, pitch, yaw torque] = allocation @ rotor thrusts
    mixer: np.ndarray  # (4, 4): inverse of allocation

    @property
    def timestep_s(self) -> float:
        """The MJCF's physics timestep in seconds."""
        return float(self.mj_model.opt.timestep)

    @property
    def hover_thrust_n(self) -> float:
        """Per-rotor thrust that balances gravity."""
        return self.mass_kg * 9.81 / 4.0


def _id(model: mujoco.MjModel, kind: mujoco.mjtObj, name: str, path: str, what: str) -> int:
    index = mujoco.mj_name2id(model, kind, name)
    if index < 0:
        raise ModelError(f"MJCF {path}: no {what} named '{name}' (the flight stack needs it)")
    return index


PROJECT_ROOT = pathlib.Path(__file__).resolve().parents[2]


def resolve_mjcf_path(path: str | pathlib.Path) -> pathlib.Path:
    """A relative path is looked up in the working directory, then in the uavjax project root."""
    path = pathlib.Path(path)
    if path.is_absolute() or path.is_file():
        return path
    return PROJECT_ROOT / path if (PROJECT_ROOT / path).is_file() else path


def load_quadrotor(path: str | pathlib.Path, timestep_s: float | None = None) -> QuadrotorModel:
    """Loads and checks a quadrotor MJCF; timestep_s overrides the file's physics step."""
    path = resolve_mjcf_path(path)
    if not path.is_file():
        raise ModelError(f"MJCF file not found: {path}")
    try:
        mj_model = mujoco.MjModel.from_xml_path(str(path))
    except ValueError as error:
        first_line = str(error).strip().splitlines()[0] if str(error).strip() else "parse error"
        raise ModelError(f"MJCF {path}: {first_line}") from None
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
    _id(mj_model, mujoco.mjtObj.mjOBJ_SENSOR, GYRO, name, "sensor")
    _id(mj_model, mujoco.mjtObj.mjOBJ_SENSOR, ACCELEROMETER, name, "sensor")

    rotor_positions, yaw_coefficients, max_thrust, time_constants = [], [], [], []
    for actuator_index, site_name in enumerate(ROTOR_SITES):
        site_id = _id(mj_model, mujoco.mjtObj.mjOBJ_SITE, site_name, name, "site")
        matches = [
            a for a in range(mj_model.nu)
            if mj_model.actuator_trntype[a] == mujoco.mjtTrn.mjTRN_SITE and mj_model.actuator_trnid[a, 0] == site_id
        ]
        if len(matches) != 1:
            raise ModelError(f"MJCF {name}: site '{site_name}' needs exactly one actuator, found {len(matches)}")
        actuator = matches[0]
        if actuator != actuator_index:
            raise ModelError(f"MJCF {name}: actuator {actuator} drives '{site_name}'; rotor actuators must be in order 1..4")
        gear = mj_model.actuator_gear[actuator]
        if not np.allclose(gear[:5], [0, 0, 1, 0, 0]):
            raise ModelError(f"MJCF {name}: actuator on '{site_name}' must have gear '0 0 1 0 0 k' (thrust along site z)")
        if not mj_model.actuator_ctrllimited[actuator]:
            raise ModelError(f"MJCF {name}: actuator on '{site_name}' needs a ctrlrange (thrust limits)")
        if not np.allclose(mj_model.site_quat[site_id], [1, 0, 0, 0]):
            raise ModelError(f"MJCF {name}: rotor site '{site_name}' must be aligned with the body (thrust along body z)")
        rotor_positions.append(mj_model.site_pos[site_id].copy())
        yaw_coefficients.append(float(gear[5]))
        max_thrust.append(float(mj_model.actuator_ctrlrange[actuator, 1]))
        if int(mj_model.actuator_dyntype[actuator]) in (int(mujoco.mjtDyn.mjDYN_FILTER), int(mujoco.mjtDyn.mjDYN_FILTEREXACT)):
            time_constants.append(float(mj_model.actuator_dynprm[actuator, 0]))
        else:
            time_constants.append(0.0)
    if mj_model.nu != 4:
        raise ModelError(f"MJCF {name}: expected 4 rotor actuators, got {mj_model.nu}")

    rotor_positions = np.asarray(rotor_positions)
    yaw_coefficients = np.asarray(yaw_coefficients)
    allocation = np.stack([
        np.ones(4),
        rotor_positions[:, 1],  # roll torque from thrust at +y
        -rotor_positions[:, 0],  # pitch torque from thrust at +x
        yaw_coefficients,
    ])
    if abs(np.linalg.det(allocation)) < 1e-9:
        raise ModelError(f"MJCF {name}: rotor layout cannot produce independent thrust, roll, pitch and yaw")
    return QuadrotorModel(
        path=name,
        mj_model=mj_model,
        body_id=body_id,
        target_mocap_id=target_mocap_id,
        camera_site_id=camera_site_id,
        mass_kg=float(mj_model.body_mass[body_id]),
        inertia_kg_m2=mj_model.body_inertia[body_id].copy(),
        rotor_positions_m=rotor_positions,
        yaw_torque_per_newton_m=yaw_coefficients,
        max_thrust_n=np.asarray(max_thrust),
        motor_time_constant_s=np.asarray(time_constants),
        camera_offset_m=mj_model.site_pos[camera_site_id].copy(),
        allocation=allocation,
        mixer=np.linalg.inv(allocation),
    )
