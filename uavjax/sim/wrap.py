"""`python -m uavjax.sim.wrap IN.xml OUT.xml`: make any quadrotor MJCF (e.g. MuJoCo Menagerie's) a uavjax plant.

Edits a copy of the model with MuJoCo's model editor (mujoco.MjSpec) and writes it as MJCF; the
original file is not touched. What it adds or changes (docs/own_quadrotor.md explains each):

- the free-joint body is renamed 'quadrotor' (references to it from lights/cameras follow);
- a site 'camera' on that body at --camera-pos (optical axis = body x), unless one exists;
- a mocap body 'target' (a small visual sphere) in the world, unless one exists;
- a world camera 'chase' following the vehicle (the evaluation's video renders it), unless one exists;
- contacts off (uavjax ends an episode on leaving the flight volume instead; MJX contacts are slow);
- with --no-fluid, the medium's density and viscosity set to 0 (Menagerie models fly in air);
- with --motor-lag S, a first-order lag (dyntype filterexact, time constant S) on all four actuators;
- with --ctrlrange NAME=LOW,HIGH (repeatable), new control limits for an actuator;
- with --gear NAME=G1,...,G6 (repeatable), a new gear vector for an actuator (e.g. a spin direction).

Write OUT.xml into the same folder as IN.xml: mesh and texture paths stay relative to it. OUT must
differ from IN. The result is written to a temporary file beside OUT, loaded and checked with
uavjax.sim.model.load_quadrotor, and only then renamed to OUT: a refused model writes nothing.
"""

from __future__ import annotations

import argparse
import math
import os
import pathlib
import sys

import mujoco

from uavjax import cli
from uavjax.sim.model import BODY, CAMERA_SITE, CHASE_CAMERA, TARGET_BODY, ModelError, load_quadrotor, mujoco_message


def _free_body(spec: mujoco.MjSpec):
    bodies = [b for b in spec.worldbody.bodies if any(j.type == mujoco.mjtJoint.mjJNT_FREE for j in b.joints)]
    if len(bodies) != 1:
        raise ModelError(f"MJCF {spec.modelfiledir}: expected one body with a free joint, found {len(bodies)}")
    return bodies[0]


def wrap(spec: mujoco.MjSpec, camera_pos=(0.1, 0.0, 0.0), motor_lag_s: float = 0.0, ctrlranges=None,
         fluid: bool = True, gears=None) -> mujoco.MjSpec:
    """Adds what uavjax needs to a quadrotor model spec (in place) and returns it."""
    body = _free_body(spec)
    old_name, body.name = body.name, BODY
    for item in list(spec.lights) + list(spec.cameras):
        if item.targetbody == old_name:
            item.targetbody = BODY
    if not any(site.name == CAMERA_SITE for site in body.sites):
        body.add_site(name=CAMERA_SITE, pos=list(camera_pos), size=[0.01, 0.01, 0.01], rgba=[0.1, 0.6, 1.0, 1.0])
    if not any(b.name == TARGET_BODY for b in spec.worldbody.bodies):
        target = spec.worldbody.add_body(name=TARGET_BODY, mocap=True, pos=[2.0, 0.0, 1.5])
        target.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[0.05, 0.0, 0.0], rgba=[1.0, 0.8, 0.0, 1.0],
                        contype=0, conaffinity=0, mass=0.0)
    if not any(c.name == CHASE_CAMERA for c in spec.cameras):
        spec.worldbody.add_camera(name=CHASE_CAMERA, mode=mujoco.mjtCamLight.mjCAMLIGHT_TARGETBODY, targetbody=BODY,
                                  pos=[-1.5, -2.5, 2.2])
    spec.option.disableflags |= int(mujoco.mjtDisableBit.mjDSBL_CONTACT)
    if not fluid:
        spec.option.density, spec.option.viscosity = 0.0, 0.0
    by_name = {a.name: a for a in spec.actuators}
    for option, changes in (("--ctrlrange", ctrlranges or {}), ("--gear", gears or {})):
        for name in changes:
            if name not in by_name:
                raise ModelError(f"{option}: no actuator named '{name}' (actuators: {', '.join(by_name)})")
    for name, (low, high) in (ctrlranges or {}).items():
        by_name[name].ctrlrange = [low, high]
        by_name[name].ctrllimited = mujoco.mjtLimited.mjLIMITED_TRUE
    for name, gear in (gears or {}).items():
        by_name[name].gear = list(gear)
    if motor_lag_s > 0:
        for actuator in spec.actuators:
            actuator.dyntype = mujoco.mjtDyn.mjDYN_FILTEREXACT
            actuator.dynprm = [motor_lag_s] + [0.0] * 9
    return spec


def _named_values(count: int):
    """argparse type for NAME=V1,...,V<count> (finite numbers)."""

    def parse(text: str) -> tuple[str, tuple[float, ...]]:
        try:
            name, values = text.split("=")
            numbers = tuple(float(v) for v in values.split(","))
        except ValueError:
            numbers = ()
        if len(numbers) != count:
            raise argparse.ArgumentTypeError(f"expected NAME= and {count} comma-separated numbers, got {text!r}")
        return name, numbers

    return parse


