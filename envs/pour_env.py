"""``ViperXPour-v0``: grasp a cup of liquid with the ViperX 300 S and pour it into a glass."""

from __future__ import annotations

from typing import Any

import gymnasium as gym
import mujoco
import numpy as np
from gymnasium import spaces

from . import scene as sc
from .controllers import CONTROLLERS
from .kinematics import ARM_JOINTS, ArmIK, quat_from_yaw_tilt
from .liquid import Fractions, liquid_fractions

__all__ = ["ViperXPourEnv", "OBS_LAYOUT", "PROPRIO_LAYOUT"]

#: Index ranges of the "state" observation (a flat float32 vector of length 42).
OBS_LAYOUT: dict[str, slice] = {
    "qpos": slice(0, 6),  # arm joint angles, rad (ARM_JOINTS order)
    "qvel": slice(6, 12),  # arm joint velocities, rad/s
    "gripper_gap": slice(12, 13),  # distance between the finger pads, m
    "pinch_pos": slice(13, 16),  # pinch site (between the pads), world, m
    "cup_pos": slice(16, 19),  # cup bottom centre, world, m
    "cup_quat": slice(19, 23),  # cup orientation, w x y z
    "glass_pos": slice(23, 26),  # glass bottom centre, world, m
    "fractions": slice(26, 29),  # liquid in glass, in cup, spilled (each 0..1)
    "target_offset": slice(29, 35),  # joint targets minus joint angles, rad
    "gripper_cmd": slice(35, 36),  # last gripper command, -1 closed .. +1 open
    "pinch_to_grasp": slice(36, 39),  # cup grasp point minus pinch position, m
    "cup_mouth_to_glass": slice(39, 42),  # glass mouth minus cup mouth, m
}
STATE_DIM = 42
#: Index ranges of the "proprio" vector of the "rgb" observation (length 20).
PROPRIO_LAYOUT: dict[str, slice] = {
    "qpos": slice(0, 6),
    "qvel": slice(6, 12),
    "gripper_gap": slice(12, 13),
    "target_offset": slice(13, 19),
    "gripper_cmd": slice(19, 20),
}
PROPRIO_DIM = 20

OBS_MODES = ("state", "rgb", "state+rgb")
CAMERAS = ("overview", "wrist_cam")
RENDER_CAMERAS = ("overview", "wrist_cam", "closeup")
RENDER_MODES = ("rgb_array", "depth_array")

HOME = np.array([0.0, -0.96, 1.16, 0.0, -0.3, 0.0])
FINGER_OPEN, FINGER_CLOSED = 0.057, 0.021  # left finger joint, m
PAD_INSET = 0.008  # pad inner face is this far inside the finger joint position, m
GRASP_HEIGHT = 0.05  # grasp point above the cup bottom, m (the pads centre; near the loaded COM)
LIFT_HEIGHT = 0.12  # cup lift that earns the full lift term, m
TILT_TARGET = 2.0  # cup tilt (rad from upright) that earns the full tilt term
MAX_DELTA = 0.04  # joint target change per env step at |action| = 1, rad
MAX_LEAD = 0.25  # targets stay within this of the measured joint angles, rad
SUCCESS_GLASS, SUCCESS_SPILL = 0.8, 0.1


