"""Bringing your own MJCF (docs/own_quadrotor.md): uavjax.sim.wrap on Menagerie-shaped models, then flight.

The two MJCFs below are stand-ins written for this test with the structure and the published
numbers of MuJoCo Menagerie's skydio_x2/x2.xml (four site motors, masses on geoms, centre of mass
off the body origin) and bitcraze_crazyflie_2/cf2.xml (one site, thrust + three moment motors with
negative gears, RK4, air); meshes are left out. The wrapped models must load, hover with the
controls Menagerie's own hover keyframes give (independent check of the mixer), and fly a velocity
step under the flight stack on the C engine (numpy, no compilation).
"""

import mujoco
import numpy as np
import pytest

import test_physics as phys
from uavjax.config import FlightStackConfig
from uavjax.control.flight_stack import actuator_controls, make_flight_stack_params, velocity_command
from uavjax.sim import wrap
from uavjax.sim.model import ModelError, load_quadrotor

X2_LIKE = """<mujoco model="x2 stand-in">
  <compiler autolimits="true"/>
  <option timestep="0.01" density="1.225" viscosity="1.8e-5"/>
  <default><default class="x2"><geom mass="0"/><motor ctrlrange="0 13"/></default></default>
  <worldbody>
    <light name="spotlight" mode="targetbodycom" target="x2" pos="0 -1 2"/>
    <body name="x2" pos="0 0 0.1" childclass="x2">
      <freejoint/>
      <geom type="box" size=".06 .027 .02" pos=".04 0 .02"/>
      <geom type="ellipsoid" size=".13 .13 .01" pos="-.14 -.18 .05" mass=".25"/>
      <geom type="ellipsoid" size=".13 .13 .01" pos="-.14 .18 .05" mass=".25"/>
      <geom type="ellipsoid" size=".13 .13 .01" pos=".14 .18 .08" mass=".25"/>
      <geom type="ellipsoid" size=".13 .13 .01" pos=".14 -.18 .08" mass=".25"/>
      <geom size=".16 .04 .02" pos="0 0 0.02" type="ellipsoid" mass=".325"/>
      <site name="thrust1" pos="-.14 -.18 .05"/>
      <site name="thrust2" pos="-.14 .18 .05"/>
      <site name="thrust3" pos=".14 .18 .08"/>
      <site name="thrust4" pos=".14 -.18 .08"/>
    </body>
  </worldbody>
  <actuator>
    <motor class="x2" name="thrust1" site="thrust1" gear="0 0 1 0 0 -.0201"/>
    <motor class="x2" name="thrust2" site="thrust2" gear="0 0 1 0 0 .0201"/>
    <motor class="x2" name="thrust3" site="thrust3" gear="0 0 1 0 0 .0201"/>
    <motor class="x2" name="thrust4" site="thrust4" gear="0 0 1 0 0 -.0201"/>
  </actuator>
</mujoco>"""

CF2_LIKE = """<mujoco model="cf2 stand-in">
  <option integrator="RK4" density="1.225" viscosity="1.8e-5"/>
  <compiler inertiafromgeom="false" autolimits="true"/>
  <worldbody>
    <body name="cf2" pos="0 0 0.1">
      <freejoint/>
      <inertial pos="0 0 0" mass="0.027" diaginertia="2.3951e-5 2.3951e-5 3.2347e-5"/>
      <geom type="box" size="0.04 0.04 0.01"/>
      <site name="actuation" pos="0 0 0"/>
    </body>
  </worldbody>
  <actuator>
    <motor ctrlrange="0 0.35" gear="0 0 1 0 0 0" site="actuation" name="body_thrust"/>
    <motor ctrlrange="-0.00001 0.00001" gear="0 0 0 -1 0 0" site="actuation" name="x_moment"/>
    <motor ctrlrange="-0.00001 0.00001" gear="0 0 0 0 -1 0" site="actuation" name="y_moment"/>
    <motor ctrlrange="-0.00001 0.00001" gear="0 0 0 0 0 -1" site="actuation" name="z_moment"/>
  </actuator>
</mujoco>"""

# The other cf2.xml of Menagerie: moment gears -1e-5 and ctrlrange +-1 (the allocation test is scale-free).
CF2_SMALL_GEARS = (CF2_LIKE.replace('ctrlrange="-0.00001 0.00001"', 'ctrlrange="-1 1"')
                   .replace('gear="0 0 0 -1 0 0"', 'gear="0 0 0 -0.00001 0 0"')
                   .replace('gear="0 0 0 0 -1 0"', 'gear="0 0 0 0 -0.00001 0"')
                   .replace('gear="0 0 0 0 0 -1"', 'gear="0 0 0 0 0 -0.00001"'))

