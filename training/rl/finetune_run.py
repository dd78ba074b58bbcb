"""RL fine-tuning of a cloned SAC policy (the library behind ``python -m training.finetune``): the
methods file, FineTuneSAC, the request, its checks and the run.
"""

from __future__ import annotations

import json
import time
from dataclasses import asdict, dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch as th
import torch.nn.functional as F
from stable_baselines3 import SAC
from stable_baselines3.common.buffers import ReplayBuffer
from stable_baselines3.common.callbacks import BaseCallback
from stable_baselines3.common.logger import configure
from stable_baselines3.common.type_aliases import ReplayBufferSamples
from stable_baselines3.common.utils import polyak_update

from outputs import OutputPathError, check_output_dir, provenance
from outputs import argtypes
from training.rl.callbacks import Evaluator
from training.rl.checkpoint import Checkpoint, latest_checkpoint
from training.rl.config import CONFIG_DIR, apply_override
from training.env_spec import EnvSpec
from training.policy_io import atomic_write_json, read_vecnormalize, save_policy
from training.request import RunRequest
from training.rl.vec import close_vec_env, make_vec_env

__all__ = ["FineTuneSAC", "FineTuneRequest", "FineTuneResult", "load_methods", "run_finetune"]

CONFIG = CONFIG_DIR / "finetune.json"


def load_methods(path: Path = CONFIG, overrides: list[str] | None = None) -> dict[str, dict[str, Any]]:
    """The methods' settings (``methods`` block of ``path``), each checked; ``overrides`` are
    ``METHOD.KEY=VALUE`` strings (JSON values)."""
    try:
        doc = json.loads(Path(path).read_text())
    except (OSError, json.JSONDecodeError) as exc:
        raise ValueError(f"cannot read fine-tuning config {path}: {exc}") from None
    methods = doc.get("methods")
    if not isinstance(methods, dict) or not methods:
        raise ValueError(f"{path}: no 'methods' block")
    methods = {k: dict(v) for k, v in methods.items()}
    for item in overrides or []:
        apply_override(methods, item)
    for name, m in methods.items():
        _check_method(path, name, m)
    return methods


_KEYS = {"about", "demo_fraction", "bc_weight", "actor_lr", "critic_lr", "critic_warmup_steps", "q_clip",
         "train_freq", "gradient_steps", "batch_size"}


def _check_method(path: Path, name: str, m: dict[str, Any]) -> None:
    where = f"{path}: methods.{name}"
    unknown = set(m) - _KEYS
    if unknown:
        raise ValueError(f"{where}: unknown key(s) {sorted(unknown)}; valid: {sorted(_KEYS)}")
    missing = _KEYS - {"about"} - set(m)
    if missing:
        raise ValueError(f"{where}: missing key(s) {sorted(missing)}")
    df = m["demo_fraction"]
    if not (df == "proportional" or (isinstance(df, (int, float)) and 0.0 <= df <= 1.0)):
        raise ValueError(f"{where}.demo_fraction must be 'proportional' or in [0, 1], got {df!r}")
    if not (isinstance(m["bc_weight"], (int, float)) and m["bc_weight"] >= 0):
        raise ValueError(f"{where}.bc_weight must be >= 0, got {m['bc_weight']!r}")
    if m["bc_weight"] > 0 and df == 0:
        raise ValueError(f"{where}: bc_weight {m['bc_weight']} needs demos in the batch (demo_fraction > 0)")
    for k in ("actor_lr", "critic_lr"):
        if not (isinstance(m[k], (int, float)) and m[k] > 0):
            raise ValueError(f"{where}.{k} must be > 0, got {m[k]!r}")
    for k in ("critic_warmup_steps", "train_freq", "gradient_steps", "batch_size"):
        if not (isinstance(m[k], int) and m[k] >= (0 if k == "critic_warmup_steps" else 1)):
            raise ValueError(f"{where}.{k} must be an integer >= {0 if k == 'critic_warmup_steps' else 1}, "
                             f"got {m[k]!r}")
    q = m["q_clip"]
    if q is not None and not (isinstance(q, list) and len(q) == 2
                              and all(isinstance(v, (int, float)) and np.isfinite(v) for v in q) and q[0] < q[1]):
        raise ValueError(f"{where}.q_clip must be null or [low, high], finite with low < high, got {q!r}")