class ViperXPourEnv(gym.Env):
    """Pour a cup of "liquid" (rigid spheres) into a glass with the ViperX 300 S.

    **Scene.** The vx300s on its table (``assets`` scene, physics step 4 ms), an open cup
    (outer diameter 54 mm, height 85 mm) holding ``n_particles`` frictionless spheres of
    radius 5.5 mm, and a wider glass (diameter 100 mm, height 70 mm). At each reset the cup
    and glass are placed upright at random: cup at 0.39..0.52 m from the arm's base axis
    (where a level side grasp is reachable), glass at 0.30..0.50 m, both within +-0.75 rad of the arm's forward direction, at least
    0.17 m apart and with the glass off the gripper's approach path to the cup. The arm
    starts near the ``home`` keyframe (uniform joint noise of +-``reset_noise`` rad).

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

    * ``"state"``: ``Box(42,)`` float32 laid out as :data:`OBS_LAYOUT`: arm joint angles (6)
      and velocities (6), pad gap (1), pinch position (3), cup position (3) and quaternion
      (4), glass position (3), liquid fractions [glass, cup, spilled] (3), joint targets
      minus angles (6), gripper command (1), pinch-to-grasp-point vector (3), cup mouth to
      glass mouth vector (3).
    * ``"rgb"``: ``Dict(image=Box(0, 255, (H, W, 3), uint8), proprio=Box(20,))``: a camera
      image (``camera=`` "overview" or "wrist_cam", ``image_size=`` H or (H, W)) and
      proprioception only (:data:`PROPRIO_LAYOUT`).
    * ``"state+rgb"``: ``Dict(image=..., state=Box(42,))``.

    **Reward** (per step, all terms documented in ``info["reward_terms"]``)::

        r = 0.1 reach + 0.2 grasped + 0.3 lift + 0.3 over + 0.3 tilt
            + 1.0 f_glass + 10 (f_glass - f_glass_prev) - 10 (f_spill - f_spill_prev)

    ``reach = 1 - tanh(10 |grasp point - pinch|)``; ``grasped`` = both pads touch the cup;
    ``lift = grasped * clip(cup rise / 0.12 m, 0, 1)``; ``over = lift * (1 - tanh(10 d))``
    with ``d`` the horizontal distance from the cup mouth to the glass axis; ``tilt =
    grasped * [d < glass inner radius] * clip(cup tilt / 2 rad, 0, 1)``; ``f_glass`` and
    ``f_spill`` are the fractions of liquid in the glass and spilled (:mod:`envs.liquid`).

    **Episode end.** ``terminated`` when success has become impossible: more than 10 % of
    the liquid spilled, the glass tipped over (> 0.7 rad), or the cup fell off the table.
    ``truncated`` at 300 steps (12 s, from the registration's ``max_episode_steps``) or
    when the simulation goes unstable (MuJoCo warnings or non-finite state; then
    ``info["unstable"] = True`` and the observation is the last finite one).
    ``info["is_success"]``: at least 80 % of the liquid in the glass and at most 10 %
    spilled (evaluate it at the end of the episode). ``info`` also carries
    ``fraction_in_glass``, ``fraction_in_container``, ``fraction_spilled``, ``grasped``.

    **Arguments.**

    * ``obs_mode`` ("state"), ``controller`` ("servo"), ``render_mode`` (None,
      "rgb_array", "depth_array"), ``n_particles`` (16), ``image_size`` (84),
      ``camera`` ("overview"), ``render_width``/``render_height`` (640/480, for render()),
      ``render_camera`` ("overview", "wrist_cam", or "closeup": a view of the glass),
      ``reset_noise`` (0.02 rad).
    * ``start_grasped_prob`` (0.0): probability that an episode starts with the cup
      already lifted in the closed gripper above its drawn position (a curriculum start
      for learning); ``info["start_grasped"]`` says which start was used.
    * ``ctc_friction_ff`` (True): with ``controller="ctc"``, add the model's joint friction
      as a feed-forward on the reference velocity (see :mod:`envs.controllers`).

    **Version history.** v0: first version.
    """

    metadata = {"render_modes": list(RENDER_MODES), "render_fps": 25}

    _KWARGS = (
        "obs_mode", "controller", "render_mode", "n_particles", "image_size", "camera",
        "render_width", "render_height", "render_camera", "reset_noise", "start_grasped_prob",
        "ctc_friction_ff",
    )

    def __init__(
        self,
        obs_mode: str = "state",
        controller: str = "servo",
        render_mode: str | None = None,
        n_particles: int = 16,
        image_size: int | tuple[int, int] = 84,
        camera: str = "overview",
        render_width: int = 640,
        render_height: int = 480,
        render_camera: str = "overview",
        reset_noise: float = 0.02,
        start_grasped_prob: float = 0.0,
        ctc_friction_ff: bool = True,
        **unknown: Any,
    ) -> None:
        if unknown:
            raise ValueError(
                f"unknown argument(s) {sorted(unknown)} for ViperXPour-v0; valid ones: "
                f"{', '.join(self._KWARGS)}"
            )
        _choice("obs_mode", obs_mode, OBS_MODES)
        _choice("controller", controller, tuple(CONTROLLERS))
        _choice("camera", camera, CAMERAS)
        _choice("render_camera", render_camera, RENDER_CAMERAS)
        if render_mode is not None:
            _choice("render_mode", render_mode, RENDER_MODES)
        if isinstance(image_size, (int, np.integer)):
            image_size = (int(image_size), int(image_size))
        if (
            not isinstance(image_size, (tuple, list))
            or len(image_size) != 2
            or not all(isinstance(v, (int, np.integer)) and 8 <= v <= 1024 for v in image_size)
        ):
            raise ValueError(f"image_size must be an int or (H, W) in 8..1024, got {image_size!r}")
        capacity = _particle_capacity()
        if (
            not isinstance(n_particles, (int, np.integer))
            or isinstance(n_particles, bool)
            or not 1 <= n_particles <= capacity
        ):
            raise ValueError(f"n_particles must be an integer in 1..{capacity}, got {n_particles!r}")
        if not 0.0 <= float(start_grasped_prob) <= 1.0:
            raise ValueError(f"start_grasped_prob must be in [0, 1], got {start_grasped_prob!r}")
        if not 0.0 <= float(reset_noise) <= 0.2:
            raise ValueError(f"reset_noise must be in [0, 0.2] rad, got {reset_noise!r}")
        for name, v in (("render_width", render_width), ("render_height", render_height)):
            if not isinstance(v, (int, np.integer)) or not 16 <= v <= 4096:
                raise ValueError(f"{name} must be an integer in 16..4096, got {v!r}")

        self.obs_mode = obs_mode
        self.controller_name = controller
        self.render_mode = render_mode
        self.n_particles = int(n_particles)
        self.image_size = tuple(int(v) for v in image_size)
        self.camera = camera
        self.render_camera = render_camera
        self.render_width, self.render_height = int(render_width), int(render_height)
        self.reset_noise = float(reset_noise)
        self.start_grasped_prob = float(start_grasped_prob)
        self.frame_skip = 10

        self.params = sc.SceneParams(n_particles=self.n_particles, torque=controller == "ctc")
        self.model = sc.build_model(self.params)
        self.data = mujoco.MjData(self.model)
        m = self.model
        # Render buffers large enough for render() at the requested size.
        m.vis.global_.offwidth = max(m.vis.global_.offwidth, self.render_width, self.image_size[1])
        m.vis.global_.offheight = max(m.vis.global_.offheight, self.render_height, self.image_size[0])
        self.dt = m.opt.timestep * self.frame_skip

        self.arm_qpos = np.array([m.joint(j).qposadr[0] for j in ARM_JOINTS])
        self.arm_dofs = np.array([m.joint(j).dofadr[0] for j in ARM_JOINTS])
        self.lo = m.jnt_range[[m.joint(j).id for j in ARM_JOINTS], 0].copy()
        self.hi = m.jnt_range[[m.joint(j).id for j in ARM_JOINTS], 1].copy()
        self.finger_qpos = np.array([m.joint("left_finger").qposadr[0], m.joint("right_finger").qposadr[0]])
        self.cup_id = m.body("cup").id
        self.glass_id = m.body("glass").id
        self.cup_qpos = m.joint("cup_free").qposadr[0]
        self.glass_qpos = m.joint("glass_free").qposadr[0]
        self.pinch_id = m.site("pinch").id
        self.particle_ids = np.array([m.body(f"liquid_{i}").id for i in range(self.n_particles)])
        self.particle_qpos = np.array([m.joint(f"liquid_{i}_x").qposadr[0] for i in range(self.n_particles)])
        self.cup_geoms = np.flatnonzero(m.geom_bodyid == self.cup_id)
        self.pad_geoms = (m.geom("left_finger_pad").id, m.geom("right_finger_pad").id)
        self._bad_warnings = (
            mujoco.mjtWarning.mjWARN_BADQACC,
            mujoco.mjtWarning.mjWARN_BADQPOS,
            mujoco.mjtWarning.mjWARN_BADQVEL,
        )
        self.controller = CONTROLLERS[controller](
            m, self.arm_dofs, self.arm_qpos, friction_ff=bool(ctc_friction_ff)
        )
        self._ik: ArmIK | None = None
        self._obs_renderer: mujoco.Renderer | None = None
        self._renderer: mujoco.Renderer | None = None

        self.action_space = spaces.Box(-1.0, 1.0, (7,), np.float32)
        state_space = spaces.Box(-np.inf, np.inf, (STATE_DIM,), np.float32)
        image_space = spaces.Box(0, 255, (*self.image_size, 3), np.uint8)
        if obs_mode == "state":
            self.observation_space = state_space
        elif obs_mode == "rgb":
            self.observation_space = spaces.Dict(
                {"image": image_space, "proprio": spaces.Box(-np.inf, np.inf, (PROPRIO_DIM,), np.float32)}
            )
        else:
            self.observation_space = spaces.Dict({"image": image_space, "state": state_space})

        self.target = HOME.copy()
        self.finger_cmd = 1.0
        self._fr = Fractions(0.0, 1.0, 0.0)
        self._last_obs: Any = None
        self._cup_rest_z = 0.0
        self._steps = 0

    # ------------------------------------------------------------------ reset
    def reset(self, *, seed: int | None = None, options: dict | None = None):
        super().reset(seed=seed)
        m, d = self.model, self.data
        rng = self.np_random
        mujoco.mj_resetData(m, d)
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
        d.qpos[self.arm_qpos] = q
        d.qpos[self.finger_qpos] = [finger, -finger]
        cup_quat = np.array([np.cos(cup_yaw / 2), 0, 0, np.sin(cup_yaw / 2)])
        d.qpos[self.cup_qpos : self.cup_qpos + 7] = [*cup_pos, *cup_quat]
        d.qpos[self.glass_qpos : self.glass_qpos + 7] = [glass_xy[0], glass_xy[1], 0.0, 1, 0, 0, 0]
        pts = _particle_grid(self.n_particles, rng) + cup_pos
        for adr, p in zip(self.particle_qpos, pts):
            d.qpos[adr : adr + 3] = p
        self.target = q.copy()
        self.controller.reset(d, self.target, self._finger_target())
        mujoco.mj_forward(m, d)
        # Let the liquid settle (and a grasped cup seat in the pads) before the first obs.
        for _ in range(6):
            self.controller.step(d, self.target, self.target, self._finger_target(), self.frame_skip)
        if hasattr(self.controller, "reset_stats"):
            self.controller.reset_stats()
        self._warn0 = [d.warning[w].number for w in self._bad_warnings]
        self._cup_rest_z = 0.0 if grasped else float(d.xipos[self.cup_id][2])
        if grasped:
            self._cup_rest_z = float(d.xipos[self.cup_id][2]) - 0.1
        self._fr = self._fractions()
        self._steps = 0
        obs = self._get_obs()
        self._last_obs = obs
        info = self._info(self._fr, self._is_grasped(), {})
        info["start_grasped"] = grasped
        return obs, info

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
        grasp = cup_pos + np.array([0.0, 0.0, GRASP_HEIGHT + 0.1])
        q, _ = self._ik.solve(grasp, quat_from_yaw_tilt(yaw), q_seed)
        pinch, _ = self._ik.fk(q)
        new_cup = pinch - np.array([0.0, 0.0, GRASP_HEIGHT])
        finger = sc.CUP_RADIUS + PAD_INSET - 0.0005  # pads just pressing on the wall
        return q, new_cup, finger

    # ------------------------------------------------------------------- step
    def step(self, action):
        a = np.asarray(action, dtype=np.float64)
        if a.shape != (7,):
            raise ValueError(f"action must have shape (7,), got {a.shape}")
        if not np.all(np.isfinite(a)):
            raise ValueError(f"action contains non-finite values: {a.tolist()}")
        a = np.clip(a, -1.0, 1.0)
        m, d = self.model, self.data
        prev = self.target.copy()
        q = d.qpos[self.arm_qpos]
        target = np.clip(prev + MAX_DELTA * a[:6], self.lo, self.hi)
        self.target = np.clip(target, q - MAX_LEAD, q + MAX_LEAD)
        self.finger_cmd = float(a[6])
        self.controller.step(d, prev, self.target, self._finger_target(), self.frame_skip)
        self._steps += 1

        if self._unstable():
            info = self._info(self._fr, False, {})
            info["unstable"] = True
            return _copy_obs(self._last_obs), 0.0, False, True, info

        fr = self._fractions()
        grasped = self._is_grasped()
        reward, terms = self._reward(fr, grasped)
        self._fr = fr
        obs = self._get_obs()
        self._last_obs = obs
        glass_tilt = np.arccos(np.clip(d.xmat[self.glass_id][8], -1.0, 1.0))
        terminated = bool(
            fr.spilled > SUCCESS_SPILL or glass_tilt > 0.7 or d.xpos[self.cup_id][2] < -0.05
        )
        info = self._info(fr, grasped, terms)
        return obs, reward, terminated, False, info

    def _finger_target(self) -> float:
        return FINGER_CLOSED + 0.5 * (self.finger_cmd + 1.0) * (FINGER_OPEN - FINGER_CLOSED)

    def _unstable(self) -> bool:
        d = self.data
        if any(d.warning[w].number > n0 for w, n0 in zip(self._bad_warnings, self._warn0)):
            return True
        return not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel)))

    # ------------------------------------------------------------ quantities
    def _fractions(self) -> Fractions:
        d = self.data
        return liquid_fractions(
            d.xpos[self.particle_ids],
            d.xpos[self.cup_id], d.xmat[self.cup_id].reshape(3, 3),
            d.xpos[self.glass_id], d.xmat[self.glass_id].reshape(3, 3),
            sc.CUP_INNER_RADIUS, sc.CUP_HEIGHT + sc.PARTICLE_RADIUS,
            sc.GLASS_INNER_RADIUS, sc.GLASS_HEIGHT,
        )

    def _is_grasped(self) -> bool:
        d = self.data
        if d.ncon == 0:
            return False
        g = d.contact.geom[: d.ncon]
        touching = np.isin(g[:, 0], self.cup_geoms) | np.isin(g[:, 1], self.cup_geoms)
        other = np.where(np.isin(g[:, 0], self.cup_geoms), g[:, 1], g[:, 0])[touching]
        return bool(self.pad_geoms[0] in other and self.pad_geoms[1] in other)

    def _points(self):
        d = self.data
        cup_mat = d.xmat[self.cup_id].reshape(3, 3)
        cup_pos = d.xpos[self.cup_id]
        grasp = cup_pos + cup_mat[:, 2] * GRASP_HEIGHT
        cup_mouth = cup_pos + cup_mat[:, 2] * sc.CUP_HEIGHT
        glass_mat = d.xmat[self.glass_id].reshape(3, 3)
        glass_mouth = d.xpos[self.glass_id] + glass_mat[:, 2] * sc.GLASS_HEIGHT
        return grasp, cup_mouth, glass_mouth, cup_mat

    def _reward(self, fr: Fractions, grasped: bool) -> tuple[float, dict[str, float]]:
        d = self.data
        grasp, cup_mouth, glass_mouth, cup_mat = self._points()
        reach = 1.0 - np.tanh(10.0 * np.linalg.norm(grasp - d.site_xpos[self.pinch_id]))
        g = float(grasped)
        lift = g * float(np.clip((d.xipos[self.cup_id][2] - self._cup_rest_z) / LIFT_HEIGHT, 0, 1))
        dxy = float(np.linalg.norm(cup_mouth[:2] - glass_mouth[:2]))
        over = lift * (1.0 - np.tanh(10.0 * dxy))
        tilt_angle = float(np.arccos(np.clip(cup_mat[2, 2], -1.0, 1.0)))
        tilt = g * float(dxy < sc.GLASS_INNER_RADIUS) * min(tilt_angle / TILT_TARGET, 1.0)
        d_glass = fr.in_glass - self._fr.in_glass
        d_spill = fr.spilled - self._fr.spilled
        terms = {
            "reach": 0.1 * reach,
            "grasped": 0.2 * g,
            "lift": 0.3 * lift,
            "over": 0.3 * over,
            "tilt": 0.3 * tilt,
            "in_glass": 1.0 * fr.in_glass,
            "pour": 10.0 * d_glass,
            "spill": -10.0 * d_spill,
        }
        return float(sum(terms.values())), terms

    def _info(self, fr: Fractions, grasped: bool, terms: dict[str, float]) -> dict[str, Any]:
        return {
            "fraction_in_glass": fr.in_glass,
            "fraction_in_container": fr.in_container,
            "fraction_spilled": fr.spilled,
            "is_success": bool(fr.in_glass >= SUCCESS_GLASS and fr.spilled <= SUCCESS_SPILL),
            "grasped": grasped,
            "unstable": False,
            "reward_terms": terms,
        }

    def _state_vector(self) -> np.ndarray:
        d = self.data
        q = d.qpos[self.arm_qpos]
        grasp, cup_mouth, glass_mouth, _ = self._points()
        pinch = d.site_xpos[self.pinch_id]
        gap = 2.0 * (d.qpos[self.finger_qpos[0]] - PAD_INSET)
        out = np.concatenate(
            [
                q,
                d.qvel[self.arm_dofs],
                [gap],
                pinch,
                d.xpos[self.cup_id],
                d.xquat[self.cup_id],
                d.xpos[self.glass_id],
                [self._fr.in_glass, self._fr.in_container, self._fr.spilled],
                self.target - q,
                [self.finger_cmd],
                grasp - pinch,
                glass_mouth - cup_mouth,
            ]
        )
        return out.astype(np.float32)

    def _proprio(self, state: np.ndarray) -> np.ndarray:
        return np.concatenate([state[0:13], state[29:36]]).astype(np.float32)

    def _get_obs(self):
        state = self._state_vector()
        if self.obs_mode == "state":
            return state
        image = self._camera_image()
        if self.obs_mode == "rgb":
            return {"image": image, "proprio": self._proprio(state)}
        return {"image": image, "state": state}

    # -------------------------------------------------------------- rendering
    def _camera_image(self) -> np.ndarray:
        if self._obs_renderer is None:
            h, w = self.image_size
            vis = self.model.vis
            q = vis.quality
            saved = (vis.global_.offwidth, vis.global_.offheight, q.offsamples,
                     q.numslices, q.numstacks, q.numquads)
            # The GL context takes its offscreen buffer size and its primitive meshes
            # from the model when it is made. For small observation images: a buffer of
            # the image's size without multisampling, and coarse spheres/cylinders
            # (invisible at 84 px) render several times faster on a software GL
            # (llvmpipe) than the anti-aliased, finely tessellated render() context.
            vis.global_.offwidth, vis.global_.offheight, q.offsamples = w, h, 0
            q.numslices, q.numstacks, q.numquads = 10, 6, 1
            try:
                self._obs_renderer = mujoco.Renderer(self.model, h, w)
            finally:
                (vis.global_.offwidth, vis.global_.offheight, q.offsamples,
                 q.numslices, q.numstacks, q.numquads) = saved
            # Shadows and the floor's reflection cost more than the rest of a small
            # render; observations go without them.
            flags = self._obs_renderer.scene.flags
            flags[mujoco.mjtRndFlag.mjRND_SHADOW] = 0
            flags[mujoco.mjtRndFlag.mjRND_REFLECTION] = 0
        self._obs_renderer.update_scene(self.data, camera=self.camera)
        return self._obs_renderer.render().copy()

    def render(self):
        if self.render_mode is None:
            gym.logger.warn("render() called without a render_mode; pass render_mode='rgb_array'")
            return None
        if self._renderer is None:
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

    def close(self):
        for r in (self._obs_renderer, self._renderer):
            if r is not None:
                r.close()
        self._obs_renderer = self._renderer = None


