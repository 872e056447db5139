"""Summaries of closed-loop trials: summary.json, Table I in Markdown beside the paper's figures, a bar plot.

Works from the `trials.jsonl` records alone, so runs of different modes and scenes (one per `trials` command) can
be merged into one table, a run per mode, robot and scene (records written before there were scenes are the
table's). The paper's figures stand beside the table scene's only. Rates are percentages of all trials at that
height, as the paper counts them, with Wilson 95 % intervals. Failures are counted by cause (`failure_cause`).
"""
from __future__ import annotations

import json
import math
from collections import Counter, defaultdict
from collections.abc import Iterable
from pathlib import Path
from typing import Any

import numpy as np

# Table I of the paper: (success %, robust grasp %) per observation height, depth-only and depth + RGB.
PAPER_TABLE_I: dict[str, dict[float, tuple[float, float]]] = {
    "depth": {0.35: (83.34, 78.31), 0.45: (86.59, 78.05), 0.55: (86.67, 82.22)},
    "rgbd": {0.35: (96.39, 90.36), 0.45: (94.05, 82.14), 0.55: (93.33, 75.56)},
}
MODE_TITLES = {"depth": "Depth", "grey_depth": "Grey+Depth", "rgbd": "Depth+RGB", "oracle": "Oracle"}


def _rate(flags: list[bool]) -> float:
    return 100.0 * float(np.mean(flags)) if flags else math.nan


PUSH_M = 0.01  # an object pushed this far by the descending gripper was hit before the jaws closed
SQUEEZE_M = 0.005  # an object that moved this far while the jaws closed on nothing was squeezed out
FAILURE_CAUSES = ("refused", "missed_centre", "moved", "collision", "squeezed_out", "closed_empty", "slipped",
                  "unknown")


def failure_cause(record: dict[str, Any]) -> str | None:
    """Why a trial failed, from its record; None for a success.

    refused: no grasp was executed (every one returned was invalid or unreachable; `rejected` says why);
    missed_centre: the grasp centre was not on the object in the frame the planner saw; moved: the object had moved
    more than PUSH_M before the hand began its descent onto it (a scene not at rest, or the approach struck
    something: not the grasp's fault); collision: a finger came down on the object or, in clutter, on a neighbour
    (`finger_on_top`: once the hand has descended, a finger rests on a top, not a side), or the descending gripper
    pushed the object more than PUSH_M before it closed (opening too narrow, the closing axis wrong for the shape, a
    part of the object where a finger goes down); squeezed_out: the jaws closed on nothing and the object moved more
    than SQUEEZE_M while they closed (pressed out sideways: surfaces not parallel to the pads); closed_empty: the
    jaws closed on nothing and the object did not move (the pads passed above, below or beside the part they aimed
    at); slipped: the jaws held the object when they closed and lost it while lifting. Records written before these
    fields existed read `unknown`.
    """
    if record["success"]:
        return None
    if not record["executed"]:
        return "refused"
    if any(key not in record for key in ("centre_on_object", "pushed_before_close_m", "touching_after_close")):
        return "unknown"
    if not record["centre_on_object"]:
        return "missed_centre"
    if record.get("moved_before_descent_m", 0.0) > PUSH_M:  # absent from records written before the field
        return "moved"
    if record["pushed_before_close_m"] > PUSH_M or record.get("finger_on_top", False):  # absent: older records
        return "collision"
    if record["touching_after_close"]:
        return "slipped"
    return "squeezed_out" if record["moved_while_closing_m"] > SQUEEZE_M else "closed_empty"


def wilson_interval(successes: int, trials: int, z: float = 1.96) -> tuple[float, float] | None:
    """95 % interval of a success rate, in percent (Wilson: honest at rates near 0 or 100 % and few trials)."""
    if trials == 0:
        return None
    p = successes / trials
    centre = (p + z * z / (2 * trials)) / (1 + z * z / trials)
    half = z * math.sqrt(p * (1 - p) / trials + z * z / (4 * trials * trials)) / (1 + z * z / trials)
    return 100.0 * max(0.0, centre - half), 100.0 * min(1.0, centre + half)


