"""What every run request shares (train, sweep, distill, finetune): the seed and the env count."""

from __future__ import annotations

from dataclasses import dataclass

from outputs import argtypes

__all__ = ["RunRequest"]


@dataclass(frozen=True, kw_only=True)
class RunRequest:
    """The fields and checks common to the ``*Request`` dataclasses of the command lines.

    ``seed``: the run's seed (its env seeds follow from it); ``n_envs``: envs in the vector env.
    None (``training.train``) means "the default, or the resumed run's value".
    """

    seed: int | None = 0
    n_envs: int | None = 2

    def check_run_fields(self) -> None:
        """Refuse a bad seed or env count, naming the option and the value (``ValueError``)."""
        if self.seed is not None:
            argtypes.check_seed(self.seed, "--seed")
        if self.n_envs is not None and (isinstance(self.n_envs, bool) or not isinstance(self.n_envs, int)
                                        or self.n_envs < 1):
            raise ValueError(f"--n-envs must be an integer >= 1, got {self.n_envs!r}")
