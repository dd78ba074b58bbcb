"""``ViperXPour-v0``: grasp a cup of liquid with the ViperX 300 S and pour it into a glass."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from . import scene as sc
from .arguments import RENDER_MODES, check_arguments, check_reset_options
from .containers import Containers
from .controllers import make_controller
from .episode_plot import pour_episode_plot
from .kinematics import ArmIK
from .layout import GRASPED_LIFT, grasped_start, place, sample_layout
from .liquid import Fractions
from .joint_sensor import JointReadings
from .obs_render import ObservationCamera, SceneView
from .observation import FIRST_IMAGE, ObsLayout, copy_obs, observation_space, state_vector
from .reward import RewardConfig, pour_terms, shaping_terms
from .tasks import ENV_ID, TaskEntry, task_entry
from .robot_draw import RobotDraw
from .visuals import VisualRandomizer
from .vx300s import ACTION_DIM, ARM_ACTION, FINGER_OPEN, GRIPPER_ACTION, HOME, VX300S, ArmHandles, RobotModel

# Re-exported from their homes, where code that imported them from here still finds them.
from .arguments import RENDER_CAMERAS  # noqa: F401,E402
from .observation import CAMERAS, OBS_LAYOUT, OBS_MODES, PROPRIO_DIM, PROPRIO_FIELDS, PROPRIO_LAYOUT  # noqa: F401,E402
from .observation import STATE_DIM, STATE_FIELDS, layout  # noqa: F401,E402
from .reward import IN_GLASS_PENALTY, LIFT_HEIGHT, OFF_TABLE_RISE, REWARD_SHAPINGS, TILT_TARGET  # noqa: F401,E402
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
    * ``robot`` / ``belief`` (None: the shipped arm), ``robot_randomization`` ("none", "dynamics",
      "full"): the simulated arm's MJCF, the arm the controller, observer and expert believe, an arm
      drawn per reset into ``info["robot"]`` (simulated only, never observed); :mod:`envs.robot_draw`.
    * ``joint_sensor`` ("exact"): "dynamixel" observes arm joint angles on 4096 ticks a turn, velocities in
      0.229 rpm (the pad gap exact) and weighs the liquid from noisy torques; :mod:`envs.joint_sensor`.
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
      The ``robot``, ``belief`` and ``robot_randomization`` arguments (their defaults change nothing).
      The ``joint_sensor`` argument (default unchanged).
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 25}

    _KWARGS = (
        "obs_mode", "controller", "render_mode", "n_particles", "liquid_ml", "image_size", "camera",
        "render_width", "render_height", "render_camera", "reset_noise", "start_grasped_prob",
        "ctc_friction_ff", "visual_randomization", "liquid_observer", "first_image", "reward_shaping",
        "robot", "belief", "robot_randomization", "joint_sensor",
    )
    #: The keys ``reset(options=...)`` accepts (any other is refused); none for this task.
    RESET_OPTIONS: tuple[str, ...] = ()
    #: The Gymnasium id this class is registered as (:mod:`envs.tasks`).
    env_id: str = ENV_ID

    @property
    def task(self) -> str:
        """The task name of this env ("pour" or "amount"; :data:`envs.tasks.TASKS`)."""
        return self.task_entry.name

    @property
    def task_entry(self) -> TaskEntry:
        """This env's row of :data:`envs.tasks.TASK_TABLE` (its id, time limit, extra observation fields)."""
        return task_entry(self.env_id)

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
        robot: str | None = None,
        belief: str | None = None,
        robot_randomization: str = "none",
        joint_sensor: str = "exact",
        **unknown: Any,
    ) -> None:
        image_size = check_arguments(
            self.env_id, self._KWARGS, unknown, obs_mode=obs_mode, controller=controller, render_mode=render_mode,
            n_particles=n_particles, liquid_ml=liquid_ml, image_size=image_size, camera=camera,
            render_width=render_width, render_height=render_height, render_camera=render_camera,
            reset_noise=reset_noise, start_grasped_prob=start_grasped_prob, ctc_friction_ff=ctc_friction_ff,
            visual_randomization=visual_randomization, liquid_observer=liquid_observer, first_image=first_image,
            reward_shaping=reward_shaping, robot=robot, belief=belief, robot_randomization=robot_randomization,
            joint_sensor=joint_sensor,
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
        self.joint_sensor, self._readings = joint_sensor, JointReadings(joint_sensor)  # the arm's joint readings
        self.reward_config = self._reward_config(reward_shaping)
        self.frame_skip = FRAME_SKIP

        self.params = sc.SceneParams(n_particles=self.n_particles, liquid_ml=self.liquid_ml, torque=controller == "ctc")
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
        self.robot = RobotDraw(m, self.arm, mode=robot_randomization, source=robot)  # nominal (robot=) and drawn arm
        #: The arm the controller, liquid observer and expert believe (its own MjModels): shipped or belief='s.
        self.belief = RobotModel.shipped(VX300S) if belief is None else RobotModel.from_file(belief, VX300S)
        a = self.arm  # its ids, also on the env where code reads them
        self.arm_qpos, self.arm_dofs, self.finger_qpos, self.pinch_id = a.arm_qpos, a.arm_dofs, a.finger_qpos, a.pinch_site
        self.lo, self.hi = a.joint_lo, a.joint_hi
        #: The cup, glass and liquid: their ids and the task's queries (:mod:`envs.containers`).
        self.bodies = Containers.from_model(m, n_particles=self.n_particles, particle_radius=self.particle_radius,
                                            pad_geoms=self.arm.pad_geoms)
        b = self.bodies  # their ids, also on the env where code reads them
        self.cup_id, self.glass_id, self.cup_qpos, self.glass_qpos = b.cup_id, b.glass_id, b.cup_qpos, b.glass_qpos
        self.particle_ids, self.particle_qpos, self.particle_dofs = b.particle_ids, b.particle_qpos, b.particle_dofs
        self.cup_geoms, self.pad_geoms = b.cup_geoms, b.pad_geoms
        self._obs_camera = ObservationCamera(m, camera, self.image_size, f"{self.env_id} observation image")
        #: Leave the particles that the observation camera cannot see out of its render
        #: (the image is the same; see _hidden_liquid_geoms).
        self.cull_hidden_liquid = True
        w = mujoco.mjtWarning
        self._bad_warnings = (w.mjWARN_BADQACC, w.mjWARN_BADQPOS, w.mjWARN_BADQVEL)
        self.controller = make_controller(controller, m, self.arm, belief=self.belief, friction_ff=bool(ctc_friction_ff))
        # info["observed_liquid_ml"], from joint readings only; it reads the physics and
        # changes none of it, so leaving it out changes no observation, reward or step.
        self.liquid_observer = self._readings.observer(self) if liquid_observer else None
        self._ik: ArmIK | None = None
        self.visual_randomization = bool(visual_randomization)
        self._visuals = VisualRandomizer(m, self.cup_id, self.glass_id)
        #: The MJCF's camera poses in their bodies (positions (ncam, 3), quaternions (ncam, 4)):
        #: the cameras' calibration, unchanged by visual_randomization.
        self.nominal_cameras = self._visuals.nominal_cameras
        self._view = SceneView(m, camera=render_camera, width=self.render_width, height=self.render_height,
                               depth=render_mode == "depth_array", what=f"{self.env_id} render()")

        lay = ObsLayout.for_task(self.task_entry)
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
        cup_xy, glass_xy = sample_layout(rng)
        cup_yaw = rng.uniform(-np.pi, np.pi)
        q = np.clip(HOME + rng.uniform(-self.reset_noise, self.reset_noise, 6), self.lo, self.hi)
        grasped = bool(rng.random() < self.start_grasped_prob)
        cup_pos = np.array([cup_xy[0], cup_xy[1], 0.0])
        finger = FINGER_OPEN
        self.finger_cmd = 1.0
        if grasped:
            if self._ik is None:
                self._ik = ArmIK(belief=self.belief)
            q, cup_pos, finger = grasped_start(self._ik, cup_pos, q)
            self.finger_cmd = -1.0
        self._task_reset(rng, options)
        if self.visual_randomization:
            self._visuals.apply(rng)
        drawn = self.robot.draw(rng)  # the last draws (a seed's layout, look and first observation stay)
        # Reset after the model's look is set: MuJoCo computes the world body's camera
        # poses (the overview camera) at reset, not at every forward.
        mujoco.mj_resetData(m, d)
        place(d, self.arm, self.bodies, q=q, finger=finger, cup_pos=cup_pos, cup_yaw=cup_yaw, glass_xy=glass_xy,
              settled=self.settled_liquid)
        self.target = q.copy()
        self.controller.reset(d, self.target, self._finger_target())
        mujoco.mj_forward(m, d)
        # Let the arm settle on its servos (and a grasped cup seat in the pads) before the
        # first observation.
        for _ in range(6):
            self.controller.step(d, self.target, self.target, self._finger_target(), self.frame_skip)
        self.controller.reset_stats()
        self.robot.apply(drawn)  # placed and settled on the nominal arm, the drawn one from the first step
        if self.liquid_observer is not None:  # robot-like readings' noise: from the episode's seed
            self.liquid_observer.reset(sensor_seed=self._readings.noise_seed(seed, self.np_random_seed))
        self._warn0 = [d.warning[w].number for w in self._bad_warnings]
        # What cup_rise and cup_clearance count from (a grasped start counts as lifted already).
        self._cup_rest_z, self._cup_floor_z = self.bodies.rest_heights(d, held=grasped, lift=GRASPED_LIFT)
        self._fr = self._fractions()
        self._steps = 0
        self._first = None
        obs = self._get_obs()
        self._last_obs = obs
        info = self._info(self._fr, self.bodies.is_grasped(self.data), {}, self.cup_in_glass())
        info["start_grasped"] = grasped
        info.update(self.robot.info(drawn))
        return obs, info

    def _check_options(self, options: Any) -> dict[str, Any]:
        """``reset``'s options, checked (:func:`envs.arguments.check_reset_options`); variants check their values."""
        return check_reset_options(self.env_id, options, self.RESET_OPTIONS)

    def _task_reset(self, rng: np.random.Generator, options: dict[str, Any]) -> None:
        """Hook for task variants: draw the episode's goal (called by ``reset`` with its
        checked ``options``)."""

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
        prev, prev_finger = self.target.copy(), self._finger_target()
        q = d.qpos[self.arm_qpos]
        target = np.clip(prev + MAX_DELTA * a[ARM_ACTION], self.lo, self.hi)
        self.target = np.clip(target, q - MAX_LEAD, q + MAX_LEAD)
        self.finger_cmd = float(a[GRIPPER_ACTION])
        self.robot.step(self.controller, d, prev_target=prev, target=self.target, prev_finger=prev_finger,
                        finger=self._finger_target(), n_substeps=self.frame_skip)  # the drawn arm's latency
        self._steps += 1

        if self._unstable():
            info = self._info(self._fr, False, {}, self.cup_in_glass())
            info["unstable"] = True
            info["is_success"] = False  # a blown-up simulation never counts as a pour
            return copy_obs(self._last_obs), 0.0, False, True, info

        fr = self._fractions()
        grasped = self.bodies.is_grasped(self.data)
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
        if self.bodies.glass_tilt(d) > GLASS_TIP:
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
        fr, self._outside_mask = self.bodies.fractions(self.data)
        return fr

    def cup_in_glass(self) -> bool:
        """The cup touches the glass, or part of its bottom or mouth is inside the glass."""
        return self.bodies.cup_in_glass(self.data)

    def cup_rise(self) -> float:
        """How far the cup's centre of mass is above its rest height, m (what the linear lift pays)."""
        return self.bodies.cup_rise(self.data, self._cup_rest_z)

    def cup_clearance(self) -> float:
        """How far the cup's lowest point (on its bottom rim) is above where the bottom rests on
        the table, m; 0 for a cup tipped onto its edge, which raises its centre of mass."""
        return self.bodies.cup_clearance(self.data, self._cup_floor_z)

    def _reward_config(self, reward_shaping: str) -> RewardConfig:
        """Hook for task variants: the reward's weights and shaping."""
        return RewardConfig(reward_shaping=reward_shaping)

    def _shaping(self, grasped: bool) -> dict[str, float]:
        """The reach / grasp / lift / over / tilt terms (unweighted, each in [0, 1]) as
        ``reward_shaping`` defines them (:func:`envs.reward.shaping_terms`)."""
        d = self.data
        grasp, cup_mouth, glass_mouth, _ = self.bodies.points(d)
        lift_first = self.reward_config.reward_shaping == "lift_first"
        return shaping_terms(
            self.reward_config.reward_shaping,
            reach_dist=np.linalg.norm(grasp - d.site_xpos[self.pinch_id]),
            grasped=grasped,
            rise=0.0 if lift_first else self.cup_rise(),
            clearance=self.cup_clearance() if lift_first else 0.0,
            dxy=float(np.linalg.norm(cup_mouth[:2] - glass_mouth[:2])),
            tilt_angle=self.bodies.cup_tilt(d),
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
        """Hook for task variants: the values of the task's extra state fields (:attr:`TaskEntry.extra_fields`)."""
        return []

    def _state_vector(self) -> np.ndarray:
        return state_vector(self.data, self.arm, self.bodies, target=self.target, finger_cmd=self.finger_cmd,
                            fractions=self._fr, extra=self._extra_state(), readings=self._readings)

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
        """Geom ids of the particles that the observation camera cannot see (inside the cup)."""
        return self.bodies.hidden_liquid(self.data, self.data.cam_xpos[self._obs_camera.camera_id])

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        return self._view.render(self.data, glass_pos=self.data.xpos[self.glass_id])

    def recording_plot(self):
        """What a recording of this env's episodes shows (:func:`envs.episode_plot.pour_episode_plot`)."""
        return pour_episode_plot(obs_mode=self.obs_mode, camera=self.camera)

    def __getstate__(self) -> dict[str, Any]:
        """For ``pickle`` and ``copy.deepcopy``: everything (the MuJoCo model as randomised, the
        simulator's state, the controller's, the liquid observer's, the seeded generator) but
        the GL renderers, which the copy makes afresh on its first render."""
        state = self.__dict__.copy()
        state["_data_counts"] = sc.data_counts(self.data)  # what MuJoCo's pickling of an MjData drops
        return state

    def __setstate__(self, state: dict[str, Any]) -> None:
        counts = state.pop("_data_counts", {})
        self.__dict__.update(state)
        for k, v in counts.items():
            setattr(self.data, k, v)

    def close(self):
        self._obs_camera.close()
        self._view.close()