class FineTuneSAC(SAC):
    """SAC whose gradient step can mix a fixed demonstration buffer into every batch, add a
    behaviour-cloning term to the actor loss, clip the critic's targets and give the actor its own
    learning rate (attributes set by :meth:`configure`; with their defaults it is SB3's SAC update).

    Shapes: a batch of ``batch_size`` rows, ``n_demo`` of them from ``demo_buffer`` first."""

    demo_buffer: ReplayBuffer | None = None
    demo_fraction: float | str = 0.0
    bc_weight: float = 0.0
    actor_lr: float | None = None
    q_clip: tuple[float, float] | None = None
    frozen_actor: bool = False

    def _excluded_save_params(self) -> list[str]:
        # The demos stay in the start run's checkpoint: a saved policy without them is 3 MB, not 150.
        return super()._excluded_save_params() + ["demo_buffer", "_mix_rng", "bc_losses"]

    def configure(self, *, demo_buffer: ReplayBuffer | None, demo_fraction: float | str, bc_weight: float,
                  actor_lr: float | None, q_clip: tuple[float, float] | None, seed: int = 0) -> None:
        self.demo_buffer, self.demo_fraction, self.bc_weight = demo_buffer, demo_fraction, float(bc_weight)
        self.actor_lr, self.q_clip = actor_lr, (None if q_clip is None else (float(q_clip[0]), float(q_clip[1])))
        self._mix_rng = np.random.default_rng(seed)
        self.bc_losses: list[float] = []

    def _n_demo(self, batch: int) -> int:
        # size() counts rows of n_envs transitions each.
        demo = 0 if self.demo_buffer is None else self.demo_buffer.size() * self.demo_buffer.n_envs
        online = self.replay_buffer.size() * self.replay_buffer.n_envs
        if demo == 0:
            return 0
        if online < batch:  # too little online data yet: the demos alone
            return batch
        if self.demo_fraction == "proportional":
            return int(self._mix_rng.binomial(batch, demo / (demo + online)))
        return int(round(float(self.demo_fraction) * batch))

    def sample_batch(self, batch: int) -> tuple[ReplayBufferSamples, int]:
        """``batch`` transitions (normalised by the env's VecNormalize), the demos' first; and how
        many come from the demos."""
        n_demo = self._n_demo(batch)
        parts = []
        if n_demo:
            parts.append(self.demo_buffer.sample(n_demo, env=self._vec_normalize_env))
        if batch - n_demo:
            parts.append(self.replay_buffer.sample(batch - n_demo, env=self._vec_normalize_env))
        if len(parts) == 1:
            return parts[0], n_demo

        def cat(a, b):
            if a is None:
                return None
            if isinstance(a, dict):
                return {k: th.cat([a[k], b[k]]) for k in a}
            return th.cat([a, b])

        fields = {f: cat(getattr(parts[0], f), getattr(parts[1], f)) for f in parts[0]._fields}
        return ReplayBufferSamples(**fields), n_demo

    def train(self, gradient_steps: int, batch_size: int = 64) -> None:
        self.policy.set_training_mode(True)
        optimizers = [self.actor.optimizer, self.critic.optimizer]
        if self.ent_coef_optimizer is not None:
            optimizers.append(self.ent_coef_optimizer)
        self._update_learning_rate(optimizers)
        if self.actor_lr is not None:  # SB3 sets one rate for all; the actor's is its own here
            for g in self.actor.optimizer.param_groups:
                g["lr"] = self.actor_lr
        critic_losses, actor_losses, ent_coefs, ent_losses = [], [], [], []
        for step in range(gradient_steps):
            data, n_demo = self.sample_batch(batch_size)
            discounts = data.discounts if getattr(data, "discounts", None) is not None else self.gamma
            if self.use_sde:  # log_std may have changed since the last step
                self.actor.reset_noise()
            actions_pi, log_prob = self.actor.action_log_prob(data.observations)
            log_prob = log_prob.reshape(-1, 1)
            if self.ent_coef_optimizer is not None and self.log_ent_coef is not None:
                ent_coef = th.exp(self.log_ent_coef.detach())
                if not self.frozen_actor:
                    ent_loss = -(self.log_ent_coef * (log_prob + self.target_entropy).detach()).mean()
                    ent_losses.append(ent_loss.item())
                    self.ent_coef_optimizer.zero_grad()
                    ent_loss.backward()
                    self.ent_coef_optimizer.step()
            else:
                ent_coef = self.ent_coef_tensor
            ent_coefs.append(ent_coef.item())
            with th.no_grad():
                next_actions, next_log_prob = self.actor.action_log_prob(data.next_observations)
                next_q = th.min(th.cat(self.critic_target(data.next_observations, next_actions), dim=1),
                                dim=1, keepdim=True)[0] - ent_coef * next_log_prob.reshape(-1, 1)
                target = data.rewards + (1 - data.dones) * discounts * next_q
                if self.q_clip is not None:
                    target = target.clamp(*self.q_clip)
            current = self.critic(data.observations, data.actions)
            critic_loss = 0.5 * sum(F.mse_loss(q, target) for q in current)
            critic_losses.append(critic_loss.item())
            self.critic.optimizer.zero_grad()
            critic_loss.backward()
            self.critic.optimizer.step()
            if not self.frozen_actor:
                q_pi = th.min(th.cat(self.critic(data.observations, actions_pi), dim=1), dim=1, keepdim=True)[0]
                actor_loss = (ent_coef * log_prob - q_pi).mean()
                if self.bc_weight > 0 and n_demo > 0:
                    # TD3+BC: the RL term scaled by w / mean|Q| so that the weight means the same
                    # whatever the size of the returns; the BC term on the demos' rows.
                    lam = self.bc_weight / q_pi.abs().mean().detach().clamp_min(1e-6)
                    demo_obs = {k: v[:n_demo] for k, v in data.observations.items()} \
                        if isinstance(data.observations, dict) else data.observations[:n_demo]
                    mean, _, _ = self.actor.get_action_dist_params(demo_obs)
                    bc = F.mse_loss(th.tanh(mean), data.actions[:n_demo])
                    self.bc_losses.append(bc.item())
                    actor_loss = lam * actor_loss + bc
                actor_losses.append(actor_loss.item())
                self.actor.optimizer.zero_grad()
                actor_loss.backward()
                self.actor.optimizer.step()
            if step % self.target_update_interval == 0:
                polyak_update(self.critic.parameters(), self.critic_target.parameters(), self.tau)
                polyak_update(self.batch_norm_stats, self.batch_norm_stats_target, 1.0)
        self._n_updates += gradient_steps
        self.logger.record("train/n_updates", self._n_updates, exclude="tensorboard")
        self.logger.record("train/critic_loss", float(np.mean(critic_losses)))
        self.logger.record("train/ent_coef", float(np.mean(ent_coefs)))
        if actor_losses:
            self.logger.record("train/actor_loss", float(np.mean(actor_losses)))
        if ent_losses:
            self.logger.record("train/ent_coef_loss", float(np.mean(ent_losses)))

    def warm_up_critic(self, gradient_steps: int, chunk: int = 250) -> None:
        """``gradient_steps`` critic updates with the actor and the entropy weight held."""
        self.frozen_actor = True
        try:
            for s in range(0, gradient_steps, chunk):
                self.train(gradient_steps=min(chunk, gradient_steps - s), batch_size=self.batch_size)
        finally:
            self.frozen_actor = False


