"""Build the pouring task's MuJoCo model: the vx300s scene plus a cup, a glass and liquid.

The model is edited with :class:`mujoco.MjSpec` starting from the shipped
``assets.model_path("scene")`` (position servos) or ``("scene_torque")`` (torque motors),
so the arm itself is exactly the project's model. Added here:

* ``cup``: a free body, an open cylinder of radius :data:`CUP_RADIUS` (outer) and height
  :data:`CUP_HEIGHT` whose wall is a ring of :data:`N_WALL` overlapping boxes on a disc
  bottom. Its outer diameter (0.054 m) fits the gripper's pad gap (0.026..0.098 m).
* ``glass``: a wider, heavier free body built the same way (the pour target).
* ``liquid_0 .. liquid_{n-1}``: the liquid, ``n_particles`` spheres on three world-axis
  slide joints that stand for ``liquid_ml`` millilitres of water: their total mass is that
  water's mass, and their radius (:func:`particle_radius`) is chosen so that, settled in
  the upright cup, they fill it to the height that volume of water would (within 15 %,
  tested). They are frictionless (``condim=1``, and ``priority=1`` so that this wins in
  every contact they take part in): they flow off each other like a granular liquid, and
  each of their contacts costs one constraint row instead of three or more. They collide
  with each other, the containers, the table and the arm.

Frames: every body's origin is at the centre of its bottom face, +z along its axis.
Units: metres, kilograms, seconds.
"""

from __future__ import annotations

from dataclasses import dataclass

import mujoco
import numpy as np

from assets import model_path

__all__ = [
    "DATA_COUNTS",
    "data_counts",
    "CUP_RADIUS",
    "CUP_INNER_RADIUS",
    "CUP_HEIGHT",
    "GRASP_HEIGHT",
    "GLASS_RADIUS",
    "GLASS_INNER_RADIUS",
    "GLASS_HEIGHT",
    "N_WALL",
    "CUP_INNER_VOLUME_ML",
    "MAX_FILL",
    "PACKING",
    "WATER_DENSITY",
    "particle_radius",
    "Liquid",
    "liquid",
    "fill_volume_ml",
    "check_liquid",
    "SceneParams",
    "build_spec",
    "build_model",
]

N_WALL = 16  # boxes per container wall
PARTICLE_PREFIX = "liquid_"  # the liquid spheres' body and geom names: liquid_0, liquid_1, ...
CUP_RADIUS = 0.027  # outer radius of the cup wall, m
CUP_WALL = 0.004  # wall thickness, m
CUP_INNER_RADIUS = CUP_RADIUS - CUP_WALL
CUP_HEIGHT = 0.085
CUP_BOTTOM = 0.006  # bottom plate thickness, m
CUP_MASS = 0.06  # kg (walls + bottom)
GRASP_HEIGHT = 0.05  # the cup's grasp point above its bottom, m (where the pads centre; near the loaded COM)

GLASS_RADIUS = 0.05
GLASS_WALL = 0.005
GLASS_INNER_RADIUS = GLASS_RADIUS - GLASS_WALL
GLASS_HEIGHT = 0.07
GLASS_BOTTOM = 0.012
GLASS_MASS = 0.4

#: Inner volume of the cup (inner radius, bottom plate to rim), ml. About 131 ml.
CUP_INNER_VOLUME_ML = np.pi * CUP_INNER_RADIUS**2 * (CUP_HEIGHT - CUP_BOTTOM) * 1e6
MAX_FILL = 0.8  # the cup holds at most this fraction of its inner volume
WATER_DENSITY = 1000.0  # kg/m^3
#: Volume fraction of the settled pile that is sphere (randomly packed equal spheres in a
#: narrow cylinder; measured here for 50 spheres in this cup: the pile of 50 spheres of
#: this fraction's radius stands at the height of 100 ml of water, see ``fill_volume_ml``).
PACKING = 0.60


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
        n_particles, liquid_ml: the liquid: this many spheres for this many ml of water.
        sleep: let MuJoCo put resting bodies to sleep (on by default). A cup of liquid
            standing on the table is one constraint island; asleep it costs almost
            nothing, and a contact with it (the gripper, a random arm swing) wakes the
            whole island, so a lifted cup carries all its liquid (tested in
            ``tests/test_env.py``; with MuJoCo 3.x a sleeping particle could stay behind).
    """

    n_particles: int = 50
    liquid_ml: float = 100.0
    torque: bool = False
    timestep: float = 0.004
    iterations: int = 100
    ls_iterations: int = 50
    sleep: bool = True

    @property
    def particle_radius(self) -> float:
        """Radius of one liquid sphere, m (calibrated by :func:`liquid`)."""
        return liquid(self).radius

    @property
    def particle_mass(self) -> float:
        """Mass of one liquid sphere, kg: the water's mass shared out."""
        return WATER_DENSITY * self.liquid_ml * 1e-6 / self.n_particles


