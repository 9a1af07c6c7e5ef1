"""Operator instructions written blind to the code (``benchmarks/blind_set/``), through the
grounding stage as a user meets it: each scene is rebuilt from its seed, captured from the
first survey view, and grounded with the written instruction (the survey search is not run:
this scores one look). A scene counts as understood when both boxes hit the true blocks
(IoU ≥ 0.5) and the action is the one asked for; a refusal is a miss.

Prints the rates, the refusals by error type (``refused_by``) and, of the grounded instructions,
how many got each part wrong (``wrong``).

With ``--refusals`` it also grounds the inputs that must be refused (nonsense, questions,
unsupported and impossible requests) and reports how many are refused. With a pose plugin in
``--plugins`` (``mdetr,lanpose,pybullet``) a grounded refusal-set input goes on to pose
estimation, where an assembly the blocks do not allow is refused: a refusal at grounding or at
pose counts, as it would in an episode (the motion stage is never reached); a grounded blind-set
instruction is also estimated, and a refusal there counts as a false refusal.

    python benchmarks/bench_blind_set.py [--plugins mdetr,pybullet] [--limit N] [--refusals]
        [--instructions benchmarks/blind_set/dev.jsonl] [--out FILE]
"""

from __future__ import annotations

import argparse
import json
from collections import Counter
from pathlib import Path

HERE = Path(__file__).parent / "blind_set"


def _load(path: Path) -> list[dict]:
    return [json.loads(line) for line in path.read_text().splitlines() if line.strip()]


def main() -> int:
    ap = argparse.ArgumentParser(description=" ".join(__doc__.split("\n\n")[0].split()))
    ap.add_argument("--plugins", default="mdetr,pybullet")
    ap.add_argument("--set", action="append", default=[], dest="sets")
    ap.add_argument("--limit", type=int, default=0)
    ap.add_argument("--instructions", type=Path, default=HERE / "instructions.jsonl",
                    help="the set to score: the frozen test set (default) or the development set, dev.jsonl")
    ap.add_argument("--refusals", action="store_true")
    ap.add_argument("--out", default="")
    args = ap.parse_args()
    from tqdm import tqdm

    from cell.core.data.grounding import box_iou
    from cell.core.errors import CellError
    from cell.core.logs import configure_logging
    from cell.core.session import open_session

    configure_logging(level="error")
    items = _load(args.instructions)
    if args.limit:
        items = items[:args.limit]
    with_pose = "lanpose" in args.plugins.split(",")
    session = open_session(plugins=args.plugins, sets=args.sets,
                           needed=("grounding", "pose", "driver") if with_pose else ("grounding", "driver"))
    pipe = session.pipeline()
    driver, grounder = pipe.stages["driver"], pipe.stages["grounding"]
    pose = pipe.stages.get("pose") if with_pose else None
    driver.setup()
    oracle = session.plugins.hook.cell_make_oracle(driver=driver)
    grounder.setup()
    if pose is not None:
        pose.setup()

    def understood(obs, text: str):  # type: ignore[no-untyped-def]
        """The grounding, after the pose stage accepted it where one is loaded; raises CellError."""
        g = grounder.ground(obs, text)
        if pose is not None:
            pose.estimate(obs, g, text)
        return g

    counts: Counter = Counter()
    per_part: dict[str, Counter] = {}
    rows = []

    def look(seed: int, target_type: str):  # type: ignore[no-untyped-def]
        oracle.target_type = target_type
        oracle.reset(seed)
        return driver.capture()

    for it in tqdm(items, desc="blind set", unit="instr"):
        obs = look(it["scene"], it["target_type"])
        row = {"scene": it["scene"], "part": it.get("part"), "instruction": it["instruction"]}
        try:
            truth = oracle.true_grounding((obs.width, obs.height))
        except CellError:  # a referent outside the first view: a survey move would be needed
            counts["not_in_first_view"] += 1
            row["not_in_first_view"] = True
            rows.append(row)
            continue
        try:
            g = understood(obs, it["instruction"])
        except CellError as exc:
            row.update(refused=True, error=f"{type(exc).__name__}: {exc}")
            counts[f"refused by {type(exc).__name__}"] += 1
            g = None
        if g is not None:
            row.update(refused=False, target=bool(box_iou(g.target.box_xyxy, truth.target.box_xyxy) >= 0.5),
                       base=bool(box_iou(g.base.box_xyxy, truth.base.box_xyxy) >= 0.5), action=g.action == it["action"],
                       action_read=g.action)
            row["all"] = bool(row["target"] and row["base"] and row["action"])
        for k in ("target", "base", "action", "all", "refused"):
            counts[k] += int(bool(row.get(k)))
        pc = per_part.setdefault(str(it.get("part")), Counter())
        pc["n"] += 1
        pc["all"] += int(bool(row.get("all")))
        rows.append(row)
    n = len(items)
    out = {"plugins": args.plugins, "sets": args.sets, "instructions": n,
           "target_right": counts["target"] / n, "base_right": counts["base"] / n,
           "action_right": counts["action"] / n, "all_right": counts["all"] / n,
           "refused": counts["refused"] / n, "not_in_first_view": counts["not_in_first_view"],
           "all_right_per_writer": {k: round(v["all"] / v["n"], 3) for k, v in sorted(per_part.items())},
           "refused_by": {k[len("refused by "):]: v for k, v in sorted(counts.items()) if k.startswith("refused by ")},
           "wrong": {k: sum(1 for r in rows if r.get("refused") is False and not r.get(k)) for k in ("target", "base", "action")}}
    if args.refusals:
        ref = _load(HERE / "refusals.jsonl")
        kinds: dict[str, Counter] = {}
        from cell.core.blocks.vocabulary import BLOCK_TYPES
        for it in tqdm(ref, desc="refusal set", unit="input"):
            obs = look(it["scene"], BLOCK_TYPES[(it["scene"] - 1000) % len(BLOCK_TYPES)])
            c = kinds.setdefault(it["kind"], Counter())
            c["n"] += 1
            try:  # grounded, with or without an action, the episode goes on (pose fills the action in)
                understood(obs, it["text"])
            except CellError as exc:
                c["refused"] += 1
                c[f"at {type(exc).__name__}"] += 1
        out["refusals"] = {k: {"inputs": v["n"], "refused": v["refused"] / v["n"],
                               "by": {e[3:]: c for e, c in sorted(v.items()) if e.startswith("at ")}}
                           for k, v in sorted(kinds.items())}
        tot = sum(v["n"] for v in kinds.values())
        out["refused_overall"] = sum(v["refused"] for v in kinds.values()) / max(tot, 1)
    grounder.close()
    if pose is not None:
        pose.close()
    driver.close()
    text = json.dumps(out, indent=1)
    print(text)
    if args.out:
        Path(args.out).write_text(text + "\n")
        Path(args.out).with_suffix(".rows.jsonl").write_text("\n".join(json.dumps(r) for r in rows) + "\n")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
