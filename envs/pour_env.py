"""``ViperXPour-v0``: grasp a cup of liquid with the ViperX 300 S and pour it into a glass."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from . import scene as sc
from .arguments import RENDER_CAMERAS, RENDER_MODES, check_arguments  # noqa: F401  (RENDER_CAMERAS: re-exported)
from .controllers import make_controller
from .gl import check_render_allowed
from .kinematics import ArmIK, quat_from_yaw_tilt
from .liquid import Fractions, fractions_of, inside_container, liquid_masks
from .liquid_observer import LiquidObserver
from .obs_render import ObservationCamera, hidden_liquid_geoms
from .observation import CAMERAS, FIRST_IMAGE, OBS_MODES, STATE_FIELDS, ObsLayout, observation_space  # noqa: F401
from .reward import REWARD_SHAPINGS, RewardConfig, pour_terms, shaping_terms  # noqa: F401
from .tasks import ENV_ID, task_of
from .visuals import VisualRandomizer
from .vx300s import ACTION_DIM, ARM_ACTION, FINGER_OPEN, GRIPPER_ACTION, HOME, PAD_INSET, VX300S, ArmHandles, RobotModel

# Re-exported from their homes, where code that imported them from here still finds them.
from .observation import OBS_LAYOUT, PROPRIO_DIM, PROPRIO_FIELDS, PROPRIO_LAYOUT, STATE_DIM, layout  # noqa: F401,E402
from .reward import IN_GLASS_PENALTY, LIFT_HEIGHT, OFF_TABLE_RISE, TILT_TARGET  # noqa: F401,E402
from .scene import GRASP_HEIGHT  # noqa: F401,E402
from .vx300s import FINGER_CLOSED  # noqa: F401,E402

__all__ = ["ViperXPourEnv", "FIRST_IMAGE", "OBS_LAYOUT", "PROPRIO_LAYOUT", "STATE_FIELDS", "PROPRIO_FIELDS", "layout"]

FRAME_SKIP = 10  # physics steps per env step
CONTROL_DT = sc.SceneParams.timestep * FRAME_SKIP  # env control period, s (0.04: 25 Hz)
MAX_DELTA = 0.04  # joint target change per env step at |action| = 1, rad
MAX_LEAD = 0.25  # targets stay within this of the measured joint angles, rad
SUCCESS_GLASS = 0.8  # success: at least this fraction of the liquid in the glass ...
SUCCESS_OUTSIDE = 0.1  # ... and at most this fraction in neither container
SPILL_LIMIT = 0.1  # terminated once more than this fraction has landed outside (spilled)
GLASS_TIP = 0.7  # terminated once the glass leans more than this from upright, rad
CUP_FLOOR_Z = -0.05  # terminated once the cup's origin is below this height (off the table), m
#: What a recording of a pour episode plots besides the scene and the joints: info key -> series.
RECORDED_INFO = {
    "fraction_in_glass": "liquid/fraction_in_glass",
    "fraction_in_container": "liquid/fraction_in_container",
    "fraction_spilled": "liquid/fraction_spilled",
    "is_success": "is_success",
    "cup_ml": "liquid_ml/in_cup",  # the simulator's count, ml ...
    "observed_liquid_ml": "liquid_ml/observed",  # ... and the joint-torque observer's (envs.liquid_observer)
    "observed_liquid_valid": "liquid_ml/observed_valid",  # 0/1: the observer's estimate counts
}
#: The recording's tab for the observer: its estimate, the simulator's count and its validity.
OBSERVER_TAB = "liquid observer (ml; valid 0/1)"
RECORDED_TABS = {RECORDED_INFO[k]: OBSERVER_TAB for k in ("cup_ml", "observed_liquid_ml", "observed_liquid_valid")}


#: MjData's counts of what is awake (MuJoCo's sleeping islands). MuJoCo's own pickling of
#: an MjData restores its arrays but leaves these at "everything awake" while the arrays say
#: some trees sleep, and the next mj_step stops ("contact between sleeping bodies"); the
#: env's pickling carries them.
_DATA_COUNTS = ("nbody_awake", "ntree_awake", "nv_awake", "nparent_awake", "nisland")


class ViperXPourEnv(gym.Env):
    """Pour a cup of "liquid" (rigid spheres) into a glass with the ViperX 300 S.

    **Scene.** The vx300s on its table (``assets`` scene, physics step 4 ms), an open cup
    (outer diameter 54 mm, height 85 mm, inner volume 131 ml) holding ``liquid_ml`` ml of
    water as ``n_particles`` frictionless spheres (default 100 ml as 50 spheres of radius
    6.6 mm and 2 g each; see :mod:`envs.scene`), and a wider glass (diameter 100 mm,
    height 70 mm). At each reset the cup and glass are placed upright at random: cup at
    0.39..0.52 m from the arm's base axis (where a level side grasp is reachable), glass at
    0.30..0.50 m, both within +-0.75 rad of the arm's forward direction, at least 0.17 m
    apart and with the glass off the gripper's approach path to the cup. The liquid starts
    at rest in the cup. The arm starts near the ``home`` keyframe (uniform joint noise of
    +-``reset_noise`` rad).

    **Actions.** ``Box(-1, 1, (7,), float32)`` at 25 Hz (10 physics steps per env step):
    ``a[0:6]`` are increments of the six arm joint targets (waist, shoulder, elbow,
    forearm_roll, wrist_angle, wrist_rotate), 0.04 rad per step at ``|a| = 1``; the targets
    are kept inside the joint ranges and within 0.25 rad of the measured angles. ``a[6]`` is
    the gripper command: -1 closed .. +1 open (finger target 0.021..0.057 m). Out-of-range
    actions are clipped; non-finite actions raise ``ValueError``.

    **Controllers** (``controller=``): ``"servo"``: MuJoCo position actuators, the real
    arm's servos; ``"ctc"``: computed-torque control with the project's symbolic EOM on the
    torque motors, evaluated at every physics step (see :mod:`envs.controllers`).

    **Observations** (``obs_mode=``):

    * ``"state"``: ``Box(STATE_DIM,)`` float32 laid out as :data:`STATE_FIELDS` /
      :data:`OBS_LAYOUT` (42 floats): arm joint angles (6) and velocities (6), pad gap (1),
      pinch position (3), cup position (3) and quaternion (4), glass position (3), liquid
      fractions [glass, cup, spilled] (3), joint targets minus angles (6), gripper command
      (1), pinch-to-grasp-point vector (3), cup mouth to glass mouth vector (3).
    * ``"rgb"``: ``Dict(image=Box(0, 255, (H, W, 3), uint8), proprio=Box(20,))``: a camera
      image (``camera=`` "overview" or "wrist_cam", ``image_size=`` H or (H, W)) and
      proprioception only (:data:`PROPRIO_FIELDS` / :data:`PROPRIO_LAYOUT`).
    * ``"state+rgb"``: ``Dict(image=..., state=Box(42,))``.
    * ``first_image=True`` adds, in both image modes, ``first_image``: the observation
      image of the episode's reset, repeated at every step (the camera's view of the
      scene before the arm moved: a policy that remembers it sees the cup when the
      gripper later covers it).

    **How the liquid is counted** (:mod:`envs.liquid`). A particle inside the cup's volume
    is in the cup, wherever the cup is (also when the cup stands in the glass); it is in the
    glass only when it is inside the glass and not inside the cup; every other particle is
    *outside* (in flight, on a rim or on the cup's outside, on the table). ``spilled`` is
    the part of outside that is below the glass rim's height. The cup is *in the glass*
    when it touches the glass or any point of its bottom or mouth lies inside the glass's
    outer cylinder.

    **Reward** (per step, every term in ``info["reward_terms"]``)::

        r = 0.1 reach + 0.2 grasped + 0.3 lift + 0.3 over + 0.3 tilt
            + 1.0 f_glass + 10 (f_glass - f_glass_prev) - 10 (f_spill - f_spill_prev)
            - 0.5 cup_in_glass

    ``reach = 1 - tanh(10 |grasp point - pinch|)``; ``grasped`` = both pads touch the cup;
    ``lift = grasped * clip(cup rise / 0.12 m, 0, 1)``; ``over = lift * (1 - tanh(10 d))``
    with ``d`` the horizontal distance from the cup mouth to the glass mouth; ``tilt =
    grasped * [d < glass inner radius] * clip(cup tilt / 2 rad, 0, 1)``; ``f_glass`` and
    ``f_spill`` are the fractions of liquid in the glass and spilled, so the pour terms
    follow only liquid that has left the cup (moving the full cup into or over the glass
    raises none of them); ``cup_in_glass`` is 1 while the cup is in or touching the glass.
    These are the terms of ``reward_shaping="linear"`` (the default). With
    ``reward_shaping="lift_first"``, ``grasped = [both pads touch] * (0.5 + 0.5 clip(c /
    0.02 m, 0, 1))`` (half while the cup is on the table) and ``lift = [both pads touch] *
    sqrt(clip(c / 0.12 m, 0, 1))``, with ``c`` the cup's clearance (:meth:`cup_clearance`:
    the lowest point of its bottom rim above where the bottom rests, so tipping the cup onto
    its edge earns nothing); ``over`` follows that lift; the rest is unchanged.

    **Success.** ``info["is_success"]``, judged at every step (a wrapper may truncate at
    any step): at least 80 % of the liquid in the glass, at most 10 % outside both
    containers, and the cup neither in nor touching the glass.

    **Episode end.** ``terminated`` when success has become impossible: more than 10 % of
    the liquid spilled, the glass tipped over (> 0.7 rad), or the cup fell off the table
    (its origin below -0.05 m); ``info["termination"]`` names the rule. ``truncated`` at
    400 steps (16 s, from the registration's ``max_episode_steps``) or when the simulation
    goes unstable (MuJoCo warnings or non-finite state; then ``info["unstable"] = True``
    and the observation is the last finite one).

    **Info.** ``fraction_in_glass``, ``fraction_in_container`` (the cup),
    ``fraction_outside``, ``fraction_spilled``; in millilitres: ``liquid_ml`` (the cup's
    fill at reset), ``poured_ml`` (in the glass), ``cup_ml``, ``spilled_ml``. Note that
    ``spilled_ml`` is all the liquid *outside* both containers (``fraction_outside`` times
    the liquid: what success counts against), while ``fraction_spilled`` is only the part
    of it below the glass rim (what the spill termination counts); ``cup_in_glass``,
    ``grasped``, ``is_success`` (False on an unstable step), ``unstable``,
    ``termination``, ``reward_terms``; ``observed_liquid_ml``, ``observed_liquid_valid``,
    ``observed_mass_kg``, ``observed_com_m``, ``arm_moving``: the liquid weighed from the
    joint readings alone (:mod:`envs.liquid_observer`). As in Gymnasium, calling ``step()`` after the
    episode has ended is not defined: call ``reset()``.

    **Arguments.**

    * ``obs_mode`` ("state"), ``controller`` ("servo"), ``render_mode`` (None,
      "rgb_array", "depth_array"), ``n_particles`` (50), ``liquid_ml`` (100.0, at most
      80 % of the cup), ``image_size`` (84), ``camera`` ("overview"),
      ``render_width``/``render_height`` (640/480, for render()), ``render_camera``
      ("overview", "wrist_cam", or "closeup": a view of the glass), ``reset_noise``
      (0.02 rad).
    * ``start_grasped_prob`` (0.0): probability that an episode starts with the cup
      already lifted in the closed gripper above its drawn position (a curriculum start
      for learning); ``info["start_grasped"]`` says which start was used.
    * ``ctc_friction_ff`` (True): with ``controller="ctc"``, add the model's joint friction
      as a feed-forward on the reference velocity (see :mod:`envs.controllers`).
    * ``visual_randomization`` (False): at each reset vary the lights' direction and
      intensity, the table's, cup's and glass's colours and every camera's pose (up to
      5 mm and 0.5 deg) with draws from the episode's seeded generator, taken after all
      other reset draws (the layout of a seed is the same either way); see
      :mod:`envs.visuals`. ``nominal_cameras`` keeps the MJCF's camera poses (the
      calibration perception uses).
    * ``first_image`` (False): the reset image as a second observation key (above); an
      image mode only.
    * ``reward_shaping`` ("linear"): the reward's shaping terms (:data:`REWARD_SHAPINGS`;
      above). "lift_first" is for RL from scratch: under "linear" PPO learned to hold the
      cup on the table and stalled there (``docs/training.md``, RL from scratch). Success,
      termination, observations and the physics are the same under both.
    * ``liquid_observer`` (True): weigh the liquid from the joint readings
      (:mod:`envs.liquid_observer`). False builds no observer (no EOM derived for it, no
      work per step) and leaves its info keys (``observed_*``, ``arm_moving``) out;
      observations, rewards and the physics are the same either way (the observer only reads).

    **Version history.**

    * v0, first version: 16 spheres of 5.5 mm; a particle in the cup counted as in the
      glass while the cup was in the glass (so a full cup set in the glass "succeeded").
    * v0, 2026-12 revision (same id, the id its users ask for): the cup's volume comes
      first in the count (no success, reward or pour terms from moving the full cup into
      or over the glass); success judged at every step, counting everything outside both
      containers against the pour and refused while the cup is in or touching the glass;
      the ``cup_in_glass`` reward term; liquid in millilitres (``liquid_ml``, 50 spheres
      of 2 % each by default, settled at rest at reset); MuJoCo sleeping on (a resting
      cup of liquid costs almost nothing to simulate); ``info["termination"]``; the time
      limit raised from 300 to 400 steps (16 s: pouring 100 ml takes the expert 250-280).
      Observation images (``rgb``, ``state+rgb``) leave the floor out (the clear colour shows
      beyond the table's far edge), which makes an 84x84 render about a third cheaper.
      The liquid observer's info keys (``observed_liquid_ml`` ...; the observer only reads
      the physics), and the ``liquid_observer`` argument to leave it out. The
      ``first_image`` argument (off by default; observations without it unchanged).
      The ``reward_shaping`` argument: "linear" (default) keeps every term as it was;
      "lift_first" pays half the grasp term on the table and a concave lift term, both of the
      cup's clearance off the table.
      Argument checks: the boolean arguments (``ctc_friction_ff``, ``visual_randomization``,
      ``liquid_observer``, ``first_image``) take only bools (a string such as "no" was truthy
      and turned the option on); ``reset(options=...)`` refuses keys it does not know (this task
      has none; they were ignored). The env can be pickled and deep-copied (a copy steps as
      the original does). Observations, rewards and the physics are unchanged.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 25}

    _KWARGS = (
        "obs_mode", "controller", "render_mode", "n_particles", "liquid_ml", "image_size", "camera",
        "render_width", "render_height", "render_camera", "reset_noise", "start_grasped_prob",
        "ctc_friction_ff", "visual_randomization", "liquid_observer", "first_image", "reward_shaping",
    )
    #: The keys ``reset(options=...)`` accepts (any other is refused); none for this task.
    RESET_OPTIONS: tuple[str, ...] = ()
    #: Extra fields appended to the state (and proprio) vector by a task variant.
    _EXTRA_FIELDS: tuple[tuple[str, int, str], ...] = ()
    #: The Gymnasium id this class is registered as (:mod:`envs.tasks`).
    env_id: str = ENV_ID

    @property
    def task(self) -> str:
        """The task name of this env ("pour" or "amount"; :data:`envs.tasks.TASKS`)."""
        return task_of(self.env_id)

    def __init__(
        self,
        obs_mode: str = "state",
        controller: str = "servo",
        render_mode: str | None = None,
        n_particles: int = 50,
        liquid_ml: float = 100.0,
        image_size: int | tuple[int, int] = 84,
        camera: str = "overview",
        render_width: int = 640,
        render_height: int = 480,
        render_camera: str = "overview",
        reset_noise: float = 0.02,
        start_grasped_prob: float = 0.0,
        ctc_friction_ff: bool = True,
        visual_randomization: bool = False,
        liquid_observer: bool = True,
        first_image: bool = False,
        reward_shaping: str = "linear",
        **unknown: Any,
    ) -> None:
        image_size = check_arguments(
            self.env_id, self._KWARGS, unknown, obs_mode=obs_mode, controller=controller, render_mode=render_mode,
            n_particles=n_particles, liquid_ml=liquid_ml, image_size=image_size, camera=camera,
            render_width=render_width, render_height=render_height, render_camera=render_camera,
            reset_noise=reset_noise, start_grasped_prob=start_grasped_prob, ctc_friction_ff=ctc_friction_ff,
            visual_randomization=visual_randomization, liquid_observer=liquid_observer, first_image=first_image,
            reward_shaping=reward_shaping,
        )

        self.obs_mode = obs_mode
        self.controller_name = controller
        self.render_mode = render_mode
        self.n_particles = int(n_particles)
        self.liquid_ml = float(liquid_ml)
        self.image_size = tuple(int(v) for v in image_size)
        self.camera = camera
        self.render_camera = render_camera
        self.render_width, self.render_height = int(render_width), int(render_height)
        self.reset_noise = float(reset_noise)
        self.start_grasped_prob = float(start_grasped_prob)
        self.reward_shaping = reward_shaping
        self.reward_config = self._reward_config(reward_shaping)
        self.frame_skip = FRAME_SKIP

        self.params = sc.SceneParams(
            n_particles=self.n_particles, liquid_ml=self.liquid_ml, torque=controller == "ctc"
        )
        self.liquid = sc.liquid(self.params)
        self.particle_radius = self.liquid.radius
        self.model = sc.build_model(self.params)
        self.data = mujoco.MjData(self.model)
        m = self.model
        # Render buffers large enough for render() at the requested size.
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.render_width, self.image_size[1])
        m.vis.global_.offheight = max(m.vis.global_.offheight, self.render_height, self.image_size[0])
        self.dt = m.opt.timestep * self.frame_skip

        #: The simulated arm: its ids in the model this env steps.
        self.arm = ArmHandles.from_model(m, VX300S)
        #: The arm the controller, the liquid observer and the expert believe (its own MjModels,
        #: never this env's); the shipped arm.
        self.belief = RobotModel.shipped(VX300S)
        self.arm_qpos = self.arm.arm_qpos
        self.arm_dofs = self.arm.arm_dofs
        self.lo = self.arm.joint_lo
        self.hi = self.arm.joint_hi
        self.finger_qpos = self.arm.finger_qpos
        self.cup_id = m.body("cup").id
        self.glass_id = m.body("glass").id
        self.cup_qpos = m.joint("cup_free").qposadr[0]
        self.glass_qpos = m.joint("glass_free").qposadr[0]
        self.pinch_id = self.arm.pinch_site
        self.particle_ids = np.array([m.body(f"liquid_{i}").id for i in range(self.n_particles)])
        self.particle_qpos = np.array([m.joint(f"liquid_{i}_x").qposadr[0] for i in range(self.n_particles)])
        self.particle_dofs = np.array([m.joint(f"liquid_{i}_x").dofadr[0] for i in range(self.n_particles)])
        self.cup_geoms = np.flatnonzero(m.geom_bodyid == self.cup_id)
        self._particle_geoms = np.array([m.geom(f"liquid_{i}").id for i in range(self.n_particles)])
        self._obs_camera = ObservationCamera(m, camera, self.image_size, f"{self.env_id} observation image")
        #: Leave the particles that the observation camera cannot see out of its render
        #: (the image is the same; see _hidden_liquid_geoms).
        self.cull_hidden_liquid = True
        self._is_cup_geom = m.geom_bodyid == self.cup_id
        self._is_glass_geom = m.geom_bodyid == self.glass_id
        self.pad_geoms = self.arm.pad_geoms
        # Points of the cup (its frame) that must stay out of the glass: bottom and mouth
        # centres and eight points on each of their outer rims.
        ang = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
        ring = np.stack([sc.CUP_RADIUS * np.cos(ang), sc.CUP_RADIUS * np.sin(ang)], axis=1)
        self._cup_probe = np.vstack(
            [[0, 0, 0], [0, 0, sc.CUP_HEIGHT]]
            + [np.column_stack([ring, np.full(8, z)]) for z in (0.0, sc.CUP_HEIGHT)]
        )
        self._bad_warnings = (
            mujoco.mjtWarning.mjWARN_BADQACC,
            mujoco.mjtWarning.mjWARN_BADQPOS,
            mujoco.mjtWarning.mjWARN_BADQVEL,
        )
        self.controller = make_controller(
            controller, m, self.arm, belief=self.belief, friction_ff=bool(ctc_friction_ff)
        )
        # info["observed_liquid_ml"], from joint readings only; it reads the physics and
        # changes none of it, so leaving it out changes no observation, reward or step.
        self.liquid_observer = LiquidObserver(self) if liquid_observer else None
        self._ik: ArmIK | None = None
        self.visual_randomization = bool(visual_randomization)
        self._visuals = VisualRandomizer(m, self.cup_id, self.glass_id)
        #: The MJCF's camera poses in their bodies (positions (ncam, 3), quaternions (ncam, 4)):
        #: the cameras' calibration, unchanged by visual_randomization.
        self.nominal_cameras = self._visuals.nominal_cameras
        self._renderer: mujoco.Renderer | None = None

        lay = ObsLayout.for_task(self._EXTRA_FIELDS)
        self.state_fields = lay.state_fields
        self.obs_layout, self.state_dim = lay.obs_layout, lay.state_dim
        self.proprio_layout, self.proprio_dim = lay.proprio_layout, lay.proprio_dim
        self._proprio_index = lay.proprio_index
        self.action_space = spaces.Box(-1.0, 1.0, (ACTION_DIM,), np.float32)
        self.first_image = bool(first_image)
        self.observation_space = observation_space(obs_mode, lay, self.image_size, self.first_image)
        self._first: np.ndarray | None = None  # the reset's image, with first_image

        self.target = HOME.copy()
        self.finger_cmd = 1.0
        self._fr = Fractions(0.0, 1.0, 0.0)
        self._outside_mask = np.zeros(self.n_particles, dtype=bool)  # of the last _fractions()
        self._last_obs: Any = None
        self._cup_rest_z = 0.0
        self._cup_floor_z = 0.0
        self._steps = 0
        self._warn0: list[int] | None = None  # set by reset(); step() before reset() is refused

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        options = self._check_options(options)
        super().reset(seed=seed)
        m, d = self.model, self.data
        rng = self.np_random
        cup_xy, glass_xy = self._sample_layout(rng)
        cup_yaw = rng.uniform(-np.pi, np.pi)
        q = np.clip(HOME + rng.uniform(-self.reset_noise, self.reset_noise, 6), self.lo, self.hi)
        grasped = bool(rng.random() < self.start_grasped_prob)
        cup_pos = np.array([cup_xy[0], cup_xy[1], 0.0])
        finger = FINGER_OPEN
        self.finger_cmd = 1.0
        if grasped:
            q, cup_pos, finger = self._grasped_start(cup_pos, q)
            self.finger_cmd = -1.0
        self._task_reset(rng, options)
        if self.visual_randomization:
            self._visuals.apply(rng)  # the last draws of a reset
        # Reset after the model's look is set: MuJoCo computes the world body's camera
        # poses (the overview camera) at reset, not at every forward.
        mujoco.mj_resetData(m, d)
        d.qpos[self.arm_qpos] = q
        d.qpos[self.finger_qpos] = [finger, -finger]
        cup_quat = np.array([np.cos(cup_yaw / 2), 0, 0, np.sin(cup_yaw / 2)])
        d.qpos[self.cup_qpos : self.cup_qpos + 7] = [*cup_pos, *cup_quat]
        d.qpos[self.glass_qpos : self.glass_qpos + 7] = [glass_xy[0], glass_xy[1], 0.0, 1, 0, 0, 0]
        # The settled liquid, turned with the cup.
        c, s_ = np.cos(cup_yaw), np.sin(cup_yaw)
        rz = np.array([[c, -s_, 0.0], [s_, c, 0.0], [0.0, 0.0, 1.0]])
        pts = self.settled_liquid @ rz.T + cup_pos
        for adr, p in zip(self.particle_qpos, pts):
            d.qpos[adr : adr + 3] = p
        self.target = q.copy()
        self.controller.reset(d, self.target, self._finger_target())
        mujoco.mj_forward(m, d)
        # Let the arm settle on its servos (and a grasped cup seat in the pads) before the
        # first observation.
        for _ in range(6):
            self.controller.step(d, self.target, self.target, self._finger_target(), self.frame_skip)
        self.controller.reset_stats()
        if self.liquid_observer is not None:
            self.liquid_observer.reset()
        self._warn0 = [d.warning[w].number for w in self._bad_warnings]
        # The centre of mass's rest height (a grasped start counts as 0.1 m up already).
        self._cup_rest_z = float(d.xipos[self.cup_id][2]) - (0.1 if grasped else 0.0)
        # Where the cup's bottom rests: measured on the table, or for a grasped start the table
        # top its spot was drawn on (z = 0; the cup sits in the pads wherever they hold it).
        self._cup_floor_z = 0.0 if grasped else float(d.xpos[self.cup_id][2])
        self._fr = self._fractions()
        self._steps = 0
        self._first = None
        obs = self._get_obs()
        self._last_obs = obs
        info = self._info(self._fr, self._is_grasped(), {}, self.cup_in_glass())
        info["start_grasped"] = grasped
        return obs, info

    def _check_options(self, options: Any) -> dict[str, Any]:
        """``reset``'s options, checked before any work: a mapping of :data:`RESET_OPTIONS` keys
        (None or {} for none). Task variants check their values too."""
        if options is None:
            return {}
        if not isinstance(options, Mapping):
            raise ValueError(f"{self.env_id}.reset: options must be a dict or None, got {options!r}")
        unknown = [k for k in options if k not in self.RESET_OPTIONS]
        if unknown:
            accepted = ", ".join(map(repr, self.RESET_OPTIONS)) or "none"
            raise ValueError(f"{self.env_id}.reset: unknown option(s) {', '.join(map(repr, unknown))}; "
                             f"accepted: {accepted}")
        return dict(options)

    def _task_reset(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        """Hook for task variants: draw the episode's goal (called by ``reset`` with its
        checked ``options``)."""

    def _sample_layout(self, rng: np.random.Generator) -> tuple[np.ndarray, np.ndarray]:
        for _ in range(1000):
            rc, ac = rng.uniform(0.39, 0.52), rng.uniform(-0.75, 0.75)
            rg, ag = rng.uniform(0.30, 0.50), rng.uniform(-0.75, 0.75)
            cup = rc * np.array([np.cos(ac), np.sin(ac)])
            glass = rg * np.array([np.cos(ag), np.sin(ag)])
            if np.linalg.norm(cup - glass) < 0.17:
                continue
            # The gripper comes in along the base->cup ray from 0.14 m short of the cup
            # (the expert starts 0.07 m short; the margin covers the wrist behind it).
            u = cup / np.linalg.norm(cup)
            start = cup - 0.14 * u
            s = np.clip((glass - start) @ u, 0.0, 0.14)
            if np.linalg.norm(glass - (start + s * u)) < sc.GLASS_RADIUS + 0.07:
                continue
            return cup, glass
        raise RuntimeError("could not place the cup and glass (layout constraints too tight)")

    def _grasped_start(self, cup_pos: np.ndarray, q_seed: np.ndarray):
        """Arm joints, cup position and finger opening for a cup held 0.1 m up."""
        if self._ik is None:
            self._ik = ArmIK()
        yaw = float(np.arctan2(cup_pos[1], cup_pos[0]))
        grasp = cup_pos + np.array([0.0, 0.0, sc.GRASP_HEIGHT + 0.1])
        q, _ = self._ik.solve(grasp, quat_from_yaw_tilt(yaw), q_seed)
        pinch, _ = self._ik.fk(q)
        new_cup = pinch - np.array([0.0, 0.0, sc.GRASP_HEIGHT])
        finger = sc.CUP_RADIUS + PAD_INSET - 0.0005  # pads just pressing on the wall
        return q, new_cup, finger

    # ------------------------------------------------------------------- step
    def step(self, action):
        if self._warn0 is None:
            raise RuntimeError(f"{self.env_id}: call reset() before step()")
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (ACTION_DIM,):
            raise ValueError(f"action must have shape ({ACTION_DIM},), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains non-finite values: {a.tolist()}")
        a = np.clip(a, -1.0, 1.0)
        d = self.data
        prev = self.target.copy()
        q = d.qpos[self.arm_qpos]
        target = np.clip(prev + MAX_DELTA * a[ARM_ACTION], self.lo, self.hi)
        self.target = np.clip(target, q - MAX_LEAD, q + MAX_LEAD)
        self.finger_cmd = float(a[GRIPPER_ACTION])
        self.controller.step(d, prev, self.target, self._finger_target(), self.frame_skip)
        self._steps += 1

        if self._unstable():
            info = self._info(self._fr, False, {}, self.cup_in_glass())
            info["unstable"] = True
            info["is_success"] = False  # a blown-up simulation never counts as a pour
            return _copy_obs(self._last_obs), 0.0, False, True, info

        fr = self._fractions()
        grasped = self._is_grasped()
        cup_in_glass = self.cup_in_glass()
        self._update_task(fr)
        reward, terms = self._reward(fr, grasped, cup_in_glass)
        self._fr = fr
        obs = self._get_obs()
        self._last_obs = obs
        reason = self._termination(fr)
        info = self._info(fr, grasped, terms, cup_in_glass)
        info["termination"] = reason
        return obs, reward, reason is not None, False, info

    def _update_task(self, fr: Fractions) -> None:
        """Hook for task variants: update the episode's task state after a physics step."""

    def _termination(self, fr: Fractions) -> str | None:
        """The rule that ends the episode now ("spill", "glass_tipped", "cup_fell"), or None."""
        d = self.data
        if fr.spilled > SPILL_LIMIT:
            return "spill"
        if self._glass_tilt() > GLASS_TIP:
            return "glass_tipped"
        if d.xpos[self.cup_id][2] < CUP_FLOOR_Z:
            return "cup_fell"
        return None

    def _finger_target(self) -> float:
        return self.arm.spec.finger_target(self.finger_cmd)

    def _unstable(self) -> bool:
        d = self.data
        if any(d.warning[w].number > n0 for w, n0 in zip(self._bad_warnings, self._warn0)):
            return True
        return not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))

    # ------------------------------------------------------------ quantities
    @property
    def settled_liquid(self) -> np.ndarray:
        """The liquid's particle centres at rest in the upright cup, (n_particles, 3) m in the
        cup's frame (what each reset places, turned with the cup)."""
        return self.liquid.points

    def _fractions(self) -> Fractions:
        """The liquid's fractions now; keeps the particles' "outside" mask for this step."""
        d = self.data
        masks = liquid_masks(
            d.xpos[self.particle_ids],
            d.xpos[self.cup_id], d.xmat[self.cup_id].reshape(3, 3),
            d.xpos[self.glass_id], d.xmat[self.glass_id].reshape(3, 3),
            sc.CUP_INNER_RADIUS, sc.CUP_HEIGHT + self.particle_radius,
            sc.GLASS_INNER_RADIUS, sc.GLASS_HEIGHT,
        )
        self._outside_mask = masks[2]
        return fractions_of(masks)

    def _contacts(self) -> np.ndarray:
        d = self.data
        return d.contact.geom[: d.ncon]

    def _is_grasped(self) -> bool:
        g = self._contacts()
        if len(g) == 0:
            return False
        a, b = self._is_cup_geom[g[:, 0]], self._is_cup_geom[g[:, 1]]
        other = np.where(a, g[:, 1], g[:, 0])[a | b]
        return bool(self.pad_geoms[0] in other and self.pad_geoms[1] in other)

    def cup_in_glass(self) -> bool:
        """The cup touches the glass, or part of its bottom or mouth is inside the glass."""
        g = self._contacts()
        if len(g) and np.any(
            (self._is_cup_geom[g[:, 0]] & self._is_glass_geom[g[:, 1]])
            | (self._is_glass_geom[g[:, 0]] & self._is_cup_geom[g[:, 1]])
        ):
            return True
        d = self.data
        probe = d.xpos[self.cup_id] + self._cup_probe @ d.xmat[self.cup_id].reshape(3, 3).T
        inside = inside_container(
            probe, d.xpos[self.glass_id], d.xmat[self.glass_id].reshape(3, 3),
            sc.GLASS_RADIUS, sc.GLASS_HEIGHT,
        )
        return bool(inside.any())

    def cup_rise(self) -> float:
        """How far the cup's centre of mass is above its rest height, m (what the linear lift pays)."""
        return float(self.data.xipos[self.cup_id][2] - self._cup_rest_z)

    def cup_clearance(self) -> float:
        """How far the cup's lowest point (on its bottom rim) is above where the bottom rests on
        the table, m; 0 for a cup tipped onto its edge, which raises its centre of mass."""
        d = self.data
        n_z = float(d.xmat[self.cup_id][8])  # the cup axis' vertical component
        low = float(d.xpos[self.cup_id][2]) - sc.CUP_RADIUS * float(np.sqrt(max(0.0, 1.0 - n_z * n_z)))
        return low - self._cup_floor_z

    def _glass_tilt(self) -> float:
        return float(np.arccos(np.clip(self.data.xmat[self.glass_id][8], -1.0, 1.0)))

    def _cup_tilt(self) -> float:
        return float(np.arccos(np.clip(self.data.xmat[self.cup_id][8], -1.0, 1.0)))

    def _points(self):
        d = self.data
        cup_mat = d.xmat[self.cup_id].reshape(3, 3)
        cup_pos = d.xpos[self.cup_id]
        grasp = cup_pos + cup_mat[:, 2] * sc.GRASP_HEIGHT
        cup_mouth = cup_pos + cup_mat[:, 2] * sc.CUP_HEIGHT
        glass_mat = d.xmat[self.glass_id].reshape(3, 3)
        glass_mouth = d.xpos[self.glass_id] + glass_mat[:, 2] * sc.GLASS_HEIGHT
        return grasp, cup_mouth, glass_mouth, cup_mat

    def _reward_config(self, reward_shaping: str) -> RewardConfig:
        """Hook for task variants: the reward's weights and shaping."""
        return RewardConfig(reward_shaping=reward_shaping)

    def _shaping(self, grasped: bool) -> dict[str, float]:
        """The reach / grasp / lift / over / tilt terms (unweighted, each in [0, 1]) as
        ``reward_shaping`` defines them (:func:`envs.reward.shaping_terms`)."""
        d = self.data
        grasp, cup_mouth, glass_mouth, cup_mat = self._points()
        lift_first = self.reward_config.reward_shaping == "lift_first"
        return shaping_terms(
            self.reward_config.reward_shaping,
            reach_dist=np.linalg.norm(grasp - d.site_xpos[self.pinch_id]),
            grasped=grasped,
            rise=0.0 if lift_first else self.cup_rise(),
            clearance=self.cup_clearance() if lift_first else 0.0,
            dxy=float(np.linalg.norm(cup_mouth[:2] - glass_mouth[:2])),
            tilt_angle=float(np.arccos(np.clip(cup_mat[2, 2], -1.0, 1.0))),
            glass_inner_radius=sc.GLASS_INNER_RADIUS,
        )

    def _reward(self, fr: Fractions, grasped: bool, cup_in_glass: bool) -> tuple[float, dict[str, float]]:
        terms = pour_terms(self.reward_config, self._shaping(grasped), fr, self._fr, cup_in_glass)
        return float(sum(terms.values())), terms

    def _is_success(self, fr: Fractions, cup_in_glass: bool) -> bool:
        return bool(fr.in_glass >= SUCCESS_GLASS and fr.outside <= SUCCESS_OUTSIDE and not cup_in_glass)

    def _info(self, fr: Fractions, grasped: bool, terms: dict[str, float], cup_in_glass: bool) -> dict[str, Any]:
        v = self.liquid_ml
        return {
            "fraction_in_glass": fr.in_glass,
            "fraction_in_container": fr.in_container,
            "fraction_outside": fr.outside,
            "fraction_spilled": fr.spilled,
            "liquid_ml": v,
            "poured_ml": fr.in_glass * v,
            "cup_ml": fr.in_container * v,
            "spilled_ml": fr.outside * v,
            "cup_in_glass": cup_in_glass,
            "is_success": self._is_success(fr, cup_in_glass),
            "grasped": grasped,
            "unstable": False,
            "termination": None,
            "reward_terms": terms,
            **(self.liquid_observer.info() if self.liquid_observer is not None else {}),
        }

    def _extra_state(self) -> list[float]:
        """Hook for task variants: the values of ``_EXTRA_FIELDS``."""
        return []

    def _state_vector(self) -> np.ndarray:
        d = self.data
        q = d.qpos[self.arm_qpos]
        grasp, cup_mouth, glass_mouth, _ = self._points()
        pinch = d.site_xpos[self.pinch_id]
        gap = self.arm.spec.pad_gap(d.qpos[self.finger_qpos[0]])
        values = {
            "qpos": q,
            "qvel": d.qvel[self.arm_dofs],
            "gripper_gap": [gap],
            "pinch_pos": pinch,
            "cup_pos": d.xpos[self.cup_id],
            "cup_quat": d.xquat[self.cup_id],
            "glass_pos": d.xpos[self.glass_id],
            "fractions": [self._fr.in_glass, self._fr.in_container, self._fr.spilled],
            "target_offset": self.target - q,
            "gripper_cmd": [self.finger_cmd],
            "pinch_to_grasp": grasp - pinch,
            "cup_mouth_to_glass": glass_mouth - cup_mouth,
        }
        extra = self._extra_state()
        out = np.concatenate([values[name] for name, _, _ in STATE_FIELDS] + [extra])
        return out.astype(np.float32)

    def _proprio(self, state: np.ndarray) -> np.ndarray:
        return state[self._proprio_index].astype(np.float32)

    def _get_obs(self):
        state = self._state_vector()
        if self.obs_mode == "state":
            return state
        image = self._camera_image()
        if self.obs_mode == "rgb":
            obs = {"image": image, "proprio": self._proprio(state)}
        else:
            obs = {"image": image, "state": state}
        if self.first_image:
            if self._first is None:  # the first observation since reset()
                self._first = image.copy()
            obs[FIRST_IMAGE] = self._first.copy()
        return obs

    # -------------------------------------------------------------- rendering
    def _camera_image(self) -> np.ndarray:
        hidden = self._hidden_liquid_geoms() if self.cull_hidden_liquid else np.zeros(0, dtype=int)
        return self._obs_camera.render(self.data, hidden)

    def _hidden_liquid_geoms(self) -> np.ndarray:
        """Geom ids of the particles that the observation camera cannot see (inside the cup;
        :func:`envs.obs_render.hidden_liquid_geoms`)."""
        d = self.data
        return hidden_liquid_geoms(
            d.cam_xpos[self._obs_camera.camera_id], d.xpos[self.cup_id], d.xmat[self.cup_id].reshape(3, 3),
            d.xpos[self.particle_ids], self._particle_geoms,
            radius=self.particle_radius, cup_height=sc.CUP_HEIGHT, cup_inner_radius=sc.CUP_INNER_RADIUS,
        )

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
            check_render_allowed(f"{self.env_id} render()")
            self._renderer = mujoco.Renderer(self.model, self.render_height, self.render_width)
            if self.render_mode == "depth_array":
                self._renderer.enable_depth_rendering()
        if self.render_camera == "closeup":
            # A free camera on the glass, from the overview camera's side of the table.
            cam = mujoco.MjvCamera()
            cam.lookat[:] = self.data.xpos[self.glass_id] + np.array([0.0, 0.0, 0.1])
            cam.distance, cam.azimuth, cam.elevation = 0.75, 135.0, -28.0
            self._renderer.update_scene(self.data, camera=cam)
        else:
            self._renderer.update_scene(self.data, camera=self.render_camera)
        return self._renderer.render().copy()

    def recording_plot(self):
        """What a recording of this env's episodes shows (a :class:`recording.EpisodePlot`): the
        liquid fractions and success, the liquid as one point cloud, the observation's image; the
        observer's estimate of the liquid in ml against the simulator's count, and its validity,
        on a tab of their own."""
        from recording import EpisodePlot

        return EpisodePlot(
            info_series=RECORDED_INFO, particle_prefix=sc.PARTICLE_PREFIX, particle_entity="liquid",
            obs_images={"image": self.camera} if self.obs_mode != "state" else {},
            series_title="reward & liquid", series_tabs=RECORDED_TABS,
        )

    def __getstate__(self) -> dict[str, Any]:
        """For ``pickle`` and ``copy.deepcopy``: everything (the MuJoCo model as randomised, the
        simulator's state, the controller's, the liquid observer's, the seeded generator) but
        the GL renderers, which the copy makes afresh on its first render."""
        state = self.__dict__.copy()
        state["_renderer"] = None
        state["_data_counts"] = {k: int(getattr(self.data, k)) for k in _DATA_COUNTS if hasattr(self.data, k)}
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        counts = state.pop("_data_counts", {})
        self.__dict__.update(state)
        for k, v in counts.items():
            setattr(self.data, k, v)

    def close(self):
        self._obs_camera.close()
        if self._renderer is not None:
            self._renderer.close()
        self._renderer = None


def _copy_obs(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {k: v.copy() for k, v in obs.items()}
    return obs.copy()