def particle_radius(n_particles: int, liquid_ml: float) -> float:
    """First guess of the sphere radius, m, for ``n_particles`` standing for ``liquid_ml``.

    The spheres' own volume is :data:`PACKING` times the volume of water they stand for
    (:func:`liquid` then corrects it by simulation).
    """
    return float((PACKING * liquid_ml * 1e-6 * 3.0 / (4.0 * np.pi * n_particles)) ** (1.0 / 3.0))


def check_liquid(n_particles: object, liquid_ml: object) -> None:
    """Refuse a particle count or liquid volume the cup cannot hold (``ValueError``)."""
    if not isinstance(n_particles, (int, np.integer)) or isinstance(n_particles, bool) or not 1 <= n_particles <= 200:
        raise ValueError(f"n_particles must be an integer in 1..200, got {n_particles!r}")
    vmax = MAX_FILL * CUP_INNER_VOLUME_ML
    if (
        not isinstance(liquid_ml, (int, float, np.integer, np.floating))
        or isinstance(liquid_ml, bool)
        or not np.isfinite(liquid_ml)
        or not 5.0 <= float(liquid_ml) <= vmax
    ):
        raise ValueError(
            f"liquid_ml must be a number in 5..{vmax:.1f} ml ({MAX_FILL:.0%} of the cup's "
            f"{CUP_INNER_VOLUME_ML:.1f} ml), got {liquid_ml!r}"
        )
    r = particle_radius(int(n_particles), float(liquid_ml))
    if 2.0 * r > CUP_INNER_RADIUS:
        raise ValueError(
            f"{liquid_ml} ml in {n_particles} particle(s) gives spheres of radius {r * 1e3:.1f} mm, "
            f"too big for the cup's {CUP_INNER_RADIUS * 1e3:.0f} mm inner radius; use more particles"
        )


def _wall_mesh(spec: mujoco.MjSpec, name: str, radius: float, wall: float, z0: float, z1: float) -> str:
    """A closed ``N_WALL``-sided tube (the boxes' outer and inner faces), for drawing only."""
    half = np.pi / N_WALL
    ang = 2 * np.pi * np.arange(N_WALL) / N_WALL + half  # polygon corners between the boxes
    verts = []
    for apothem in (radius, radius - wall):  # outer, inner
        r = apothem / np.cos(half)
        for z in (z0, z1):  # bottom, top
            verts += [[r * np.cos(a), r * np.sin(a), z] for a in ang]
    n = N_WALL
    ob, ot, ib, it = 0, n, 2 * n, 3 * n  # first index of each ring
    faces = []
    for k in range(n):
        j = (k + 1) % n
        faces += [[ob + k, ob + j, ot + j], [ob + k, ot + j, ot + k]]  # outside, facing out
        faces += [[ib + k, it + k, it + j], [ib + k, it + j, ib + j]]  # inside, facing the axis
        faces += [[ot + k, ot + j, it + j], [ot + k, it + j, it + k]]  # rim, facing up
        faces += [[ob + k, ib + k, ib + j], [ob + k, ib + j, ob + j]]  # underside, facing down
    mesh = spec.add_mesh(name=f"{name}_wall_visual")
    mesh.uservert = np.asarray(verts, dtype=np.float64).ravel().tolist()
    mesh.userface = np.asarray(faces, dtype=np.int32).ravel().tolist()
    return mesh.name