def _stats_ms(values: Iterable[float | None]) -> dict[str, float | None]:
    v = np.array([x for x in values if x is not None and math.isfinite(x)], float)
    if not len(v):
        return {"median": None, "mean": None, "p95": None}
    return {"median": float(np.median(v)), "mean": float(v.mean()), "p95": float(np.percentile(v, 95))}


def _group(records: list[dict[str, Any]]) -> dict[str, Any]:
    causes = Counter(failure_cause(r) for r in records)
    return {
        "trials": len(records),
        "success_rate": _rate([r["success"] for r in records]),
        "success_ci95": wilson_interval(sum(r["success"] for r in records), len(records)),
        "failures": {cause: causes[cause] for cause in FAILURE_CAUSES},
        "strict_success_rate": _rate([r["strict_success"] for r in records]),
        "robust_rate": _rate([r["robust"] for r in records]),
        "executed_rate": _rate([r["executed"] for r in records]),
        "mean_predictions": float(np.mean([r["predictions"] for r in records])),
        "planning_ms": _stats_ms(r["planning_ms"] for r in records),
        "round_trip_ms": _stats_ms(r["round_trip_ms"] for r in records),
        "seconds_per_trial": float(np.mean([r["seconds"] for r in records])),
    }


def scene_of(record: dict[str, Any]) -> str:
    """A record's trial scene; records written before there were scenes are the table's."""
    return record.get("scene", "table")