def check_flags(camera_pos, motor_lag_s: float, ctrlranges, gears) -> None:
    """Refuses non-finite or out-of-range numeric flags in one line (argparse only checks that they parse)."""
    if not all(math.isfinite(v) and abs(v) <= 10.0 for v in camera_pos):
        raise ModelError(f"--camera-pos must be 3 finite offsets within 10 m of the body origin, got {list(camera_pos)}")
    if not (math.isfinite(motor_lag_s) and 0.0 <= motor_lag_s <= 10.0):
        raise ModelError(f"--motor-lag must be a time constant in [0, 10] s (0 = no lag), got {motor_lag_s}")
    for name, (low, high) in ctrlranges:
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ModelError(f"--ctrlrange {name}={low:g},{high:g}: need finite LOW < HIGH")
    for name, gear in gears:
        if not all(math.isfinite(g) for g in gear) or not any(gear):
            raise ModelError(f"--gear {name}={','.join(f'{g:g}' for g in gear)}: need 6 finite numbers, not all 0")


def check_paths(source: pathlib.Path, out: pathlib.Path) -> None:
    """Refuses an OUT that is the source file itself (or a directory) before anything is written."""
    if not source.is_file():
        raise ModelError(f"MJCF file not found: {source}")
    if out.resolve() == source.resolve() or (out.exists() and os.path.samefile(out, source)):
        raise ModelError(f"OUT {out} is the source file {source}: write the wrapped model to a new file "
                         "(the source is never modified)")
    if out.is_dir():
        raise ModelError(f"OUT {out} is a directory; give a file name such as {out / 'wrapped.xml'}")
    cli.writable_file(out, "OUT")  # its folder exists or can be made: named here, not the temporary file later


def write_checked(spec: mujoco.MjSpec, out: pathlib.Path):
    """Writes the spec's MJCF next to OUT, loads and checks it, then renames it to OUT (all or nothing)."""
    temporary = out.with_name(f".{out.stem}.{os.getpid()}.tmp{out.suffix or '.xml'}")
    out.parent.mkdir(parents=True, exist_ok=True)
    try:
        temporary.write_text(spec.to_xml())
        try:
            quad = load_quadrotor(temporary)
        except ModelError as error:  # name OUT, not the temporary file, in the message
            raise ModelError(str(error).replace(str(temporary), f"{out} (not written)")) from None
        os.replace(temporary, out)
    finally:
        temporary.unlink(missing_ok=True)
    return quad


def main(argv=None) -> int:
    """CLI entry point."""
    parser = cli.Parser("python -m uavjax.sim.wrap", __doc__)
    parser.add_argument("source", help="quadrotor MJCF to start from")
    parser.add_argument("out", help="MJCF to write (same folder as the source)")
    parser.add_argument("--camera-pos", type=float, nargs=3, default=(0.1, 0.0, 0.0), metavar=("X", "Y", "Z"),
                        help="camera site in the body frame, m (default 0.1 0 0)")
    parser.add_argument("--motor-lag", type=float, default=0.0, metavar="S",
                        help="first-order actuator lag, s (0 = none)")
    parser.add_argument("--ctrlrange", type=_named_values(2), action="append", default=[], metavar="NAME=LOW,HIGH")
    parser.add_argument("--gear", type=_named_values(6), action="append", default=[], metavar="NAME=G1,...,G6")
    parser.add_argument("--no-fluid", action="store_true", help="zero the medium's density and viscosity")
    return cli.run(parser, _wrap_cli, argv)


def _wrap_cli(args) -> int:
    """The CLI's work on parsed arguments (ModelError is a ValueError: one line, cli.BAD_INPUT)."""
    source, out = pathlib.Path(args.source), pathlib.Path(args.out)
    check_paths(source, out)
    check_flags(args.camera_pos, args.motor_lag, args.ctrlrange, args.gear)
    try:
        spec = mujoco.MjSpec.from_file(str(source))
    except ValueError as error:
        raise ModelError(f"MJCF {source}: {mujoco_message(error)}") from None
    wrap(spec, args.camera_pos, args.motor_lag, dict(args.ctrlrange), fluid=not args.no_fluid, gears=dict(args.gear))
    try:
        spec.compile()
    except ValueError as error:  # e.g. a NaN mass: MuJoCo's message, with the file it came from
        raise ModelError(f"MJCF {source}: {mujoco_message(error)}") from None
    quad = write_checked(spec, out)
    print(f"wrote {args.out}: layout {quad.layout}, mass {quad.mass_kg:.4g} kg, hover ctrl "
          f"{[round(float(c), 6) for c in quad.hover_ctrl]}, max thrust {quad.max_thrust_n:.3g} N")
    print(f"train on it: python -m uavjax.train --set env.mjcf_path={args.out}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