@dataclass(frozen=True, kw_only=True)
class FineTuneRequest(RunRequest):
    """What to fine-tune (the ``python -m training.finetune`` options as keywords). Seeds: the
    tuning seeds start at ``eval_seed`` (kept apart from the training run's seeds and from the
    seeds a final comparison uses)."""

    start: Path
    method: str
    out: Path
    minutes: float = 60.0
    steps: int = 10_000_000
    eval_freq: int = 10_000
    eval_episodes: int = 20
    eval_seed: int = 7000
    config: Path = CONFIG
    overrides: tuple[str, ...] = ()
    command: str | None = None


@dataclass
class FineTuneResult:
    """The run's outcome: the best and final policies' paths, the evaluation rows (the curve), the
    RL steps and the wall time (s)."""

    best: Path
    final: Path
    rows: list[dict[str, Any]] = field(default_factory=list)
    rl_steps: int = 0
    wall_time_s: float = 0.0


class _Schedule(BaseCallback):
    """Evaluate every ``freq`` RL steps and stop at ``deadline`` (time.monotonic seconds)."""

    def __init__(self, evaluate, freq: int, deadline: float):
        super().__init__(verbose=0)
        self.evaluate, self.freq, self.deadline = evaluate, int(freq), float(deadline)
        self._last = 0

    def _on_step(self) -> bool:
        if self.model.num_timesteps - self._last >= self.freq:
            self._last = self.model.num_timesteps
            self.evaluate()
        return time.monotonic() < self.deadline


