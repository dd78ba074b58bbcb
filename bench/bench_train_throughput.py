"""Env steps/s of the SB3 training loop (PPO, SAC) against the bare env, in one run (issue 16, item 3).

    python -m bench.bench_train_throughput --algos ppo,sac --json docs/results/train_throughput.json

For each algorithm, ``training.rl.train_run.run_training`` trains with its shipped config from
``training/configs/`` (``--set`` overrides it; demos off so RL starts at once, evaluation and
checkpoints pushed past the end) on the training's ``SubprocVecEnv`` of ``--n-envs`` workers.
Inside ``model.learn`` the wall time is split between SB3's ``collect_rollouts`` (policy
inference, vector-env steps, replay/rollout buffer, callbacks) and ``train`` (gradient updates);
the loop's steps/s is RL env steps over the two together. The reference, the bare env (one
``ViperXPour-v0`` with the configs' wrappers, random actions, resets included, in the trainer's
process), is sampled during that same run: every ``--bare-every`` RL steps the trainer pauses for
``--bare-chunk`` bare-env steps (their time is taken out of the loop's), so a change in the
machine's load hits the loop and its reference alike. The bare vector env (random actions, no
policy) is measured once before, for information. The CPU time of the trainer and its workers
(``/proc``) gives a second, load-independent ratio: env steps per CPU-second of the whole loop
against the bare env's per CPU-second, i.e. what the loop costs beyond the env. Targets (reported, not asserted): the loop's
steps/s at least 0.5 (PPO) and 0.2 (SAC) times the bare env's.

Wall time on a shared 2-core machine counts other jobs too: the JSON records the load average
before and after, the CPU model, library versions and git commit (``outputs.provenance``).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

TARGETS = {"ppo": 0.5, "sac": 0.2, "td3": 0.2}  # loop steps/s at least this fraction of the bare env's
DEFAULT_STEPS = {"ppo": 6144, "sac": 3000, "td3": 3000}


def overrides_for(algo: str, overrides: list[str]) -> list[str]:
    """The ``--set`` items that apply to ``algo``: plain ``KEY=VALUE`` ones and ``ALGO:KEY=VALUE``
    ones with its name (``sac:hyperparameters.gradient_steps=4``)."""
    out = []
    for item in overrides:
        head = item.split("=", 1)[0]
        if ":" in head:
            name, rest = item.split(":", 1)
            if name.strip().lower() == algo:
                out.append(rest)
        else:
            out.append(item)
    return out


def _env_kwargs(algo: str, overrides: list[str]) -> dict:
    from training import POUR_ENV_ID
    from training.rl.config import load_config
    from training.rl.vec import env_kwargs_for

    cfg = load_config(algo, None, overrides_for(algo, overrides))
    return env_kwargs_for(POUR_ENV_ID, "state", "servo", cfg["env_kwargs"])


class BareEnv:
    """One env with random actions in this process (resets included, as training pays them); each
    :meth:`run` adds to the totals, so samples spread over a training run give its mean rate."""

    def __init__(self, env_kwargs: dict, seed: int):
        from training import POUR_ENV_ID
        from training.rl.vec import make_env

        self.env = make_env(POUR_ENV_ID, env_kwargs, monitor=False)
        self.env.reset(seed=seed)
        self.env.action_space.seed(seed)
        self.steps, self.seconds, self.cpu_seconds = 0, 0.0, 0.0

    def run(self, steps: int) -> tuple[float, float]:
        """Step ``steps`` times; returns the (wall, this process's CPU) seconds it took."""
        actions = [self.env.action_space.sample() for _ in range(steps)]
        t0, c0 = time.perf_counter(), time.process_time()
        for a in actions:
            _, _, term, trunc, _ = self.env.step(a)
            if term or trunc:
                self.env.reset()
        dt, dc = time.perf_counter() - t0, time.process_time() - c0
        self.steps += steps
        self.seconds += dt
        self.cpu_seconds += dc
        return dt, dc

    @property
    def rate(self) -> float:
        return self.steps / self.seconds

    @property
    def cpu_rate(self) -> float:
        return self.steps / self.cpu_seconds

    def close(self) -> None:
        self.env.close()


def _worker_cpu_s(venv) -> float:
    """CPU seconds (user + system) used so far by the ``SubprocVecEnv`` workers under ``venv``
    (0 for an in-process ``DummyVecEnv``: its steps are in this process's CPU time)."""
    base = venv
    while hasattr(base, "venv"):
        base = base.venv
    total = 0.0
    for proc in getattr(base, "processes", []):
        fields = Path(f"/proc/{proc.pid}/stat").read_text().rsplit(")", 1)[1].split()
        total += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")  # utime, stime
    return total


def bare_vec_rate(env_kwargs: dict, n_envs: int, steps: int, seed: int, envs_per_worker: int = 1) -> float:
    """Env steps/s (all workers together) of the training's vector env with random actions."""
    import numpy as np

    from training import POUR_ENV_ID
    from training.rl.vec import close_vec_env, make_vec_env

    venv = make_vec_env(POUR_ENV_ID, env_kwargs, n_envs, seed, envs_per_worker=envs_per_worker)
    try:
        venv.reset()
        rng = np.random.default_rng(seed)
        calls = max(steps // n_envs, 1)
        actions = rng.uniform(-1, 1, (calls, n_envs) + venv.action_space.shape).astype(np.float32)
        t0 = time.perf_counter()
        for a in actions:
            venv.step(a)
        return calls * n_envs / (time.perf_counter() - t0)
    finally:
        close_vec_env(venv)


def _timing_callback(torch_threads: int | None, bare: BareEnv, bare_every: int, bare_chunk: int):
    """An SB3 callback that times ``collect_rollouts`` and ``train`` inside ``learn`` and, every
    ``bare_every`` RL steps, runs ``bare_chunk`` bare-env steps (their time is taken out of the
    loop's), so that the reference is sampled across the run and a change of the machine's load
    hits both alike."""
    from stable_baselines3.common.callbacks import BaseCallback

    class Timing(BaseCallback):
        def _on_training_start(self) -> None:
            m = self.model
            if torch_threads is not None:
                import torch

                torch.set_num_threads(torch_threads)  # after run_training's own set_num_threads(1)
            self.collect_s = self.update_s = self.bare_in_collect_s = 0.0
            self._orig = (m.collect_rollouts, m.train)

            def collect(*a, **k):
                t = time.perf_counter()
                try:
                    return self._orig[0](*a, **k)
                finally:
                    self.collect_s += time.perf_counter() - t

            def train(*a, **k):
                t = time.perf_counter()
                try:
                    return self._orig[1](*a, **k)
                finally:
                    self.update_s += time.perf_counter() - t

            m.collect_rollouts, m.train = collect, train  # instance attributes shadow the methods
            self.steps0, self.updates0 = m.num_timesteps, m._n_updates
            self._next_bare = m.num_timesteps + bare_every
            self.bare_cpu_s = 0.0
            self.t0, self.c0, self.w0 = time.perf_counter(), time.process_time(), _worker_cpu_s(m.get_env())

        def _on_step(self) -> bool:
            if self.model.num_timesteps >= self._next_bare:  # inside collect_rollouts
                self._next_bare += bare_every
                dt, dc = bare.run(bare_chunk)
                self.bare_in_collect_s += dt
                self.bare_cpu_s += dc
            return True

        def _on_training_end(self) -> None:
            m = self.model
            self.learn_s = time.perf_counter() - self.t0 - self.bare_in_collect_s
            self.main_cpu_s = time.process_time() - self.c0 - self.bare_cpu_s
            self.worker_cpu_s = _worker_cpu_s(m.get_env()) - self.w0
            self.collect_s -= self.bare_in_collect_s
            self.steps = m.num_timesteps - self.steps0
            self.updates = m._n_updates - self.updates0
            del m.collect_rollouts, m.train

    return Timing()


def vec_env_for(algo: str, overrides: list[str], n_envs: int | None, envs_per_worker: int | None) -> tuple[int, int]:
    """The vector env ``training.train`` builds for ``algo`` with these sizes (None: not given)."""
    from training.rl.config import load_config
    from training.rl.train_run import vec_env_sizes

    return vec_env_sizes(load_config(algo, None, overrides_for(algo, overrides)).get("vec_env", {}), n_envs,
                         envs_per_worker)


def train_rate(algo: str, steps: int, n_envs: int | None, overrides: list[str], torch_threads: int | None,
               bare_every: int, bare_chunk: int, envs_per_worker: int | None = None) -> dict:
    """Time ``steps`` RL env steps of ``run_training`` for ``algo`` (shipped config + ``overrides``),
    with the bare env sampled during the run. ``n_envs``/``envs_per_worker`` None: the config's."""
    import torch

    from training.rl.config import load_config
    from training.rl.train_run import TrainRequest, run_training

    n_envs, envs_per_worker = vec_env_for(algo, overrides, n_envs, envs_per_worker)
    overrides = overrides_for(algo, overrides)
    bench_sets = ["demos.expert_episodes=0", f"eval.freq={10 * steps}", "eval.episodes=1",
                  f"checkpoint.freq={10 * steps}"]
    bare = BareEnv(_env_kwargs(algo, overrides), seed=1)
    bare.run(bare_chunk)  # warm-up, then reset the totals
    bare.steps, bare.seconds = 0, 0.0
    timing = _timing_callback(torch_threads, bare, bare_every, bare_chunk)
    try:
        with tempfile.TemporaryDirectory(prefix="bench_train_") as tmp:
            run_training(TrainRequest(out=Path(tmp) / algo, algo=algo, steps=steps, n_envs=n_envs,
                                      envs_per_worker=envs_per_worker, seed=0,
                                      overrides=bench_sets + overrides, progress=False),
                         extra_callbacks=[timing])
    finally:
        bare.close()
        torch.set_num_threads(1)
    cfg = load_config(algo, None, bench_sets + overrides)
    hp = cfg["hyperparameters"]
    loop_s = timing.collect_s + timing.update_s
    row = {"algo": algo, "n_envs": n_envs, "envs_per_worker": envs_per_worker, "overrides": overrides, "torch_threads": torch_threads or 1,
           "hyperparameters": hp, "net_arch": cfg["policy_kwargs"].get("net_arch"),
           "rl_steps": timing.steps, "learn_s": timing.learn_s, "collect_s": timing.collect_s,
           "update_s": timing.update_s, "loop_steps_per_s": timing.steps / loop_s,
           "collect_steps_per_s": timing.steps / timing.collect_s, "update_share": timing.update_s / loop_s,
           "sb3_updates": timing.updates, "bare_env_steps": bare.steps, "bare_env_steps_per_s": bare.rate,
           "main_cpu_s": timing.main_cpu_s, "worker_cpu_s": timing.worker_cpu_s,
           "loop_steps_per_cpu_s": timing.steps / (timing.main_cpu_s + timing.worker_cpu_s),
           "bare_env_steps_per_cpu_s": bare.cpu_rate}
    if algo == "ppo":
        # SB3 counts PPO epochs as updates; the minibatch gradient steps are epochs x (rollout / batch).
        rollout = hp["n_steps"] * n_envs
        row["gradient_steps"] = timing.updates * (rollout // hp["batch_size"])
    else:
        row["gradient_steps"] = timing.updates
    row["gradient_steps_per_env_step"] = row["gradient_steps"] / max(timing.steps, 1)
    row["ms_per_gradient_step"] = 1000 * timing.update_s / max(row["gradient_steps"], 1)
    row["vs_bare_env"] = row["loop_steps_per_s"] / bare.rate
    row["collect_vs_bare_env"] = row["collect_steps_per_s"] / bare.rate
    # Load-independent view: env steps per CPU-second of all the loop's processes (trainer and
    # workers) against the bare env's per CPU-second; what the loop costs beyond the env itself.
    row["cpu_vs_bare_env"] = row["loop_steps_per_cpu_s"] / bare.cpu_rate
    row["target"] = f">= {TARGETS[algo]} x bare env"
    row["meets_target"] = row["vs_bare_env"] >= TARGETS[algo]
    return row


def run(algos: list[str], steps: dict[str, int], n_envs: int | None, overrides: list[str], bare_every: int,
        bare_chunk: int, torch_threads: int | None, envs_per_worker: int | None = None) -> dict:
    from outputs import provenance

    kwargs = _env_kwargs(algos[0], overrides_for(algos[0], overrides))
    load0 = os.getloadavg()
    n_first, per_first = vec_env_for(algos[0], overrides, n_envs, envs_per_worker)
    vec = bare_vec_rate(kwargs, n_first, 1000, 0, per_first)
    rows = [train_rate(a, steps[a], n_envs, overrides, torch_threads, bare_every, bare_chunk, envs_per_worker)
            for a in algos]
    return {"bare_vec_env_steps_per_s": vec, "n_envs": n_first, "envs_per_worker": per_first, "env_kwargs": kwargs, "rows": rows,
            "bare_every": bare_every, "bare_chunk": bare_chunk,
            "loadavg_before": list(load0), "loadavg_after": list(os.getloadavg()), "provenance": provenance()}


def markdown(res: dict) -> str:
    lines = [f"bare vector env x{res['n_envs']} ({res.get('envs_per_worker', 1)} per worker process; random actions, "
             "before the runs): "
             f"{res['bare_vec_env_steps_per_s']:.0f} steps/s; load average {res['loadavg_before'][0]:.1f} -> "
             f"{res['loadavg_after'][0]:.1f}", "",
             "| algo | RL steps | bare env steps/s (during the run) | loop steps/s | vs bare env | "
             "collection steps/s | update share | gradient steps / env step | ms / gradient step | "
             "per CPU-s vs bare env | target |",
             "|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---|"]
    for r in res["rows"]:
        lines.append(f"| {r['algo']} | {r['rl_steps']} | {r['bare_env_steps_per_s']:.0f} | "
                     f"{r['loop_steps_per_s']:.0f} | {r['vs_bare_env']:.2f} | {r['collect_steps_per_s']:.0f} | "
                     f"{100 * r['update_share']:.0f} % | {r['gradient_steps_per_env_step']:.3f} | "
                     f"{r['ms_per_gradient_step']:.1f} | {r['cpu_vs_bare_env']:.2f} | {r['target']}: "
                     f"{'met' if r['meets_target'] else 'missed'} |")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    from outputs import check_cli_outputs, write_json
    from training import ALGOS

    p = argparse.ArgumentParser(prog="python -m bench.bench_train_throughput", description=__doc__,
                                formatter_class=argparse.RawDescriptionHelpFormatter)
    p.add_argument("--algos", default="ppo,sac", help=f"comma list of {', '.join(ALGOS)} (default ppo,sac)")
    p.add_argument("--steps", type=int, default=None,
                   help="RL env steps per algorithm (default " + ", ".join(f"{a} {n}" for a, n in DEFAULT_STEPS.items()) + ")")
    p.add_argument("--n-envs", type=int, default=None,
                   help="envs (default: as training.train: the config's vec_env, else 2)")
    p.add_argument("--envs-per-worker", type=int, default=None,
                   help="envs per worker process (default: as training.train: the config's vec_env, else 1)")
    p.add_argument("--bare-every", type=int, default=256, help="RL steps between bare-env samples (default 256)")
    p.add_argument("--bare-chunk", type=int, default=128, help="bare-env steps per sample (default 128)")
    p.add_argument("--set", dest="overrides", action="append", default=[], metavar="KEY=VALUE",
                   help="override the configs (as training.train --set); ALGO:KEY=VALUE for one algorithm only, "
                        "e.g. sac:hyperparameters.gradient_steps=4")
    p.add_argument("--torch-threads", type=int, default=None, help="torch threads during learn (default 1, "
                                                                   "as training)")
    p.add_argument("--json", type=Path, default=None)
    p.add_argument("--markdown", type=Path, default=None)
    a = p.parse_args(argv)
    algos = [x.strip().lower() for x in a.algos.split(",") if x.strip()]
    bad = [x for x in algos if x not in ALGOS]
    if not algos or bad:
        p.error(f"--algos: unknown {bad or a.algos!r}; choose from {', '.join(ALGOS)}")
    for flag, v, low in (("--steps", a.steps, 1), ("--n-envs", a.n_envs, 1), ("--bare-every", a.bare_every, 1),
                         ("--envs-per-worker", a.envs_per_worker, 1),
                         ("--bare-chunk", a.bare_chunk, 1),
                         ("--torch-threads", a.torch_threads, 1)):
        if v is not None and v < low:
            p.error(f"{flag} must be >= {low}, got {v}")
    check_cli_outputs(p, [("--json", a.json, (".json",)), ("--markdown", a.markdown, (".md",))])
    try:
        for algo in algos:
            _env_kwargs(algo, a.overrides)  # a bad --set is refused before anything runs
    except (ValueError, FileNotFoundError) as exc:
        p.error(f"--set: {exc}")
    steps = {x: a.steps or DEFAULT_STEPS[x] for x in algos}
    res = run(algos, steps, a.n_envs, a.overrides, a.bare_every, a.bare_chunk, a.torch_threads, a.envs_per_worker)
    res["command"] = "python -m bench.bench_train_throughput " + " ".join(argv if argv is not None else sys.argv[1:])
    text = markdown(res)
    print(text)
    if a.json:
        write_json(a.json, res)
    if a.markdown:
        a.markdown.write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
