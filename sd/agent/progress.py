"""Progress bars of a training run (tqdm): the training bar, and under it a bar per
evaluation whose time the training bar's rate and ETA leave out."""
from __future__ import annotations

import sys
import time

from sd.agent.config import RunConfig


def training_bar(cfg: RunConfig, initial: int):
    """The run's bar: env steps of cfg.steps, from `initial` on a resume; None without
    progress. Off a terminal (a Snakemake log) it prints at most once a minute."""
    if not cfg.progress:
        return None
    from tqdm import tqdm

    tty = sys.stderr.isatty()
    return tqdm(total=cfg.steps, initial=initial, unit="step", dynamic_ncols=True,
                mininterval=1.0 if tty else 60.0, desc=f"{cfg.method} {cfg.task} s{cfg.seed}")


class EvalProgress:
    """While an evaluation runs: a second bar (episodes done / total, returns so far) under
    the training bar; afterwards the training bar's clock skips the evaluation, so its rate
    and ETA count training steps only."""

    def __init__(self, cfg: RunConfig, step: int, train_bar):
        self.cfg, self.step, self.train_bar, self.bar = cfg, step, train_bar, None

    def __enter__(self):
        self.t0 = time.time()
        if self.cfg.progress:
            from tqdm import tqdm

            self.bar = tqdm(total=self.cfg.eval_episodes, unit="episode", leave=False,
                            position=1 if self.train_bar is not None else 0, dynamic_ncols=True,
                            mininterval=1.0 if sys.stderr.isatty() else 60.0,
                            desc=f"eval at step {self.step:,}")
        return self.update

    def update(self, returns: list[float]) -> None:
        if self.bar is not None:
            self.bar.update(len(returns) - self.bar.n)
            self.bar.set_postfix(mean=f"{sum(returns) / len(returns):.1f}",
                                 last=f"{returns[-1]:.1f}", refresh=False)

    def __exit__(self, *exc):
        if self.bar is not None:
            self.bar.close()
        if self.train_bar is not None:    # move its clock past the evaluation
            spent = time.time() - self.t0
            self.train_bar.start_t += spent
            self.train_bar.last_print_t += spent
        return False