def summarise(records: list[dict[str, Any]], config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Per mode, robot and scene: overall figures and figures per height, with the paper's beside the table's."""
    by_run: dict[tuple[str, str, str], list[dict[str, Any]]] = defaultdict(list)
    for r in records:
        by_run[(r["mode"], r["robot"], scene_of(r))].append(r)
    runs = []
    for (mode, robot, scene), rs in sorted(by_run.items()):
        heights: dict[float, list[dict[str, Any]]] = defaultdict(list)
        for r in rs:
            heights[round(r["height_m"], 3)].append(r)
        per_height = []
        for h, hs in sorted(heights.items()):
            paper = PAPER_TABLE_I.get(mode, {}).get(h) if scene == "table" else None
            per_height.append({"height_m": h, **_group(hs),
                               "paper_success_rate": paper[0] if paper else None,
                               "paper_robust_rate": paper[1] if paper else None})
        runs.append({"mode": mode, "robot": robot, "scene": scene, "model": rs[0]["model"], "overall": _group(rs),
                     "per_height": per_height})
    return {"trials": len(records), "runs": runs, "config": config or {},
            "rules": {"success": "gripper not completely closed at home (paper)",
                      "strict_success": "object lifted >= 10 cm and touching both fingers",
                      "robust": "success with quality > 0.5 (paper)"}}


def run_label(run: dict[str, Any]) -> str:
    """`mode / robot`, and `/ scene` for a scene other than the table."""
    return f"{run['mode']} / {run['robot']}" + ("" if run.get("scene", "table") == "table" else f" / {run['scene']}")


def _cell(ours: float | None, paper: float | None) -> str:
    mine = "–" if ours is None or not math.isfinite(ours) else f"{ours:.1f}"
    return mine if paper is None else f"{mine} ({paper:.2f})"


def table_markdown(summary: dict[str, Any]) -> str:
    """Table I laid out as in the paper: one row per height, success and robust rate per mode, paper in brackets."""
    runs = summary["runs"]
    heights = sorted({h["height_m"] for run in runs for h in run["per_height"]})
    head = ["Observation height (cm)"]
    for run in runs:
        where = "" if run.get("scene", "table") == "table" else f", {run['scene']}"
        name = f"{MODE_TITLES.get(run['mode'], run['mode'])} [{run['robot']}{where}]"
        head += [f"{name} success %", f"{name} robust %", f"{name} strict %"]
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for h in heights:
        row = [f"{h * 100:.0f}"]
        for run in runs:
            cell = next((x for x in run["per_height"] if x["height_m"] == h), None)
            if cell is None:
                row += ["–", "–", "–"]
                continue
            row += [_cell(cell["success_rate"], cell["paper_success_rate"]),
                    _cell(cell["robust_rate"], cell["paper_robust_rate"]), _cell(cell["strict_success_rate"], None)]
        lines.append("| " + " | ".join(row) + " |")
    timing = ["", "| Run | Trials | Planning time, server median (ms) | Round trip median (ms) | s / trial |",
              "|---|---|---|---|---|"]
    for run in runs:
        o = run["overall"]
        fmt = [("–" if v is None else f"{v:.1f}") for v in (o["planning_ms"]["median"], o["round_trip_ms"]["median"])]
        timing.append(f"| {run_label(run)} ({run['model']['name']}) | {o['trials']} | {fmt[0]} | "
                      f"{fmt[1]} | {o['seconds_per_trial']:.2f} |")
    causes = ["", "| Run | " + " | ".join(f"{c} failures" for c in FAILURE_CAUSES) + " | success, 95 % interval |",
              "|---|" + "---|" * (len(FAILURE_CAUSES) + 1)]
    for run in runs:
        o = run["overall"]
        ci = o["success_ci95"]
        interval = "–" if ci is None else f"{o['success_rate']:.1f} % [{ci[0]:.1f}, {ci[1]:.1f}]"
        causes.append(f"| {run_label(run)} | " + " | ".join(str(o["failures"][c]) for c in FAILURE_CAUSES)
                      + f" | {interval} |")
    note = ("\nOurs in simulation; the paper's physical-robot figures (Table I) in brackets. Success: the paper's "
            "rule (gripper not completely closed); strict: object lifted >= 10 cm between the fingers.\n")
    return "\n".join(lines + timing + causes) + "\n" + note


def plot_bars(summary: dict[str, Any], path: Path) -> None:
    """Grouped bars per height: our success and robust rates beside the paper's, one panel per run."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    runs = summary["runs"]
    fig, axes = plt.subplots(1, max(1, len(runs)), figsize=(5 * max(1, len(runs)), 3.6), squeeze=False)
    for ax, run in zip(axes[0], runs, strict=False):
        cells = run["per_height"]
        x = np.arange(len(cells))
        series = [("success (sim)", "success_rate", "tab:blue"), ("success (paper)", "paper_success_rate", "lightblue"),
                  ("robust (sim)", "robust_rate", "tab:orange"), ("robust (paper)", "paper_robust_rate", "moccasin")]
        for k, (label, key, colour) in enumerate(series):
            values = [np.nan if c[key] is None else c[key] for c in cells]
            ax.bar(x + (k - 1.5) * 0.2, values, 0.2, label=label, color=colour)
        ax.set_xticks(x, [f"{c['height_m'] * 100:.0f} cm" for c in cells])
        ax.set(ylim=(0, 130), ylabel="%", title=f"{MODE_TITLES.get(run['mode'], run['mode'])} / "
                                                 f"{run_label(run).split(' / ', 1)[1]}")
        ax.legend(fontsize=7, loc="upper center", ncol=2)
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def write_report(records: list[dict[str, Any]], out_dir: Path, config: dict[str, Any] | None = None) -> dict[str, Any]:
    """Writes summary.json, table_i.md and table_i.png into `out_dir`; returns the summary."""
    summary = summarise(records, config)
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2, allow_nan=False) + "\n")
    (out_dir / "table_i.md").write_text(table_markdown(summary))
    plot_bars(summary, out_dir / "table_i.png")
    return summary


def record_in_manifests(summary: dict[str, Any], model_dir: Path, objects: str) -> list[str]:
    """Write each served model's closed-loop figures into its manifest (`evaluation.closed_loop`), where the
    service ranks default models by them; only for the exact ONNX file that ran (same sha256), and only the table
    scene's figures (the paper's conditions, which the ranking compares). Returns the names."""
    written = []
    for run in summary["runs"]:
        if run.get("scene", "table") != "table":
            continue
        model = run.get("model") or {}
        path = Path(model_dir) / f"{model.get('name')}.json"
        if not path.is_file():
            continue
        manifest = json.loads(path.read_text())
        if manifest.get("sha256") != model.get("sha256"):
            continue
        manifest.setdefault("evaluation", {})["closed_loop"] = {
            "success_rate": run["overall"]["success_rate"], "robust_rate": run["overall"]["robust_rate"],
            "trials": run["overall"]["trials"], "robot": run["robot"], "objects": objects, "unit": "percent",
            "per_height": {f"{h['height_m']:.2f}": h["success_rate"] for h in run["per_height"]},
        }
        path.write_text(json.dumps(manifest, indent=2) + "\n")
        written.append(model["name"])
    return written
