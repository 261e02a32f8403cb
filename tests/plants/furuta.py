"""A plant from outside the package: a Furuta (rotary inverted) pendulum as a Drake ``MultibodyPlant``.

An arm turns in the horizontal plane about the world's z axis (angle φ, the one actuated joint, torque τ
[N·m]); at its tip a pendulum swings about the arm's own axis (angle α, 0 hanging down, π upright).
State x = (φ, α, φ̇, α̇). The model is a URDF string parsed here; the plant is continuous
(``time_step = 0``) and wrapped in a ``Diagram`` exporting the actuation (input 0) and the state
(output 0), the PlantSpec contract. Two modules: pendulum down (its reward Hessian is negative, so the
sign trick makes a pumping controller) and up (a balancing LQR). Only α counts for success: the arm
may stop at any angle.

Use it as ``mosaic-drake swingup --plant tests.plants.furuta:PLANT`` from the repository's root.
"""

import dataclasses

import numpy as np
from pydrake.multibody.parsing import Parser
from pydrake.multibody.plant import MultibodyPlant
from pydrake.systems.framework import DiagramBuilder

from mosaic_drake.plants import PlantSpec

# Arm: a 1 kg rod of length r along its x axis; pendulum: a 1 kg rod of length 2l hanging from the tip.
ARM_MASS, ARM_LENGTH = 1.0, 1.0  # kg, m
MASS, L = 1.0, 0.5  # kg, m: the pendulum's mass and pivot-to-centre-of-mass distance
I_ROD = MASS * (2 * L) ** 2 / 12  # kg·m², the pendulum about its centre of mass, across its axis
I_THIN = 1e-3  # kg·m², about a rod's own axis
DAMPING, GRAVITY = 0.01, 9.81  # N·m·s/rad at both joints, m/s²

URDF = f"""<?xml version="1.0"?>
<robot name="furuta">
  <link name="arm">
    <inertial><origin xyz="{ARM_LENGTH / 2} 0 0"/><mass value="{ARM_MASS}"/>
      <inertia ixx="{I_THIN}" ixy="0" ixz="0" iyy="{ARM_MASS * ARM_LENGTH ** 2 / 12}" iyz="0"
               izz="{ARM_MASS * ARM_LENGTH ** 2 / 12}"/></inertial>
  </link>
  <link name="pendulum">
    <inertial><origin xyz="0 0 {-L}"/><mass value="{MASS}"/>
      <inertia ixx="{I_ROD}" ixy="0" ixz="0" iyy="{I_ROD}" iyz="0" izz="{I_THIN}"/></inertial>
  </link>
  <joint name="arm_joint" type="continuous">
    <parent link="world"/><child link="arm"/><axis xyz="0 0 1"/><dynamics damping="{DAMPING}"/>
  </joint>
  <joint name="pendulum_joint" type="continuous">
    <parent link="arm"/><child link="pendulum"/><origin xyz="{ARM_LENGTH} 0 0"/><axis xyz="1 0 0"/>
    <dynamics damping="{DAMPING}"/>
  </joint>
  <transmission type="SimpleTransmission" name="arm_transmission">
    <actuator name="arm_motor"/><joint name="arm_joint"/><mechanicalReduction>1</mechanicalReduction>
  </transmission>
</robot>
"""


def AddFuruta(builder: DiagramBuilder, *, name: str = "furuta"):
    """Adds the Furuta pendulum: a Diagram with input 0 = arm torque [N·m], output 0 = state."""
    inner = DiagramBuilder()
    plant = inner.AddNamedSystem("plant", MultibodyPlant(time_step=0.0))
    Parser(plant).AddModelsFromString(URDF, "urdf")
    plant.Finalize()
    inner.ExportInput(plant.get_actuation_input_port(), "torque")
    inner.ExportOutput(plant.get_state_output_port(), "state")
    diagram = inner.Build()
    diagram.set_name(name)
    return builder.AddSystem(diagram)


def furuta_derivative(X, U):
    """ẋ for states X (4, N) and torques U (1, N), trial axis last, elementwise (Lagrange's equations).

    M11 = J + m r² + I_z + a sin²α, M12 = m r l cos α, M22 = m l² + I_x, with J the arm's inertia about
    the z axis and a = m l² + I_y − I_z; C·q̇ = (2a sin α cos α φ̇ α̇ − m r l sin α α̇², −a sin α cos α φ̇²).
    """
    phid, al, ald = X[2], X[1], X[3]
    s, c = np.sin(al), np.cos(al)
    J = ARM_MASS * ARM_LENGTH ** 2 / 3
    a = MASS * L * L + I_ROD - I_THIN
    m11 = J + MASS * ARM_LENGTH ** 2 + I_THIN + a * s * s
    m12 = MASS * ARM_LENGTH * L * c
    m22 = MASS * L * L + I_ROD
    r1 = U[0] - DAMPING * phid - 2 * a * s * c * phid * ald + MASS * ARM_LENGTH * L * s * ald * ald
    r2 = -DAMPING * ald + a * s * c * phid * phid - MASS * GRAVITY * L * s
    det = m11 * m22 - m12 * m12
    return np.stack([phid, ald, (m22 * r1 - m12 * r2) / det, (m11 * r2 - m12 * r1) / det])


def furuta_reward_model(x, q_arm: float = 0.002):
    """Q = −∇²r for r = −½·m·l·cos α − ½·q_arm·φ² (the paper's Eq. 19 shape plus a small arm weight)."""
    return np.diag([q_arm, -0.5 * MASS * L * np.cos(x[1]), 0.0, 0.0])


POINTS = np.array([[0.0, 0.0, 0.0, 0.0], [0.0, np.pi, 0.0, 0.0]])

PLANT = PlantSpec(
    name="furuta",
    add=AddFuruta,
    configure=lambda plant, context: None,  # the URDF's values are the plant's defaults
    state_names=("phi", "alpha", "phidot", "alphadot"),
    state_symbols=("φ", "α", "φ̇", "α̇"),
    angle_indices=(0, 1),
    operating_points=POINTS,
    reward_models=np.array([furuta_reward_model(x) for x in POINTS]),
    goal=POINTS[1],
    default_initial_state=(0.0, np.pi / 6, 0.0, 0.0),
    module_names=("down", "up"),
    default_R=0.0006,  # with q_arm = 0.002: swings up from α = π/6 and π/12 alike
    teacher_cost=0.0004,
    success_positions=(1,),
    receptive_field=(1.0, 1.0, 4.0, 4.0),  # [rad, rad, rad/s, rad/s], for ``learn``; a guess
    height=lambda x: -L * np.cos(np.asarray(x)[:, 1]),
    top=L,
    derivative=furuta_derivative,
)

#: The same pendulum with a five times heavier arm weight in its reward models: at its teacher's R some
#: seeded candidates diverge (the state leaves the limit) before one swings up (the sweep's tests).
DIVERGING = dataclasses.replace(
    PLANT, name="furuta-diverging", teacher_cost=0.0006,
    reward_models=np.array([furuta_reward_model(x, q_arm=0.01) for x in POINTS]))
