"""Distillation's data: the expert's image episodes as a :class:`Dataset` (image, teacher vector,
expert action, episode id), the estimator-only layout scenes and the head-only state episodes."""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from stable_baselines3 import SAC
from tqdm.auto import tqdm

from envs.pour_env import FIRST_IMAGE
from training.imitation import demos
from training.env_spec import EnvSpec
from training.experts import expert_factory_for
from training.image_policy import StateIndex, student_obs
from training.imitation.distill_request import DistillRequest, head_spec
from training.rl.vec import close_vec_env, make_vec_env

__all__ = ["LAYOUT_SEED", "HEAD_SEED", "first_rows", "Dataset", "KEPT_KEYS", "collect_layouts",
           "HeadEpisodes", "collect_head_episodes"]


#: The layout scenes' first seed (plus --seed): far from the expert's (from --seed) and the evaluations' seeds.
LAYOUT_SEED = 100_000


#: The head-only expert episodes' first env seed (plus --seed): apart from the image episodes' and the layouts'.
HEAD_SEED = 200_000


def first_rows(episode: np.ndarray) -> np.ndarray:
    """(N,) episode ids -> (N,) int64: the row of each row's episode's first row (its reset frame,
    when the rows of an episode are in time order)."""
    ids, first = np.unique(episode, return_index=True)
    return first[np.searchsorted(ids, episode)].astype(np.int64)


@dataclass
class Dataset:
    """Aggregated steps: images (N, H, W, 3) uint8, teacher vectors (N, D) float32 (state + time
    feature), expert actions (N, 7) in [-1, 1], and each step's episode id (N,) for splits.
    ``memory``: the student also sees each episode's first image (the env's ``first_image``),
    looked up as the episode's first row (kept once, not with every step)."""

    images: np.ndarray
    teacher: np.ndarray
    actions: np.ndarray
    episode: np.ndarray
    memory: bool = False

    def __post_init__(self) -> None:
        self.first = first_rows(self.episode)

    @property
    def steps(self) -> int:
        return len(self.actions)

    def student(self, idx: np.ndarray, index: StateIndex) -> dict[str, np.ndarray]:
        out = {"image": self.images[idx], "proprio": self.teacher[idx][:, list(index.proprio)],
               "time": self.teacher[idx][:, [index.time]]}
        if self.memory:
            out[FIRST_IMAGE] = self.images[self.first[idx]]
        return out

    @staticmethod
    def concat(parts: list["Dataset"]) -> "Dataset":
        offset, eps = 0, []
        for p in parts:
            eps.append(p.episode + offset)
            offset += int(p.episode.max()) + 1 if len(p.episode) else 0
        return Dataset(np.concatenate([p.images for p in parts]), np.concatenate([p.teacher for p in parts]),
                       np.concatenate([p.actions for p in parts]), np.concatenate(eps),
                       memory=any(p.memory for p in parts))


class _ExpertOnState:
    """The scripted expert on ``"state+rgb"`` observations: it reads the ``state`` key only."""

    def __init__(self, expert):
        self.expert = expert

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.expert.predict(obs["state"], state=state, episode_start=episode_start,
                                   deterministic=deterministic)


class _StudentOnTeacherObs:
    """The student acting in the teacher's env (DAgger): it is shown the ``"rgb"`` part only."""

    def __init__(self, model: SAC):
        self.model = model

    def predict(self, obs, state=None, episode_start=None, deterministic: bool = True):
        return self.model.predict(student_obs(obs), state=state, episode_start=episode_start,
                                  deterministic=deterministic)


#: What the collected steps keep of the teacher's observation: the first image is each episode's
#: first frame (:class:`Dataset`), not stored again with every step.
KEPT_KEYS = ("image", "state", "time")