def check_request(req: FineTuneRequest) -> tuple[dict[str, Any], dict[str, Any], Checkpoint, EnvSpec]:
    """Refuse bad input before any work: (the method's settings, the start run's run.json, its
    newest checkpoint, its env with the curriculum options: one made and closed)."""
    argtypes.check_finite(req.minutes, "--minutes")
    req.check_run_fields()
    argtypes.check_seed(req.eval_seed, "--eval-seed")
    methods = load_methods(req.config, list(req.overrides))
    if req.method not in methods:
        raise ValueError(f"--method {req.method!r}: {req.config} has {', '.join(methods)}")
    if not (req.minutes > 0 and req.steps >= 1 and req.eval_freq >= 1
            and req.eval_episodes >= 1):
        raise ValueError("--minutes must be > 0 and --steps, --n-envs, --eval-freq, --eval-episodes >= 1")
    run_json = Path(req.start) / "run.json"
    if not run_json.is_file():
        raise FileNotFoundError(f"--start {req.start}: no run.json (not a training.train run folder)")
    saved = json.loads(run_json.read_text())
    if saved.get("args", {}).get("algo") != "sac":
        raise ValueError(f"--start {req.start}: run.json args.algo is {saved.get('args', {}).get('algo')!r}; "
                         f"fine-tuning needs a SAC run")
    for key in ("env_kwargs", "config"):
        if not isinstance(saved.get(key), dict):
            raise ValueError(f"--start {req.start}: {run_json} has no {key!r} object")
    try:
        spec = EnvSpec.from_meta(saved).validate()
    except ValueError as exc:
        raise ValueError(f"--start {req.start}: {run_json}: {exc}") from None
    ckpt = latest_checkpoint(Path(req.start))
    if ckpt is None or not ckpt.replay_buffer.is_file():
        raise FileNotFoundError(f"--start {req.start}: no checkpoint with a replay buffer of demonstrations")
    demos_used = json.loads((ckpt.folder / "state.json").read_text()).get("demo_env_steps", 0) \
        if (ckpt.folder / "state.json").is_file() else 0
    if not demos_used:
        raise ValueError(f"--start {req.start}: its checkpoint {ckpt.folder.name} records no demonstrations "
                         f"(state.json demo_env_steps is {demos_used!r}); fine-tuning needs a cloned run with demos")
    out = Path(req.out)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {out} is a file, not a run folder")
    if out.exists() and any(out.iterdir()):
        raise FileExistsError(f"--out {out} exists and is not empty; choose another folder")
    try:
        check_output_dir(out, what="--out")  # last: it creates the folder
    except OutputPathError as exc:
        raise ValueError(str(exc)) from None
    return methods[req.method], saved, ckpt, spec


