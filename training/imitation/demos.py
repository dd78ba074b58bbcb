"""Expert demonstrations for SB3 agents: collection, behaviour cloning (BC), DAgger, replay prefill.

The scripted expert (``envs.expert``) solves the task from the ``"state"`` observation. We use it
three ways:

1. **Demonstrations**: roll the expert out in the (raw, un-normalised) training ``VecEnv`` and keep
   every transition (obs, action, reward, next obs, done).
2. **Behaviour cloning + DAgger**: fit the SB3 policy's actor to the expert's actions (MSE on the
   deterministic action plus a small Gaussian negative log-likelihood so the exploration noise
   shrinks too); then roll out the *learner*, label the states it visits with the expert's action,
   aggregate and refit (DAgger, Ross et al. 2011). This fixes BC's compounding errors on states the
   expert never visits.
3. **Replay prefill**: for SAC/TD3 every collected transition (expert and DAgger rollouts) goes into
   the replay buffer before RL starts, and the critics are warmed up on it with the actor frozen so
   the first actor updates follow a sensible Q-function instead of a random one.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any, Callable

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import PPO, SAC, TD3
from stable_baselines3.common.base_class import BaseAlgorithm
from stable_baselines3.common.off_policy_algorithm import OffPolicyAlgorithm
from stable_baselines3.common.vec_env import VecEnv, VecNormalize
from tqdm.auto import tqdm

from training.imitation.minibatch import minibatch_fit

Obs = np.ndarray | dict[str, np.ndarray]


# ---------------------------------------------------------------------------------------------
# observation helpers (Box obs are arrays, Dict obs are dicts of arrays with the same batch axis)

def _obs_index(obs: Obs, i: int) -> Obs:
    return {k: v[i] for k, v in obs.items()} if isinstance(obs, dict) else obs[i]


def _obs_copy(obs: Obs) -> Obs:
    return {k: np.array(v) for k, v in obs.items()} if isinstance(obs, dict) else np.array(obs)


def _obs_concat(chunks: list[Obs]) -> Obs:
    if isinstance(chunks[0], dict):
        return {k: np.concatenate([c[k] for c in chunks]) for k in chunks[0]}
    return np.concatenate(chunks)


def _obs_take(obs: Obs, idx: np.ndarray) -> Obs:
    return {k: v[idx] for k, v in obs.items()} if isinstance(obs, dict) else obs[idx]


def _obs_len(obs: Obs) -> int:
    return len(next(iter(obs.values()))) if isinstance(obs, dict) else len(obs)


# ---------------------------------------------------------------------------------------------

@dataclass
class Transitions:
    """Time-major batches from a ``VecEnv``: each entry has shape ``(T, n_envs, ...)`` stacked later.

    ``actions`` were executed; ``expert_actions`` are the expert's labels for the same observations.
    """

    obs: list[Obs] = field(default_factory=list)
    next_obs: list[Obs] = field(default_factory=list)
    actions: list[np.ndarray] = field(default_factory=list)
    expert_actions: list[np.ndarray] = field(default_factory=list)
    rewards: list[np.ndarray] = field(default_factory=list)
    dones: list[np.ndarray] = field(default_factory=list)
    infos: list[list[dict]] = field(default_factory=list)
    episodes: int = 0
    successes: int = 0

    @property
    def steps(self) -> int:
        """Environment steps (each batch row counts once per env)."""
        return sum(len(a) for a in self.actions)

    def flat_obs(self) -> Obs:
        return _obs_concat(self.obs)

    def flat_expert_actions(self) -> np.ndarray:
        return np.concatenate(self.expert_actions)


ExpertFactory = Callable[[], Any]


def collect(venv: VecEnv, expert_factory: ExpertFactory, episodes: int, learner=None, beta: float = 0.0,
            noise_std: float = 0.0, seed: int = 0, desc: str = "expert demos",
            replay: bool = True, keep: tuple[str, ...] | None = None) -> Transitions:
    """Roll out ``learner`` (or the expert when None) until ``episodes`` episodes have finished,
    labelling every observation with the expert's action.

    With a learner, each step executes the expert's action with probability ``beta`` instead
    (DAgger's mixture policy): the scripted expert follows a timed plan, so its labels are most
    meaningful near its own trajectory, and mixing keeps the visited states there while still
    exposing the learner's own mistakes.

    Without a learner, ``noise_std`` adds Gaussian noise to the executed expert actions while the
    labels stay the expert's clean actions (DART, Laskey et al. 2017): the expert is shown
    recovering from small perturbations, on its own clock, so its labels stay consistent.

    ``venv`` must be the raw env (not the ``VecNormalize`` wrapper): raw observations are what the
    expert needs and what SB3 stores in replay buffers. ``learner`` acts on raw observations
    (e.g. :class:`training.policy_io.LoadedPolicy`, which normalises internally).

    ``replay=False`` keeps only what cloning needs (observations, executed and expert actions),
    not next observations, rewards, dones and infos: half the memory for image observations.
    ``keep`` (Dict observations): the keys of the stored observations (the expert and the learner
    still see all of them); None keeps every key.
    """
    n = venv.num_envs
    experts = [expert_factory() for _ in range(n)]
    states: list[Any] = [None] * n
    starts = np.ones(n, dtype=bool)
    obs = venv.reset()
    rng = np.random.default_rng(seed)
    out = Transitions()
    bar = tqdm(total=episodes, desc=desc, unit="ep")
    while out.episodes < episodes:
        expert_act = np.empty((n, *venv.action_space.shape), dtype=np.float32)
        for i in range(n):
            a, states[i] = experts[i].predict(_obs_index(obs, i), state=states[i],
                                              episode_start=np.array([starts[i]]), deterministic=True)
            expert_act[i] = a
        if learner is None:
            act = expert_act
            if noise_std > 0:
                act = np.clip(expert_act + rng.normal(0.0, noise_std, expert_act.shape), -1, 1).astype(np.float32)
        else:
            act, _ = learner.predict(obs, deterministic=True)
            act = np.asarray(act, dtype=np.float32).reshape(expert_act.shape).copy()
            use_expert = rng.random(n) < beta
            act[use_expert] = expert_act[use_expert]
        new_obs, rewards, dones, infos = venv.step(act)
        next_obs = _obs_copy(new_obs)
        for i, done in enumerate(dones):
            if done and infos[i].get("terminal_observation") is not None:
                term = infos[i]["terminal_observation"]
                if isinstance(next_obs, dict):
                    for k in next_obs:
                        next_obs[k][i] = term[k]
                else:
                    next_obs[i] = term
                out.episodes += 1
                out.successes += int(bool(infos[i].get("is_success", False)))
                bar.update(1)
                bar.set_postfix(success=f"{out.successes / out.episodes:.2f}")
        out.obs.append(_obs_copy(obs if keep is None else {k: obs[k] for k in keep}))
        out.actions.append(act.copy())
        out.expert_actions.append(expert_act)
        if replay:
            out.next_obs.append(next_obs)
            out.rewards.append(np.asarray(rewards, dtype=np.float32).copy())
            out.dones.append(np.asarray(dones, dtype=bool).copy())
            out.infos.append([dict(x) for x in infos])
        starts = np.asarray(dones, dtype=bool)
        obs = new_obs
    bar.close()
    return out


def update_obs_stats(vecnorm: VecNormalize, data: list[Transitions]) -> None:
    """Fit the normaliser's running mean/variance to the collected raw observations."""
    if not vecnorm.norm_obs:
        return
    obs = _obs_concat([d.flat_obs() for d in data])
    if isinstance(obs, dict):
        for k in vecnorm.norm_obs_keys:
            vecnorm.obs_rms[k].update(obs[k])
    else:
        vecnorm.obs_rms.update(obs)


def _stochastic_parts(model: BaseAlgorithm, obs_t) -> tuple[th.Tensor, Any]:
    """(deterministic action in [-1, 1], action distribution) of the model's actor."""
    if isinstance(model, SAC):
        mean, log_std, _ = model.actor.get_action_dist_params(obs_t)
        dist = model.actor.action_dist.proba_distribution(mean, log_std)
        return th.tanh(mean), dist
    if isinstance(model, PPO):
        dist = model.policy.get_distribution(obs_t)
        return dist.distribution.mean, dist
    raise TypeError(type(model).__name__)


def behaviour_clone(model: BaseAlgorithm, obs: Obs, actions: np.ndarray, epochs: int, batch_size: int,
                    lr: float, nll_weight: float = 0.02, desc: str = "behaviour cloning") -> float:
    """Fit the model's actor to ``actions`` (in the env's [-1, 1] action space) for normalised
    ``obs``; returns the final epoch's mean MSE of the deterministic action."""
    policy = model.policy
    policy.set_training_mode(True)
    params = list(model.actor.parameters()) if isinstance(model, (SAC, TD3)) else list(policy.parameters())
    target_all = np.clip(actions.astype(np.float32), -1.0, 1.0)

    def loss_of(idx: np.ndarray) -> tuple[th.Tensor, th.Tensor]:
        obs_t, _ = policy.obs_to_tensor(_obs_take(obs, idx))
        target = th.as_tensor(target_all[idx], device=policy.device)
        if isinstance(model, TD3):
            mse = F.mse_loss(model.actor(obs_t), target)
            return mse, mse
        pred, dist = _stochastic_parts(model, obs_t)
        mse = F.mse_loss(pred, target)
        # Tanh-squashed targets must stay inside (-1, 1) for a finite log-likelihood.
        log_prob = dist.log_prob(th.clamp(target, -0.97, 0.97))
        return mse + nll_weight * (-log_prob.mean() / target.shape[1]), mse

    # The cosine decay's fine end fits the expert's steep (high-gain) feedback law.
    mse_epoch = minibatch_fit(params, np.arange(_obs_len(obs)), loss_of, epochs=epochs, batch_size=batch_size,
                              lr=lr, seed=0, desc=desc, sort_batches=False)
    if isinstance(model, TD3):
        model.actor_target.load_state_dict(model.actor.state_dict())
    policy.set_training_mode(False)
    return mse_epoch


def prefill_replay_buffer(model: OffPolicyAlgorithm, data: list[Transitions]) -> int:
    """Add every collected transition to the model's replay buffer; returns how many were added."""
    added = 0
    for d in data:
        for obs, nxt, act, rew, done, infos in zip(d.obs, d.next_obs, d.actions, d.rewards, d.dones, d.infos,
                                                   strict=True):
            model.replay_buffer.add(obs, nxt, act, rew, done, infos)
            added += len(act)
    return added


def warmup_critic(model: OffPolicyAlgorithm, gradient_steps: int) -> None:
    """Train the critic(s) on the replay buffer with the actor frozen (SAC/TD3)."""
    if gradient_steps <= 0:
        return
    actor_params = list(model.actor.parameters())
    flags = [p.requires_grad for p in actor_params]
    for p in actor_params:
        p.requires_grad_(False)
    try:
        chunk = 250
        for s in tqdm(range(0, gradient_steps, chunk), desc="critic warm-up", unit="x250 steps"):
            model.train(gradient_steps=min(chunk, gradient_steps - s), batch_size=model.batch_size)
    finally:
        for p, f in zip(actor_params, flags, strict=True):
            p.requires_grad_(f)
