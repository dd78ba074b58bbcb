"""Build the pouring task's MuJoCo model: the vx300s scene plus a cup, a glass and liquid.

The model is edited with :class:`mujoco.MjSpec` starting from the shipped
``assets.model_path("scene")`` (position servos) or ``("scene_torque")`` (torque motors),
so the arm itself is exactly the project's model. Added here:

* ``cup``: a free body, an open cylinder of radius :data:`CUP_RADIUS` (outer) and height
  :data:`CUP_HEIGHT` whose wall is a ring of :data:`N_WALL` overlapping boxes on a disc
  bottom. Its outer diameter (0.054 m) fits the gripper's pad gap (0.026..0.098 m).
* ``glass``: a wider, heavier free body built the same way (the pour target).
* ``liquid_0 .. liquid_{n-1}``: spheres on three world-axis slide joints of radius :data:`PARTICLE_RADIUS`. They are
  frictionless (``condim=1``, and ``priority=1`` so that this wins in every contact they
  take part in): they flow off each other like a granular liquid and each of their
  contacts costs one constraint row instead of three or more.

Frames: every body's origin is at the centre of its bottom face, +z along its axis.
Units: metres, kilograms, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from assets import model_path

__all__ = [
    "CUP_RADIUS",
    "CUP_INNER_RADIUS",
    "CUP_HEIGHT",
    "GLASS_RADIUS",
    "GLASS_INNER_RADIUS",
    "GLASS_HEIGHT",
    "PARTICLE_RADIUS",
    "N_WALL",
    "SceneParams",
    "build_spec",
    "build_model",
]

N_WALL = 16  # boxes per container wall
CUP_RADIUS = 0.027  # outer radius of the cup wall, m
CUP_WALL = 0.004  # wall thickness, m
CUP_INNER_RADIUS = CUP_RADIUS - CUP_WALL
CUP_HEIGHT = 0.085
CUP_BOTTOM = 0.006  # bottom plate thickness, m
CUP_MASS = 0.06  # kg (walls + bottom)

GLASS_RADIUS = 0.05
GLASS_WALL = 0.005
GLASS_INNER_RADIUS = GLASS_RADIUS - GLASS_WALL
GLASS_HEIGHT = 0.07
GLASS_BOTTOM = 0.012
GLASS_MASS = 0.4

PARTICLE_RADIUS = 0.0055
PARTICLE_MASS = 0.0015  # kg, about water's density for this volume x2 (keeps contacts stiff)


@dataclass(frozen=True)
class SceneParams:
    """Numerical settings of the task model (see :func:`build_spec`).

    Attributes:
        n_particles: number of liquid spheres (>= 1).
        torque: use the torque-motor arm (``scene_torque``) instead of the servos.
        timestep: physics step, s.
        iterations: constraint solver iterations (Newton); ``ls_iterations`` line-search.
            Fewer than MuJoCo's default 100 let the solver stop before the pad friction
            has converged, and a held cup then creeps out of the grasp.
        sleep: let MuJoCo put resting bodies to sleep. Off by default: a sleeping
            particle stays where it is when its cup is lifted away from under it (it is
            woken by new contacts, not by losing one), which breaks the pour.
    """

    n_particles: int = 16
    torque: bool = False
    timestep: float = 0.004
    iterations: int = 100
    ls_iterations: int = 50
    sleep: bool = False


def _add_container(
    world: mujoco.MjsBody,
    name: str,
    radius: float,
    wall: float,
    height: float,
    bottom: float,
    mass: float,
    rgba: tuple[float, float, float, float],
    friction: float,
    grippy: bool = False,
) -> mujoco.MjsBody:
    """An open cylinder as a free body: ``N_WALL`` boxes on a ring plus a disc bottom."""
    body = world.add_body(name=name)
    body.add_freejoint(name=f"{name}_free")
    # The cup's outside is gripped: a rubber-like torsional friction (m) so that a side
    # grasp resists the cup swinging about the finger axis (MuJoCo takes the larger
    # coefficient of the two geoms in contact).
    torsion = 0.05 if grippy else 0.005
    mid_r = radius - wall / 2
    # Tangential half-width a bit larger than the polygon's side so neighbours overlap
    # (no gaps for particles to leak through).
    half_w = mid_r * np.tan(np.pi / N_WALL) + wall / 2
    wall_area = N_WALL * 2 * half_w * wall * (height - bottom)
    bottom_area = np.pi * radius**2 * bottom
    density = mass / (wall_area + bottom_area)
    for k in range(N_WALL):
        a = 2 * np.pi * k / N_WALL
        body.add_geom(
            name=f"{name}_wall_{k}",
            type=mujoco.mjtGeom.mjGEOM_BOX,
            size=[wall / 2, half_w, (height - bottom) / 2],
            pos=[mid_r * np.cos(a), mid_r * np.sin(a), bottom + (height - bottom) / 2],
            quat=[np.cos(a / 2), 0, 0, np.sin(a / 2)],
            rgba=list(rgba),
            density=density,
            friction=[friction, torsion, 0.0001],
            # Walls skip the table (the bottom disc carries the container): saves
            # box-box tests without losing the arm, pads, particles or the other wall.
            contype=2,
            conaffinity=3,
        )
    body.add_geom(
        name=f"{name}_bottom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius, bottom / 2, 0],
        pos=[0, 0, bottom / 2],
        rgba=list(rgba),
        density=density,
        friction=[friction, 0.005, 0.0001],
    )
    return body


def build_spec(params: SceneParams = SceneParams()) -> mujoco.MjSpec:
    """The task model as an editable spec (arm scene + cup + glass + liquid).

    The free bodies are placed at a neutral pose here; the env sets their poses at reset.
    """
    if not isinstance(params.n_particles, (int, np.integer)) or params.n_particles < 1:
        raise ValueError(f"n_particles must be a positive integer, got {params.n_particles!r}")
    path = model_path("scene_torque" if params.torque else "scene")
    spec = mujoco.MjSpec.from_file(str(path))
    spec.option.timestep = params.timestep
    spec.option.iterations = params.iterations
    spec.option.ls_iterations = params.ls_iterations
    if params.sleep:
        spec.option.enableflags |= mujoco.mjtEnableBit.mjENBL_SLEEP
    world = spec.worldbody
    # Table top: type bit 4 (so container walls, type 2 / affinity 3, never test against
    # it), affinity 1|4 so the arm, container bottoms and particles still hit it.
    spec.geom("table_top").contype = 4
    spec.geom("table_top").conaffinity = 5

    cup = _add_container(
        world, "cup", CUP_RADIUS, CUP_WALL, CUP_HEIGHT, CUP_BOTTOM, CUP_MASS,
        (0.85, 0.85, 0.9, 1.0), friction=1.5, grippy=True,
    )
    cup.pos = [0.35, -0.15, 0.0]
    glass = _add_container(
        world, "glass", GLASS_RADIUS, GLASS_WALL, GLASS_HEIGHT, GLASS_BOTTOM, GLASS_MASS,
        (0.6, 0.8, 0.9, 0.45), friction=0.8,
    )
    glass.pos = [0.35, 0.15, 0.0]
    cup.add_site(name="cup_mouth", pos=[0, 0, CUP_HEIGHT], size=[0.004, 0, 0], group=4)
    glass.add_site(name="glass_mouth", pos=[0, 0, GLASS_HEIGHT], size=[0.004, 0, 0], group=4)

    for i in range(int(params.n_particles)):
        p = world.add_body(name=f"liquid_{i}", pos=[0.0, 0.0, 0.0])
        # Translation only: frictionless spheres feel no torque, so three slide joints
        # (qpos = world position) carry the same motion as a free joint with half the
        # degrees of freedom, which roughly halves the constraint solver's work.
        for ax, vec in zip("xyz", np.eye(3)):
            p.add_joint(name=f"liquid_{i}_{ax}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=vec)
        p.add_geom(
            name=f"liquid_{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[PARTICLE_RADIUS, 0, 0],
            mass=PARTICLE_MASS,
            condim=1,
            priority=1,
            solref=[0.01, 1.0],
            rgba=[0.15, 0.45, 0.95, 1.0],
        )
    return spec


def build_model(params: SceneParams = SceneParams()) -> mujoco.MjModel:
    """Compile :func:`build_spec` into an ``MjModel``."""
    return build_spec(params).compile()
