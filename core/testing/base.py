"""The base of every conformance suite: lifecycle, config and error-discipline checks."""

from __future__ import annotations

import dataclasses
import time
from typing import Any, Callable, ClassVar

import pytest

from cell.core.errors import CellError
from cell.core.stages import STAGE_CLASSES, Stage, StageContext
from cell.core.testing.scenes import ConformanceScenes

_SCENES: dict[tuple, ConformanceScenes] = {}


def shared_scenes(seeds: tuple[int, ...]) -> ConformanceScenes:
    """One scene provider per seed set, simulator settings (``CELL_CONFORMANCE_SCENES``:
    :func:`~cell.core.testing.scenes.scene_settings_from_env`) and process."""
    from cell.core.testing.scenes import scene_settings_from_env

    settings = scene_settings_from_env()
    key = (seeds, tuple(sorted(settings.items())))
    if key not in _SCENES:
        _SCENES[key] = ConformanceScenes(seeds, settings=settings)
    return _SCENES[key]


def oracle_for(obj: Stage, scenes: ConformanceScenes) -> Any:
    """The simulator oracle for a stage that declares itself privileged (an oracle plugin), else
    None: a stage under test never sees the truth the checks score it against."""
    return scenes.oracle if getattr(type(obj), "privileged", False) else None


def call_typed(fn: Callable[[], Any]) -> tuple[Any, BaseException | None]:
    """Run ``fn``; return (result, None), or (None, error) for a :class:`CellError`. Any other
    exception fails the check: stages must raise typed errors, never bare ones."""
    try:
        return fn(), None
    except CellError as exc:
        return None, exc
    except Exception as exc:  # noqa: BLE001
        pytest.fail(f"raised a bare {type(exc).__name__} instead of a cell.core.errors.CellError: {exc}")
        raise  # not reached: pytest.fail raises


class StageConformance:
    """Checks every stage implementation must pass. Subclasses set :attr:`stage`.

    Authors override the ``stage_factory`` fixture (a zero-argument callable returning a new,
    not yet set-up instance) and may set: ``expected_failures`` (check name → reason; run
    strict), ``scene_seeds`` (the rendered scenes accuracy checks use), ``needs_gpu``,
    ``needs_depth``, ``deterministic`` and ``max_init_seconds``.
    """

    stage: ClassVar[str] = ""
    expected_failures: ClassVar[dict[str, str]] = {}
    scene_seeds: ClassVar[tuple[int, ...]] = (101, 102, 103)
    needs_gpu: ClassVar[bool] = False
    needs_depth: ClassVar[bool] = False
    deterministic: ClassVar[bool] = True
    max_init_seconds: ClassVar[float] = 0.5

    @pytest.fixture
    def stage_factory(self) -> Callable[[], Stage]:
        raise NotImplementedError(f"{type(self).__name__} must override the `stage_factory` fixture "
                                  f"(a callable returning a new {self.stage} stage)")

    @pytest.fixture
    def scenes(self) -> ConformanceScenes:
        if self.needs_gpu:
            import torch
            if not torch.cuda.is_available():
                pytest.skip("the implementation declares needs_gpu and no GPU is available")
        return shared_scenes(tuple(self.scene_seeds))

    @pytest.fixture
    def stage_obj(self, stage_factory: Callable[[], Stage], scenes: ConformanceScenes):
        obj = stage_factory()
        obj.setup(StageContext(plugin=f"conformance-{self.stage}", seed=0, oracle=oracle_for(obj, scenes)))
        yield obj
        obj.close()

    # -- common checks -----------------------------------------------------------------------
    def test_check_contract_type(self, stage_factory: Callable[[], Stage]) -> None:
        obj = stage_factory()
        contract = STAGE_CLASSES[self.stage]
        assert isinstance(obj, contract), f"{type(obj).__name__} is not a {contract.__name__}"
        assert not getattr(type(obj), "__abstractmethods__", None)

    def test_check_config_dataclass(self, stage_factory: Callable[[], Stage]) -> None:
        obj = stage_factory()
        cfg = obj.config
        assert dataclasses.is_dataclass(cfg), "config must be a dataclass instance"
        cls: Any = type(cfg)
        again = cls(**{f.name: getattr(cfg, f.name) for f in dataclasses.fields(cfg) if f.init})
        assert again == cfg, "config does not round-trip through its fields"

    def test_check_no_heavy_work_before_setup(self, stage_factory: Callable[[], Stage]) -> None:
        t0 = time.perf_counter()
        obj = stage_factory()
        dt = time.perf_counter() - t0
        assert not obj.ready, "the stage reports ready before setup()"
        assert dt < self.max_init_seconds, f"construction took {dt:.2f} s: move heavy work into setup()"

    def test_check_setup_close_idempotent(self, stage_factory: Callable[[], Stage], scenes: ConformanceScenes) -> None:
        obj = stage_factory()
        obj.close()  # close without setup is harmless
        ctx = StageContext(plugin="conformance", oracle=oracle_for(obj, scenes))
        obj.setup(ctx)
        obj.setup(ctx)
        assert obj.ready
        obj.close()
        obj.close()
        assert not obj.ready
        again = stage_factory()
        again.setup(ctx)
        with again:  # a stage is a context manager; entering a set-up stage keeps it
            assert again.ready
        assert not again.ready