# The wrap commands of docs/own_quadrotor.md (besides the file names).
X2_ARGS = ["--camera-pos", "0.2", "0", "0.05", "--motor-lag", "0.03", "--no-fluid",
           "--gear", "thrust3=0,0,1,0,0,-0.0201", "--gear", "thrust4=0,0,1,0,0,0.0201"]
CF2_ARGS = ["--camera-pos", "0.02", "0", "0", "--motor-lag", "0.02", "--no-fluid", "--ctrlrange", "body_thrust=0,0.6",
            "--ctrlrange", "x_moment=-0.0095,0.0095", "--ctrlrange", "y_moment=-0.0095,0.0095",
            "--ctrlrange", "z_moment=-0.0017,0.0017"]
CF2_SMALL_GEARS_ARGS = CF2_ARGS[:9] + ["--ctrlrange", "x_moment=-950,950", "--ctrlrange", "y_moment=-950,950",
                                      "--ctrlrange", "z_moment=-170,170"]  # the same N m limits in 1e-5 N m units
MENAGERIE_HOVER_CTRL = {"x2": [3.2495625] * 4, "cf2": [0.26487, 0.0, 0.0, 0.0],  # their keyframes "hover"
                        "cf2_small_gears": [0.26487, 0.0, 0.0, 0.0]}


def _wrapped(tmp_path, name, text, args):
    source = tmp_path / f"{name}.xml"
    source.write_text(text)
    out = tmp_path / f"{name}_uavjax.xml"
    assert wrap.main([str(source), str(out), *args]) == 0
    return load_quadrotor(out, timestep_s=0.005)


def _fly(quad, command_yz, seconds=5.0):
    """Closed loop on the C engine from hover at (0, 0, 1.5); (qpos, centre-of-mass velocity) after each step.

    The velocity is differenced from MuJoCo's centre-of-mass position (data.xipos): the X2's centre
    of mass sits 5 cm above its body origin, whose velocity swings with every rotation.
    """
    flight = make_flight_stack_params(quad, FlightStackConfig())
    model, data = quad.mj_model, mujoco.MjData(quad.mj_model)
    data.qpos[:] = [0, 0, 1.5, 1, 0, 0, 0]
    data.act[:] = quad.hover_act
    mujoco.mj_forward(model, data)
    qpos, com = [], [data.xipos[quad.body_id].copy()]
    for _ in range(int(round(seconds / model.opt.timestep))):
        command = velocity_command(flight, data.qpos[:3], np.asarray(command_yz, float), np.zeros(()))
        data.ctrl[:] = actuator_controls(flight, data.qpos[3:7], data.qvel[:3], data.qvel[3:6], command)
        mujoco.mj_step(model, data)
        mujoco.mj_kinematics(model, data)
        qpos.append(data.qpos.copy())
        com.append(data.xipos[quad.body_id].copy())
    return np.array(qpos), np.diff(np.array(com), axis=0) / model.opt.timestep


def test_menagerie_x2_yaw_signs_are_refused_with_the_reason(tmp_path):
    """Menagerie's X2 (before its PR #220) spins same-side rotors alike: yaw is a multiple of roll."""
    source = tmp_path / "x2.xml"
    source.write_text(X2_LIKE)
    spec = wrap.wrap(mujoco.MjSpec.from_string(X2_LIKE))
    path = tmp_path / "x2_as_is.xml"
    path.write_text(spec.to_xml())
    with pytest.raises(ModelError, match="diagonally opposite rotors need the same sign of gear"):
        load_quadrotor(path)


@pytest.mark.parametrize("name,text,args,layout", [("x2", X2_LIKE, X2_ARGS, "rotors"),
                                                   ("cf2", CF2_LIKE, CF2_ARGS, "wrench"),
                                                   ("cf2_small_gears", CF2_SMALL_GEARS, CF2_SMALL_GEARS_ARGS, "wrench")])
def test_wrapped_menagerie_models_hover_and_fly_a_velocity_step(tmp_path, name, text, args, layout):
    quad = _wrapped(tmp_path, name, text, args)
    assert quad.layout == layout
    np.testing.assert_allclose(quad.hover_ctrl, MENAGERIE_HOVER_CTRL[name], atol=2e-6)
    qpos, qvel = _fly(quad, [0.0, 0.0], seconds=3.0)
    assert np.abs(qpos[:, :3] - [0, 0, 1.5]).max() < 0.01
    qpos, qvel = _fly(quad, [0.5, 0.0])
    phys.assert_step_response(qpos, qvel, 1, 0.5, quad.timestep_s)


def test_wrap_errors_are_one_line(tmp_path, capsys):
    source = tmp_path / "cf2.xml"
    source.write_text(CF2_LIKE)
    assert wrap.main([str(source), str(tmp_path / "out.xml"), "--ctrlrange", "nope=0,1"]) == 2
    error = capsys.readouterr().err.strip()
    assert "no actuator named 'nope'" in error and "\n" not in error
