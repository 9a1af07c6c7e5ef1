"""Every hook spec is documented; the spec module is the reference."""

import inspect

from cell.core import hookspecs


def _specs():
    return [(n, f) for n, f in vars(hookspecs).items()
            if n.startswith("cell_") and callable(f) and hasattr(f, "cell_spec")]


def test_there_are_hook_specs():
    names = {n for n, _ in _specs()}
    assert {"cell_register_stages", "cell_add_commands", "cell_add_config_sections", "cell_before_episode",
            "cell_after_episode", "cell_before_stage", "cell_after_stage", "cell_on_stage_error",
            "cell_make_oracle", "cell_configure"} <= names


def test_every_hookspec_has_a_docstring():
    for name, fn in _specs():
        doc = inspect.getdoc(fn)
        assert doc and len(doc) > 60, f"hookspec {name} lacks a reference docstring"


def test_every_hookspec_argument_is_documented():
    for name, fn in _specs():
        doc = inspect.getdoc(fn)
        for arg in inspect.signature(fn).parameters:
            assert arg in doc, f"hookspec {name}: argument {arg!r} not mentioned in its docstring"


def test_event_hooks_return_nothing():
    for name, fn in _specs():
        if name.startswith(("cell_before", "cell_after", "cell_on")):
            assert inspect.signature(fn).return_annotation in (None, "None")


def test_event_hooks_run_wrappers_and_survive_a_raising_observer() -> None:
    from cell.core.discovery import CellPlugins
    from cell.core.hookspecs import hookimpl

    calls: list[str] = []

    class Wrapper:
        @hookimpl(wrapper=True)
        def cell_before_stage(self, step):  # type: ignore[no-untyped-def]
            calls.append(f"wrap-in {step}")
            out = yield
            calls.append(f"wrap-out {step}")
            return out

    class Raising:
        @hookimpl
        def cell_before_stage(self, step):  # type: ignore[no-untyped-def]
            raise RuntimeError("observer bug")

    class Plain:
        @hookimpl
        def cell_before_stage(self, step, plugin):  # type: ignore[no-untyped-def]
            calls.append(f"plain {step} {plugin}")

    cp = CellPlugins()
    cp.register("plain", Plain())
    cp.register("raising", Raising())
    cp.register("wrapper", Wrapper())
    cp.safe_call("cell_before_stage", step="ground", plugin="mdetr", inputs={}, context=None)
    assert calls == ["wrap-in ground", "plain ground mdetr", "wrap-out ground"]