def _add_container(
    spec: mujoco.MjSpec,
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
    """An open cylinder as a free body: ``N_WALL`` boxes on a ring plus a disc bottom.

    The wall boxes collide but are not drawn (geom group 3); one mesh of the same shape
    draws them, which renders in one call instead of ``N_WALL`` (about 0.1 ms per frame per
    container on a software GL).
    """
    body = spec.worldbody.add_body(name=name)
    body.add_freejoint(name=f"{name}_free")
    # The cup's outside is gripped: a rubber-like torsional friction (m) so that a side
    # grasp resists the cup swinging about the finger axis (MuJoCo takes the larger
    # coefficient of the two geoms in contact).
    torsion = 0.05 if grippy else 0.005
    # The gripped cup's contacts are stiffer than MuJoCo's default (timeconst 8 ms = 2 physics
    # steps, impedance 0.95..0.99): soft friction lets a held body creep in proportion to
    # its weight, and 100 ml of water doubled the old cup's load. With these the full cup
    # creeps 0.8 mm in 10 s in the pads (tests/test_task_truth.py), the old 24 g load 0.9 mm.
    stiff = {"solref": [0.008, 1.0], "solimp": [0.95, 0.99, 0.001, 0.5, 2.0]} if grippy else {}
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
            group=3,
            **stiff,
        )
    body.add_geom(
        name=f"{name}_wall_visual",
        type=mujoco.mjtGeom.mjGEOM_MESH,
        meshname=_wall_mesh(spec, name, radius, wall, bottom, height),
        rgba=list(rgba),
        contype=0,
        conaffinity=0,
        density=0.0,
    )
    body.add_geom(
        name=f"{name}_bottom",
        type=mujoco.mjtGeom.mjGEOM_CYLINDER,
        size=[radius, bottom / 2, 0],
        pos=[0, 0, bottom / 2],
        rgba=list(rgba),
        density=density,
        friction=[friction, 0.005, 0.0001],
        **stiff,
    )
    return body


def build_spec(params: SceneParams = SceneParams()) -> mujoco.MjSpec:
    """The task model as an editable spec (arm scene + cup + glass + liquid).

    The free bodies are placed at a neutral pose here; the env sets their poses at reset.
    """
    check_liquid(params.n_particles, params.liquid_ml)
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
        spec, "cup", CUP_RADIUS, CUP_WALL, CUP_HEIGHT, CUP_BOTTOM, CUP_MASS,
        (0.85, 0.85, 0.9, 1.0), friction=1.5, grippy=True,
    )
    cup.pos = [0.35, -0.15, 0.0]
    glass = _add_container(
        spec, "glass", GLASS_RADIUS, GLASS_WALL, GLASS_HEIGHT, GLASS_BOTTOM, GLASS_MASS,
        (0.6, 0.8, 0.9, 0.45), friction=0.8,
    )
    glass.pos = [0.35, 0.15, 0.0]
    cup.add_site(name="cup_mouth", pos=[0, 0, CUP_HEIGHT], size=[0.004, 0, 0], group=4)
    glass.add_site(name="glass_mouth", pos=[0, 0, GLASS_HEIGHT], size=[0.004, 0, 0], group=4)

    liq = liquid(params)
    _add_particles(world, params.n_particles, liq.radius, liq.mass)
    return spec


def _add_particles(world: mujoco.MjsBody, n: int, r: float, mass: float) -> None:
    for i in range(int(n)):
        p = world.add_body(name=f"{PARTICLE_PREFIX}{i}", pos=[0.0, 0.0, 0.0])
        # Translation only: frictionless spheres feel no torque, so three slide joints
        # (qpos = world position) carry the same motion as a free joint with half the
        # degrees of freedom, which roughly halves the constraint solver's work.
        for ax, vec in zip("xyz", np.eye(3)):
            p.add_joint(name=f"{PARTICLE_PREFIX}{i}_{ax}", type=mujoco.mjtJoint.mjJNT_SLIDE, axis=vec)
        p.add_geom(
            name=f"{PARTICLE_PREFIX}{i}",
            type=mujoco.mjtGeom.mjGEOM_SPHERE,
            size=[r, 0, 0],
            mass=mass,
            condim=1,
            priority=1,
            solref=[0.01, 1.0],
            rgba=[0.15, 0.45, 0.95, 1.0],
        )


@dataclass(frozen=True)
class Liquid:
    """The liquid's spheres, calibrated so that they stand for ``liquid_ml`` of water.

    Attributes:
        radius: sphere radius, m.
        mass: mass of one sphere, kg (the water's mass shared out).
        points: (n, 3) centres of the spheres settled at rest in the upright cup, in the
            cup's frame, m.
        fill_ml: the volume of cup they fill when settled (:func:`fill_volume_ml`), ml.
    """

    radius: float
    mass: float
    points: np.ndarray
    fill_ml: float


_LIQUIDS: dict[tuple, Liquid] = {}


