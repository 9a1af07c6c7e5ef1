"""The optimisation loop every trainer of the project runs (mdetr, each LanPose stage).

A trainer supplies what is its own — how a batch is drawn and what the loss is (``step_fn``),
what a validation and a checkpoint write (``on_every``), what a log row holds (``on_log``) — and
the loop does the rest the same way for all of them: the learning-rate schedule
(:class:`Schedule`), the budget in steps and/or minutes of training time (:class:`Budget`), the
backward pass with gradient clipping and mixed precision (:class:`~cell.core.distributed.ddp.Amp`),
a progress bar, and under torchrun one decision for every process (rank 0's clock).
"""

from __future__ import annotations

import math
import sys
import time
from dataclasses import dataclass
from typing import Any, Callable, Sequence

from cell.core.distributed import ddp


@dataclass(frozen=True)
class Budget:
    """How long to train: ``steps`` (> 0: at most that many optimiser steps) and/or ``minutes``
    (> 0: at most that much training time, validations and checkpoints excluded). With both,
    whichever comes first; with neither, :class:`ValueError`."""

    steps: int = 0
    minutes: float = 0.0

    def __post_init__(self) -> None:
        if self.steps <= 0 and self.minutes <= 0:
            raise ValueError("a training budget needs steps > 0 or minutes > 0")

    def progress(self, step: int, elapsed_s: float) -> float:
        """The fraction of the budget used (≥ 1: done), from the step count and the training time (s)."""
        p = 0.0
        if self.steps > 0:
            p = max(p, step / self.steps)
        if self.minutes > 0:
            p = max(p, elapsed_s / (60.0 * self.minutes))
        return p


@dataclass(frozen=True)
class Schedule:
    """Learning rate: linear warm-up over the first ``warmup`` steps, flat at ``lr`` until
    ``anneal_from`` of the budget, then a cosine to ``floor`` · ``lr`` at its end."""

    lr: float
    warmup: int = 0
    anneal_from: float = 0.0
    floor: float = 0.0

    def at(self, step: int, progress: float) -> float:
        """The learning rate of optimiser step ``step`` (counting from 0) at budget ``progress``."""
        warm = min(1.0, (step + 1) / self.warmup) if self.warmup > 0 else 1.0
        p = min(max(progress, 0.0), 1.0)
        if p <= self.anneal_from:
            cos = 1.0
        else:
            cos = 0.5 * (1.0 + math.cos(math.pi * (p - self.anneal_from) / max(1e-9, 1.0 - self.anneal_from)))
        return self.lr * warm * max(self.floor, cos)


@dataclass(frozen=True)
class LoopState:
    """Where a loop stands: optimiser ``step`` (count), training time ``elapsed_s`` (s), the
    learning rate ``lr`` of the last step and whether the budget is used up (``done``)."""

    step: int
    elapsed_s: float
    lr: float
    done: bool


StepFn = Callable[[int], "tuple[Any, dict[str, float]]"]
"""``step_fn(step) -> (loss, logs)``: draw the batch of optimiser step ``step``, run the forward
pass and return the scalar loss tensor and the float values to log."""


class TrainLoop:
    """Runs ``step_fn`` until ``budget`` is used up (see the module docstring).

    ``opt``: the optimiser (every parameter group gets the schedule's rate); ``params``: the
    parameters whose gradient norm is clipped at ``clip`` (0: no clipping). ``every``: call
    ``on_every(state)`` after every ``every`` steps and after the last; ``log_every``: call
    ``on_log(state)`` after every ``log_every`` steps (0: never). Both callbacks run on every
    process; they decide themselves what rank 0 alone does. Their time does not count as
    training time.
    """

    def __init__(self, *, opt: Any, params: Sequence[Any], budget: Budget, schedule: Schedule,
                 amp: ddp.Amp | None = None, clip: float = 0.0, every: int = 500, log_every: int = 0,
                 dist: ddp.ProcessInfo = ddp.SINGLE, desc: str = "train", progress_bar: bool = True) -> None:
        if every < 1:
            raise ValueError(f"every must be ≥ 1, got {every}")
        self.opt, self.params = opt, list(params)
        self.budget, self.schedule = budget, schedule
        self.amp = amp if amp is not None else ddp.Amp("cpu")
        self.clip, self.every, self.log_every = float(clip), int(every), int(log_every)
        self.dist, self.desc, self.progress_bar = dist, desc, progress_bar

    def run(self, step_fn: StepFn, *, on_every: Callable[[LoopState], None] | None = None,
            on_log: Callable[[LoopState], None] | None = None, start_step: int = 0,
            start_elapsed: float = 0.0) -> LoopState:
        """Train from ``start_step`` / ``start_elapsed`` (a resumed run) to the end of the
        budget; returns the final state."""
        step, elapsed = int(start_step), float(start_elapsed)
        bar = None
        if self.progress_bar and self.dist.is_main:
            from tqdm import tqdm
            total = self.budget.steps if self.budget.steps > 0 else None
            bar = tqdm(total=total, initial=step, desc=self.desc, unit="step", mininterval=10, file=sys.stderr)
        lr = self.schedule.at(step, self.budget.progress(step, elapsed))
        done = self.budget.progress(step, elapsed) >= 1.0  # a resumed run may have nothing left
        t_last = time.time()
        try:
            while not done:
                lr = self.schedule.at(step, self.budget.progress(step, elapsed))
                for g in self.opt.param_groups:
                    g["lr"] = lr
                loss, logs = step_fn(step)
                self.opt.zero_grad(set_to_none=True)
                self.amp.step(loss, self.opt, self.params, self.clip)
                step += 1
                now = time.time()
                elapsed += now - t_last
                t_last = now
                if self.dist.distributed:  # the budget runs on rank 0's clock, so every rank stops together
                    elapsed = ddp.broadcast_floats([elapsed], self.dist)[0]
                done = self.budget.progress(step, elapsed) >= 1.0
                if bar is not None:
                    bar.update(1)
                    if step % 20 == 0:
                        bar.set_postfix({k: f"{float(v):.3f}" for k, v in logs.items()})
                state = LoopState(step, elapsed, lr, done)
                called = False
                if on_log is not None and self.log_every > 0 and step % self.log_every == 0:
                    on_log(state)
                    called = True
                if on_every is not None and (step % self.every == 0 or done):
                    on_every(state)
                    called = True
                if called:
                    t_last = time.time()
        finally:
            if bar is not None:
                bar.close()
        return LoopState(step, elapsed, lr, True)