def _dataset(t: demos.Transitions, memory: bool = False) -> Dataset:
    obs = t.flat_obs()
    n_envs = t.obs[0]["state"].shape[0]
    # Episode ids per env: a new episode starts after each executed step whose env finished.
    steps = len(t.obs)
    ep = np.zeros((steps, n_envs), dtype=np.int64)
    # The teacher's episode ends are not kept (replay=False); the time feature resets to 1 at each
    # start, which marks them.
    times = np.stack([o["time"][:, 0] for o in t.obs])
    counter = np.arange(n_envs)
    for s in range(steps):
        if s > 0:
            new = times[s] >= times[s - 1]  # strictly falling within an episode; a reset returns to 1
            counter = np.where(new, counter + n_envs, counter)
        ep[s] = counter
    teacher = np.concatenate([obs["state"], obs["time"]], axis=1).astype(np.float32)
    return Dataset(images=obs["image"], teacher=teacher, actions=t.flat_expert_actions().astype(np.float32),
                   episode=ep.reshape(-1), memory=memory)


def collect_layouts(spec: EnvSpec, *, layouts: int, steps: int, every: int, grasped: float,
                    seed: int, progress: bool = True) -> Dataset:
    """Estimator-only frames of ``layouts`` fresh scenes (no expert; the actions are zeros, unused).

    An expert episode shows one cup and glass layout for 400 frames, and its arm always heads for
    the cup; the estimator needs many layouts, and arm poses that do not follow the objects. Each
    scene here is an env reset (seed ``seed + k``; with probability ``grasped`` the cup starts in
    the gripper) and ``steps`` steps of one random constant action, so that the arm sweeps up to
    ``0.04 * steps`` rad per joint in a random direction; every ``every``-th frame is kept, the
    first included. ``spec``: the teacher's (``"state+rgb"``, with the time feature)."""
    env = spec.replace(start_grasped_prob=grasped).make(monitor=False)
    rng = np.random.default_rng(seed)
    images, teacher, episode = [], [], []
    try:
        for k in tqdm(range(layouts), desc="layout scenes", disable=not progress):
            obs, _ = env.reset(seed=seed + k)
            action = rng.uniform(-1.0, 1.0, size=env.action_space.shape).astype(np.float32)
            for t in range(steps + 1):
                if t % every == 0:
                    images.append(obs["image"])
                    teacher.append(np.concatenate([obs["state"], obs["time"]]).astype(np.float32))
                    episode.append(k)
                if t == steps:
                    break
                obs, _, term, trunc, _ = env.step(action)
                if term or trunc:
                    break
    finally:
        env.close()
    return Dataset(images=np.stack(images), teacher=np.stack(teacher),
                   actions=np.zeros((len(images), 7), np.float32), episode=np.asarray(episode, dtype=np.int64),
                   memory=bool(spec.env_kwargs.get(FIRST_IMAGE, False)))


class HeadEpisodes(NamedTuple):
    """The head-only expert episodes: (N, D) teacher vectors laid out as :class:`Dataset`'s (the state
    observation is the state with the time feature last), (N, 7) expert actions, the episodes
    finished (``demos.collect`` stops once enough have, so with several envs it can be a few more,
    and the steps of unfinished ones are kept too) and the expert's success rate over them."""

    teacher: np.ndarray
    actions: np.ndarray
    episodes: int
    success: float


def collect_head_episodes(req: DistillRequest) -> HeadEpisodes:
    """``req.head_episodes`` expert (DART) episodes in ``obs_mode="state"`` (same controller, the time
    feature, env seeds from ``HEAD_SEED + req.seed``)."""
    spec = head_spec(req)
    venv = make_vec_env(spec, n_envs=req.n_envs, seed=HEAD_SEED + req.seed)
    try:
        raw = demos.collect(venv, expert_factory_for(spec), req.head_episodes, noise_std=req.noise_std,
                            seed=HEAD_SEED + req.seed, desc=f"head-only expert demos (noise {req.noise_std})",
                            replay=False)
    finally:
        close_vec_env(venv)
    return HeadEpisodes(raw.flat_obs().astype(np.float32), raw.flat_expert_actions().astype(np.float32),
                        raw.episodes, raw.successes / max(raw.episodes, 1))
