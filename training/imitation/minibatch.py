"""The one minibatch loop of the supervised fits (behaviour cloning, the image student's fits)."""

from __future__ import annotations

from typing import Callable, Sequence

import numpy as np
import torch as th
from tqdm.auto import tqdm

__all__ = ["minibatch_fit"]

#: A batch's loss, or (the loss to minimise, the number to report for it).
BatchLoss = th.Tensor | tuple[th.Tensor, th.Tensor]


def minibatch_fit(params: Sequence[th.nn.Parameter], pool: np.ndarray, loss_of: Callable[[np.ndarray], BatchLoss], *,
                  epochs: int, batch_size: int, lr: float, fraction: float = 1.0, seed: int = 0, desc: str,
                  progress: bool = True, log_epochs: bool = False, weights: np.ndarray | None = None,
                  sort_batches: bool = True) -> float:
    """Adam with a cosine decay to 5 % of ``lr`` over the whole fit (large steps first, then a fine
    fit) over minibatches of ``pool`` (row indices; sorted within a batch for cache-friendly
    gathers unless ``sort_batches`` is False). Each epoch draws a fresh random ``fraction`` of the
    pool, each entry with a chance proportional to ``weights`` (one > 0 per pool entry; None: all
    equal). ``loss_of(idx)`` is a batch's mean loss, or (that loss, the mean to report). Returns
    the last epoch's mean of the reported values (``nan`` without epochs)."""
    per_epoch = max(1, int(round(fraction * len(pool))))
    opt = th.optim.Adam(params, lr=lr)
    total = epochs * int(np.ceil(per_epoch / batch_size))
    sched = th.optim.lr_scheduler.CosineAnnealingLR(opt, T_max=max(total, 1), eta_min=0.05 * lr)
    rng = np.random.default_rng(seed)
    loss_epoch = float("nan")
    for epoch in tqdm(range(epochs), desc=desc, unit="epoch", disable=not progress):
        if weights is None or len(pool) == 0:
            perm = rng.permutation(pool)[:per_epoch]
        else:
            perm = rng.choice(pool, size=per_epoch, replace=False, p=weights / weights.sum())
        tot, cnt = 0.0, 0
        for s in range(0, len(perm), batch_size):
            idx = np.sort(perm[s:s + batch_size]) if sort_batches else perm[s:s + batch_size]
            out = loss_of(idx)
            loss, reported = out if isinstance(out, tuple) else (out, out)
            opt.zero_grad()
            loss.backward()
            opt.step()
            sched.step()
            tot += reported.item() * len(idx)
            cnt += len(idx)
        loss_epoch = tot / max(cnt, 1)
        if log_epochs:
            print(f"{desc} epoch {epoch + 1}/{epochs}: train MSE {loss_epoch:.4f}", flush=True)
    return loss_epoch
