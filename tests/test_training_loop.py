"""The shared optimisation loop: budget, schedule, callbacks, resumption."""

from __future__ import annotations

import math
import time

import pytest
import torch

from cell.core.training import Budget, LoopState, Schedule, TrainLoop


def test_budget_progress_and_validation() -> None:
    assert Budget(steps=100).progress(50, 1e9) == 0.5
    assert Budget(minutes=2.0).progress(10**9, 60.0) == 0.5
    assert Budget(steps=100, minutes=1.0).progress(10, 45.0) == 0.75  # whichever comes first
    with pytest.raises(ValueError):
        Budget()


def test_schedule_warmup_flat_cosine_floor() -> None:
    s = Schedule(1.0, warmup=10, anneal_from=0.5, floor=0.1)
    assert s.at(0, 0.0) == pytest.approx(0.1)
    assert s.at(9, 0.1) == pytest.approx(1.0)
    assert s.at(50, 0.5) == pytest.approx(1.0)
    assert s.at(75, 0.75) == pytest.approx(0.5)
    assert s.at(99, 1.0) == pytest.approx(0.1)  # the floor
    plain = Schedule(2.0)
    assert plain.at(0, 0.5) == pytest.approx(1.0) and plain.at(0, 0.0) == pytest.approx(2.0)
    assert plain.at(0, 0.25) == pytest.approx(1.0 + math.cos(math.pi * 0.25))


def _regression(seed: int = 0):  # type: ignore[no-untyped-def]
    g = torch.Generator().manual_seed(seed)
    x = torch.randn(256, 3, generator=g)
    y = x @ torch.tensor([1.0, -2.0, 0.5]) + 0.3
    model = torch.nn.Linear(3, 1)
    opt = torch.optim.SGD(model.parameters(), lr=0.1)

    def step_fn(k: int):  # type: ignore[no-untyped-def]
        i = torch.arange(k * 32, k * 32 + 32) % 256
        loss = ((model(x[i]).squeeze(1) - y[i]) ** 2).mean()
        return loss, {"loss": float(loss.detach())}

    return model, opt, step_fn


def test_loop_trains_calls_back_and_stops_at_the_step_budget() -> None:
    model, opt, step_fn = _regression()
    seen: list[LoopState] = []
    logs: list[int] = []
    loop = TrainLoop(opt=opt, params=list(model.parameters()), budget=Budget(steps=200),
                     schedule=Schedule(0.1, warmup=5), every=50, log_every=20, progress_bar=False)
    end = loop.run(step_fn, on_every=seen.append, on_log=lambda st: logs.append(st.step))
    assert end.step == 200 and end.done
    assert [st.step for st in seen] == [50, 100, 150, 200] and seen[-1].done and not seen[0].done
    assert logs == list(range(20, 201, 20))
    assert opt.param_groups[0]["lr"] == pytest.approx(Schedule(0.1, warmup=5).at(199, 199 / 200))
    w = model.weight.detach().squeeze()
    assert torch.allclose(w, torch.tensor([1.0, -2.0, 0.5]), atol=0.05)


def test_loop_resumes_and_stops_at_the_time_budget() -> None:
    model, opt, step_fn = _regression()
    loop = TrainLoop(opt=opt, params=list(model.parameters()), budget=Budget(steps=30), schedule=Schedule(0.1),
                     every=10, progress_bar=False)
    seen: list[int] = []
    end = loop.run(step_fn, on_every=lambda st: seen.append(st.step), start_step=20, start_elapsed=5.0)
    assert end.step == 30 and seen == [30] and end.elapsed_s >= 5.0

    def slow(k: int):  # type: ignore[no-untyped-def]
        time.sleep(0.01)
        return step_fn(k)

    t0 = time.time()
    end = TrainLoop(opt=opt, params=list(model.parameters()), budget=Budget(minutes=0.25 / 60),
                    schedule=Schedule(0.1), every=1000, progress_bar=False).run(slow)
    # stops at the first step past 0.25 s of training time; at most 25 steps of 10 ms fit in it
    assert 0.25 <= end.elapsed_s < 2.0 and time.time() - t0 < 10.0 and 1 <= end.step <= 26


def test_callback_time_is_not_training_time() -> None:
    model, opt, step_fn = _regression()
    end = TrainLoop(opt=opt, params=list(model.parameters()), budget=Budget(steps=4), schedule=Schedule(0.1),
                    every=1, progress_bar=False).run(step_fn, on_every=lambda st: time.sleep(0.2))
    assert end.elapsed_s < 0.2