def run_finetune(req: FineTuneRequest) -> FineTuneResult:
    """Fine-tune as ``req`` asks (see the module docstring); writes ``OUT/evaluations.csv``,
    ``OUT/best/model.zip``, ``OUT/final/model.zip`` and ``OUT/summary.json``."""
    method, saved, ckpt, train_spec = check_request(req)
    th.set_num_threads(1)
    out = Path(req.out)
    out.mkdir(parents=True, exist_ok=True)
    t0 = time.monotonic()
    prov = provenance()

    spec = train_spec.task()
    # Online episodes from seeds far from the start run's (its demos came from seed 0 on).
    env_seed = req.seed + 50_000
    venv = make_vec_env(train_spec, n_envs=req.n_envs, seed=env_seed,
                        reward_scale=float(saved["config"].get("reward_scale", 1.0)))
    try:
        vecnorm = read_vecnormalize(ckpt.vecnormalize)
        vecnorm.set_venv(venv)
        vecnorm.training = False  # the demos' statistics, which the cloned actor was fitted with
        try:
            model = FineTuneSAC.load(ckpt.model, env=vecnorm, device="cpu")
            model.load_replay_buffer(ckpt.replay_buffer)
        except Exception as exc:  # noqa: BLE001 - SB3 raises many types on a damaged or foreign file
            raise ValueError(f"--start {req.start}: cannot load {ckpt.folder} as SAC with its replay buffer "
                             f"({type(exc).__name__}: {exc})") from None
        demo_buffer = model.replay_buffer
        model.replay_buffer = ReplayBuffer(demo_buffer.buffer_size * demo_buffer.n_envs // req.n_envs,
                                           model.observation_space, model.action_space, device="cpu",
                                           n_envs=req.n_envs)
        model.configure(demo_buffer=demo_buffer, demo_fraction=method["demo_fraction"],
                        bc_weight=method["bc_weight"], actor_lr=method["actor_lr"],
                        q_clip=None if method["q_clip"] is None else tuple(method["q_clip"]), seed=req.seed)
        model.learning_rate = method["critic_lr"]
        model.lr_schedule = lambda _: method["critic_lr"]
        model.train_freq = type(model.train_freq)(method["train_freq"], model.train_freq.unit)
        model.gradient_steps, model.batch_size = method["gradient_steps"], method["batch_size"]
        model.learning_starts = 0
        model.set_random_seed(req.seed)  # also reseeds the env ...
        venv.seed(env_seed)  # ... so back to the online episodes' own seeds
        meta = {"algo": "sac", **spec.to_meta(), "train_env_kwargs": train_spec.kwargs(),
                "seed": req.seed,
                "train_command": req.command, "finetune": {"method": req.method, "settings": method,
                                                           "start": str(req.start)}}
        evaluator = Evaluator(out, lambda: spec.make(monitor=False), req.eval_episodes,
                              req.eval_seed, meta)
        rows: list[dict[str, Any]] = []

        def evaluate(phase: str = "rl") -> None:
            row = evaluator(model, vecnorm, phase, model.num_timesteps, time.monotonic() - t0)
            row["bc_loss"] = float(np.mean(model.bc_losses[-200:])) if model.bc_losses else None
            rows.append(row)

        model.set_logger(configure(str(out / "sb3_logs"), ["csv"]))
        evaluate("start")
        model.warm_up_critic(method["critic_warmup_steps"])
        if method["critic_warmup_steps"]:
            evaluate("critic warm-up")
        deadline = t0 + 60.0 * req.minutes
        model.learn(req.steps, callback=_Schedule(evaluate, req.eval_freq, deadline), reset_num_timesteps=True,
                    progress_bar=False)
        if not rows or rows[-1]["rl_timesteps"] != model.num_timesteps:
            evaluate()
        final = out / "final" / "model.zip"
        save_policy(model, final, vecnorm, dict(meta, phase="final", rl_timesteps=model.num_timesteps))
        evaluator.close()
    finally:
        close_vec_env(venv)
    res = FineTuneResult(best=evaluator.best_path, final=final, rows=rows, rl_steps=int(model.num_timesteps),
                         wall_time_s=time.monotonic() - t0)
    doc = {k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(res).items()}
    doc.update(request={k: (str(v) if isinstance(v, Path) else v) for k, v in asdict(req).items()},
               method_settings=method, provenance=prov)
    atomic_write_json(out / "summary.json", doc)
    return res