def _settle(params: SceneParams, radius: float) -> np.ndarray:
    """Drop ``params.n_particles`` spheres of ``radius`` into a bare upright cup; centres (n, 3)."""
    spec = mujoco.MjSpec()
    spec.option.timestep = params.timestep
    spec.option.iterations = params.iterations
    spec.option.ls_iterations = params.ls_iterations
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_PLANE, size=[1, 1, 0.1])
    _add_container(spec, "cup", CUP_RADIUS, CUP_WALL, CUP_HEIGHT, CUP_BOTTOM, CUP_MASS,
                   (1, 1, 1, 1), friction=1.5, grippy=True)
    _add_particles(spec.worldbody, params.n_particles, radius, params.particle_mass)
    m = spec.compile()
    d = mujoco.MjData(m)
    rng = np.random.default_rng(12345)  # fixed: the settled liquid is part of the task
    reach = CUP_INNER_RADIUS - radius - 0.0005
    z0 = CUP_BOTTOM + radius + 0.0005
    height = max(0.1, 4.0 * params.liquid_ml * 1e-6 / (np.pi * CUP_INNER_RADIUS**2))
    pts: list[np.ndarray] = []
    for _ in range(500000):
        if len(pts) == params.n_particles:
            break
        p = np.array([*rng.uniform(-reach, reach, 2), rng.uniform(z0, z0 + height)])
        if np.hypot(p[0], p[1]) <= reach and all(np.linalg.norm(p - q) > 2 * radius + 0.0005 for q in pts):
            pts.append(p)
    if len(pts) < params.n_particles:
        raise RuntimeError(f"could not place {params.n_particles} particles in the cup")
    for i, p in enumerate(pts):
        adr = m.joint(f"liquid_{i}_x").qposadr[0]
        d.qpos[adr : adr + 3] = p
    # Fall from the top of the column and come to rest (0.6 s more).
    mujoco.mj_step(m, d, nstep=int(np.ceil((np.sqrt(2 * height / 9.81) + 0.6) / params.timestep)))
    out = np.array([d.xpos[m.body(f"liquid_{i}").id] for i in range(params.n_particles)])
    return out - d.xpos[m.body("cup").id]


def liquid(params: SceneParams) -> Liquid:
    """The calibrated liquid for ``params`` (simulated once per process and setting).

    The first radius guess gives the spheres :data:`PACKING` times the water's volume.
    Settled soft spheres pack more densely the smaller they are (more of them press on
    the bottom layers, and the cup's wall loosens the packing less), so the radius is then
    corrected, ``r <- r (V / V_fill)^(1/3)``, until the settled pile fills the water's
    volume within 3 % (at most four settles). The env starts every episode from these
    settled places (turned with the cup), so a reset needs no settling.
    """
    key = (int(params.n_particles), float(params.liquid_ml), params.timestep, params.iterations)
    if key in _LIQUIDS:
        return _LIQUIDS[key]
    check_liquid(params.n_particles, params.liquid_ml)
    r = particle_radius(params.n_particles, params.liquid_ml)
    for _ in range(4):
        pts = _settle(params, r)
        fill = fill_volume_ml(pts, r)
        if abs(fill / params.liquid_ml - 1.0) < 0.03:
            break
        r = min(r * (params.liquid_ml / fill) ** (1.0 / 3.0), 0.5 * CUP_INNER_RADIUS)
    else:
        pts = _settle(params, r)
        fill = fill_volume_ml(pts, r)
    out = Liquid(radius=float(r), mass=params.particle_mass, points=pts, fill_ml=float(fill))
    _LIQUIDS[key] = out
    return out


def fill_volume_ml(points: np.ndarray, radius: float) -> float:
    """Volume of cup the settled particles fill, ml: the cup's inner cross-section times
    the height of the pile's top surface above the floor.

    The top surface is the mean top (centre height + radius) of the highest layer, i.e.
    the highest particles, as many as fit side by side across the cup.

    Args:
        points: particle centres (n, 3) in the upright cup's frame, m.
        radius: particle radius, m.
    """
    tops = np.sort(np.asarray(points)[:, 2] + radius)
    per_layer = max(1, int(round(np.pi * CUP_INNER_RADIUS**2 / (2 * radius) ** 2)))
    level = float(tops[-min(per_layer, len(tops)):].mean())
    return np.pi * CUP_INNER_RADIUS**2 * (level - CUP_BOTTOM) * 1e6


def build_model(params: SceneParams = SceneParams()) -> mujoco.MjModel:
    """Compile :func:`build_spec` into an ``MjModel``."""
    return build_spec(params).compile()


#: MjData's counts of what is awake (MuJoCo's sleeping islands). MuJoCo's own pickling of
#: an MjData restores its arrays but leaves these at "everything awake" while the arrays say
#: some trees sleep, and the next mj_step stops ("contact between sleeping bodies"); an env's
#: pickling carries them.
DATA_COUNTS = ("nbody_awake", "ntree_awake", "nv_awake", "nparent_awake", "nisland")


def data_counts(d: mujoco.MjData) -> dict[str, int]:
    """The counts of :data:`DATA_COUNTS` that ``d`` has (``setattr`` them on a copy to restore them)."""
    return {k: int(getattr(d, k)) for k in DATA_COUNTS if hasattr(d, k)}
