"""The 2R arm rebuilt in the peer engines (Pinocchio, MuJoCo) from one ArmParams.

Bench-only: neither engine is a dependency of arm2r (bench/requirements.txt installs them).
Both models are built from the same :class:`arm2r.model.ArmParams` the arm2r core uses:

* two revolute joints about +z; joint 1 at the base origin, joint 2 at (l1, 0, 0) in link 1;
* link i: mass m_i, centre of mass at (r_i, 0, 0) in its own frame, rotational inertia about
  the COM with izz = I_i; ixx = tiny, iyy = I_i (a rod along x). Only izz enters the planar
  dynamics (the angular velocity is always along z and the principal axes stay aligned with
  it, so the gyroscopic term w x (I w) vanishes); iyy = izz is chosen because MuJoCo's compiler
  requires the triangle inequality ixx + iyy >= izz of a physical body;
* gravity (gx, gy, 0); no friction, damping, armature, contact or joint limits (arm2r's ``step``
  and ``forward_dynamics`` carry no limits either; friction is zero in the default ArmParams).
"""

from __future__ import annotations

import numpy as np

from arm2r.model import ArmParams

# ixx of a link (kg m^2): must be > 0 for MuJoCo, has no effect on motion in the plane.
TINY_INERTIA = 1e-9


def _check_frictionless(p: ArmParams) -> None:
    if any(v != 0.0 for v in (p.b1, p.b2, p.fc1, p.fc2)):
        raise ValueError('peer models are frictionless: use ArmParams with b = fc = 0')


# --------------------------------------------------------------------------- Pinocchio

def pinocchio_model(p: ArmParams):
    """(model, data, end_effector_frame_id) of the arm in Pinocchio, built programmatically."""
    import pinocchio as pin

    _check_frictionless(p)
    model = pin.Model()
    model.name = 'arm2r'
    joint1 = model.addJoint(0, pin.JointModelRZ(), pin.SE3.Identity(), 'joint1')
    model.appendBodyToJoint(joint1, _pin_inertia(p.m1, p.r1, p.I1), pin.SE3.Identity())
    joint2_placement = pin.SE3(np.eye(3), np.array([p.l1, 0.0, 0.0]))
    joint2 = model.addJoint(joint1, pin.JointModelRZ(), joint2_placement, 'joint2')
    model.appendBodyToJoint(joint2, _pin_inertia(p.m2, p.r2, p.I2), pin.SE3.Identity())
    tool = pin.SE3(np.eye(3), np.array([p.l2, 0.0, 0.0]))
    frame_id = model.addFrame(pin.Frame('end_effector', joint2, tool, pin.FrameType.OP_FRAME))
    # model.gravity is a spatial motion (linear, angular); only the linear part is gravity.
    gx, gy = p.gravity
    model.gravity = pin.Motion(np.array([gx, gy, 0.0]), np.zeros(3))
    return model, model.createData(), frame_id


def _pin_inertia(mass: float, com_x: float, izz: float):
    import pinocchio as pin

    inertia_at_com = np.diag([TINY_INERTIA, izz, izz])
    return pin.Inertia(mass, np.array([com_x, 0.0, 0.0]), inertia_at_com)


# --------------------------------------------------------------------------- MuJoCo

def mujoco_xml(p: ArmParams, timestep: float = 0.001) -> str:
    """MJCF of the arm: hinge joints about z, explicit inertials, RK4, no contacts."""
    _check_frictionless(p)
    gx, gy = p.gravity

    def inertial(mass: float, com_x: float, izz: float) -> str:
        return (f'<inertial pos="{com_x!r} 0 0" mass="{mass!r}" '
                f'diaginertia="{TINY_INERTIA!r} {izz!r} {izz!r}"/>')

    return f"""<mujoco model="arm2r">
  <compiler angle="radian" autolimits="false"/>
  <option timestep="{timestep!r}" integrator="RK4" gravity="{gx!r} {gy!r} 0">
    <flag contact="disable"/>
  </option>
  <default>
    <joint type="hinge" axis="0 0 1" damping="0" armature="0" frictionloss="0"
           limited="false"/>
    <geom contype="0" conaffinity="0"/>
  </default>
  <worldbody>
    <body name="link1" pos="0 0 0">
      <joint name="joint1"/>
      {inertial(p.m1, p.r1, p.I1)}
      <body name="link2" pos="{p.l1!r} 0 0">
        <joint name="joint2"/>
        {inertial(p.m2, p.r2, p.I2)}
      </body>
    </body>
  </worldbody>
</mujoco>
"""


def mujoco_model(p: ArmParams, timestep: float = 0.001):
    """(MjModel, MjData) of the arm; torques are applied through ``data.qfrc_applied``."""
    import mujoco

    model = mujoco.MjModel.from_xml_string(mujoco_xml(p, timestep))
    return model, mujoco.MjData(model)


def mujoco_rk4_step(model, data, q, qd, tau) -> tuple[np.ndarray, np.ndarray]:
    """One mj_step from (q, qd) with tau held: (q_next, qd_next). Resets time and state."""
    import mujoco

    data.time = 0.0
    data.qpos[:] = q
    data.qvel[:] = qd
    data.qacc_warmstart[:] = 0.0
    data.qfrc_applied[:] = tau
    mujoco.mj_step(model, data)
    return data.qpos.copy(), data.qvel.copy()


def mujoco_forward_dynamics(model, data, q, qd, tau) -> np.ndarray:
    """qdd from mj_forward (the acceleration MuJoCo integrates)."""
    import mujoco

    data.qpos[:] = q
    data.qvel[:] = qd
    data.qfrc_applied[:] = tau
    mujoco.mj_forward(model, data)
    return data.qacc.copy()
