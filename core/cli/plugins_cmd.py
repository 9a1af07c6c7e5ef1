"""``cell plugins list`` and ``cell plugins check``."""

from __future__ import annotations

import argparse
import dataclasses
import inspect
from typing import Any

from cell.core.cli.output import emit_json, emit_table, err, say
from cell.core.discovery import CellPlugins, installed_plugins
from cell.core.errors import CellError
from cell.core.hookspecs import PROJECT
from cell.core.stages import STAGE_CLASSES


def add_parser(sub: argparse._SubParsersAction) -> None:
    """Add ``plugins list`` and ``plugins check``."""
    p = sub.add_parser("plugins", help="list and check installed plugins",
                       description="List installed cell plugins, or check one against the hook specs and stage contracts.")
    psub = p.add_subparsers(dest="plugins_cmd", metavar="{list,check}", required=True)
    pl = psub.add_parser("list", help="every installed plugin, read from metadata without importing it",
                         description="List every plugin in the cell.plugins entry-point group: name, stages, "
                                     "distribution, version. Reads metadata only unless --verbose.")
    pl.add_argument("--json", action="store_true", help="print a JSON list of {name, stages, distribution, version}")
    pl.add_argument("--verbose", action="store_true", help="import each plugin and report its registered stages and hooks")
    pl.set_defaults(func=cmd_list)
    pc = psub.add_parser("check", help="import a plugin and validate it against the specs and contracts",
                         description="Import one plugin, validate its hook implementations against the cell hook "
                                     "specs and each registered stage against its contract. Exit 1 on a problem.")
    pc.add_argument("name", help="plugin name (entry-point name)")
    pc.add_argument("--json", action="store_true", help="print the findings as JSON")
    pc.add_argument("--conformance", action="store_true",
                    help="also run the conformance suite of every stage the plugin provides (prints a table)")
    pc.add_argument("--scenes", default=None, metavar="KEY=VALUE[,…]",
                    help="with --conformance: settings of the simulated cell the scenes come from, e.g. "
                         "sensor=d435i for the depth and colour a RealSense D435i delivers")
    pc.set_defaults(func=cmd_check)


def _verbose_info(name: str) -> dict[str, Any]:
    cp = CellPlugins()
    try:
        cp.load([name])
    except CellError as exc:
        return {"import_error": str(exc)}
    obj = cp.loaded[name]
    hooks = sorted(impl.name for impl in cp.pm.get_hookcallers(obj) or [])
    return {"registered_stages": cp.stages_of(name), "hooks": hooks}


def cmd_list(args: argparse.Namespace) -> int:
    """Print installed plugins."""
    infos = sorted(installed_plugins().values(), key=lambda i: i.name)
    rows = []
    for info in infos:
        d = info.to_json()
        if args.verbose:
            d.update(_verbose_info(info.name))
        rows.append(d)
    if args.json:
        emit_json(rows)
        return 0
    header = ["name", "stages", "distribution", "version"] + (["registered / error"] if args.verbose else [])
    table = []
    for d in rows:
        r = [d["name"], ",".join(d["stages"]) or "-", d["distribution"], d["version"]]
        if args.verbose:
            r.append(d.get("import_error") or ",".join(d.get("registered_stages", [])) or "-")
        table.append(r)
    emit_table(table, header)
    return 0