def _copy_obs(obs: Any) -> Any:
    if isinstance(obs, dict):
        return {k: v.copy() for k, v in obs.items()}
    return obs.copy()


def _choice(name: str, value: Any, valid: tuple[str, ...]) -> None:
    if value not in valid:
        raise ValueError(f"unknown {name} {value!r}; valid values: {', '.join(map(repr, valid))}")


_SPACING = 2 * sc.PARTICLE_RADIUS + 0.0008  # centre spacing of the initial particle grid, m
_RING = (
    [(0.0, 0.0)] + [(_SPACING * np.cos(k * np.pi / 3), _SPACING * np.sin(k * np.pi / 3)) for k in range(6)]
)


def _layers() -> list[float]:
    z, out = sc.CUP_BOTTOM + sc.PARTICLE_RADIUS + 0.0008, []
    while z + sc.PARTICLE_RADIUS <= sc.CUP_HEIGHT:
        out.append(z)
        z += _SPACING
    return out


def _particle_capacity() -> int:
    return len(_RING) * len(_layers())


def _particle_grid(n: int, rng: np.random.Generator) -> np.ndarray:
    """Initial particle positions (n, 3) in the upright cup's frame (hexagonal layers)."""
    pts = []
    for li, z in enumerate(_layers()):
        rot = li * np.pi / 6  # alternate layers turned so spheres nest
        for x, y in _RING:
            pts.append((x * np.cos(rot) - y * np.sin(rot), x * np.sin(rot) + y * np.cos(rot), z))
    pts = np.array(pts[:n])
    pts[:, :2] += rng.uniform(-0.0008, 0.0008, (n, 2))
    return pts