def check_plugin(name: str) -> tuple[list[str], list[str]]:
    """Check plugin ``name``. Returns (problems, notes); empty problems means it passed."""
    problems: list[str] = []
    notes: list[str] = []
    cp = CellPlugins()
    try:
        cp.load([name])
    except CellError as exc:
        return [str(exc)], notes
    obj = cp.loaded[name]
    callers = cp.pm.get_hookcallers(obj) or []
    notes.append(f"hooks: {', '.join(sorted(c.name for c in callers)) or 'none'}")
    for attr in dir(obj):
        if attr.startswith(f"{PROJECT}_") and callable(getattr(obj, attr, None)):
            if not hasattr(cp.pm.hook, attr) or attr not in {c.name for c in callers}:
                problems.append(f"{attr} looks like a hook but is not a registered hook implementation "
                                f"(missing @hookimpl or unknown hook name)")
    entries = cp.registry.by_plugin(name)
    if not entries and len(callers) <= 0:
        problems.append("plugin registers no stage and implements no hook")
    declared = installed_plugins().get(name)
    for e in entries:
        contract = STAGE_CLASSES[e.stage]
        try:
            defaults = e.config_cls()
        except TypeError as exc:
            problems.append(f"{e.stage}/{e.name}: config class {e.config_cls.__name__} has fields without defaults: {exc}")
            continue
        try:
            inst = e.create(defaults)
        except CellError as exc:
            problems.append(f"{e.stage}/{e.name}: {exc}")
            continue
        cls = type(inst)
        abstract = sorted(getattr(cls, "__abstractmethods__", ()))
        if abstract:
            problems.append(f"{e.stage}/{e.name}: {cls.__name__} leaves abstract methods {', '.join(abstract)}")
        if getattr(cls, "config_cls", None) is not e.config_cls and dataclasses.is_dataclass(getattr(cls, "config_cls", None)):
            notes.append(f"{e.stage}/{e.name}: registered config {e.config_cls.__name__} differs from "
                         f"{cls.__name__}.config_cls")
        work = {"grounding": "ground", "pose": "estimate", "grasp": "plan_grasp", "motion": "plan_motion",
                "driver": "execute"}[e.stage]
        want = inspect.signature(getattr(contract, work))
        have = inspect.signature(getattr(cls, work))
        if len(have.parameters) != len(want.parameters):
            problems.append(f"{e.stage}/{e.name}: {cls.__name__}.{work}{have} does not match the contract {work}{want}")
        notes.append(f"{e.stage}/{e.name}: {cls.__module__}.{cls.__qualname__} satisfies {contract.__name__}")
        if declared is not None and declared.stages and e.stage not in declared.stages:
            problems.append(f"{e.stage}/{e.name}: registered but not declared in the cell.stages entry points")
    if declared is not None:
        for s in declared.stages:
            if s not in {e.stage for e in entries}:
                problems.append(f"stage {s!r} declared in metadata but not registered by cell_register_stages")
    return problems, notes


def cmd_check(args: argparse.Namespace) -> int:
    """Check one plugin; exit 1 with readable reasons on failure."""
    problems, notes = check_plugin(args.name)
    if args.conformance and not problems:
        return _conformance(args)
    if args.json:
        emit_json({"plugin": args.name, "ok": not problems, "problems": problems, "notes": notes})
    else:
        for n in notes:
            say(f"  ok    {n}")
        for pr in problems:
            say(f"  FAIL  {pr}")
        say(f"plugin {args.name!r}: {'OK' if not problems else f'{len(problems)} problem(s)'}")
    if problems and not args.json:
        err(f"plugin {args.name!r} failed its check")
    return 0 if not problems else 1




def _conformance(args: argparse.Namespace) -> int:
    from cell.core.testing.runner import run_conformance

    results, code, output = run_conformance(args.name, scenes=args.scenes)
    bad = [r for r in results if r["status"] in ("fail", "xpass-strict")]
    declared = [r for r in results if r["status"] == "xfail"]
    privileged = _privileged_stages(args.name)
    conforms = bool(results) and not bad and not declared and not privileged and code in (0,)
    if args.json:
        emit_json({"plugin": args.name, "ok": not bad and not declared and code in (0,), "conforms": conforms,
                   "declared_failures": [r["check"] for r in declared], "privileged_stages": privileged,
                   "checks": results})
    else:
        rows = []
        for r in results:
            props = ", ".join(f"{k}={v:.3g}" if isinstance(v, float) else f"{k}={v}" for k, v in r["properties"].items())
            rows.append([r["stage"], r["check"], r["status"].upper(), (r["message"] or props)[:130]])
        emit_table(rows, ["stage", "check", "status", "detail"])
        n = {s: sum(r["status"] == s for r in results) for s in ("pass", "fail", "xfail", "xpass-strict", "skip")}
        say(f"plugin {args.name!r}: {n['pass']} passed, {n['fail'] + n['xpass-strict']} failed, "
            f"{n['xfail']} expected failures, {n['skip']} skipped")
        if privileged:
            say(f"  privileged stage(s) {', '.join(privileged)}: they read the simulator's truth, so the checks on "
                f"the words and the boxes were skipped; this is no conformance result for a real cell")
        elif declared:
            say(f"  does not conform: the plugin declares {len(declared)} check(s) as expected failures "
                f"({', '.join(r['check'] for r in declared)})")
        elif conforms:
            say("  conforms: every contract and metamorphic check passed")
    if not results:
        err(f"conformance run produced no results:\n{output[-2000:]}")
        return 1
    return 1 if bad or declared or code not in (0,) else 0


def _privileged_stages(plugin: str) -> list[str]:
    """The stages of ``plugin`` that declare themselves privileged (simulator oracles)."""
    from cell.core.discovery import CellPlugins
    cp = CellPlugins()
    cp.load([plugin])
    return sorted({e.stage for e in cp.registry if e.plugin == plugin and getattr(e.factory, "privileged", False)})
