"""`calibrate`: make a model's reported quality the probability that its grasp holds, measured in simulation.

The network's Q is a regression target, not a probability: the shipped models put a good grasp's smoothed Q near
0.5 while most of those grasps hold, so a robot that thresholds Q (or the paper's robust rate, Q > 0.5) learns
little from it. This command serves a copy of the model folder without any calibration, executes the top grasp of
each image of a dataset in that image's own settled scene (as `verify` does), fits a monotone map from Q to the
observed success (isotonic regression, each block's rate shrunk towards one half by one success and one failure,
so a finite sample never claims certainty), and writes it as `postprocess.quality_knots` into the manifest of the
model that served and of its family in --models (its float32 source and that source's variants, which rank grasps
the same; another architecture of the same mode keeps its own). Grasp
choice does not change, only the number reported with it. Fit it on images of objects the models were not
trained on and that are not the test objects (e.g. a training split's val and test subsets); writes
calibration.json (knots, reliability table before and after) and calibration.png into --out.
"""
from __future__ import annotations

import argparse
import json
import shutil
from contextlib import ExitStack
from pathlib import Path

import numpy as np

from client import GraspClient
from service.launcher import ServiceProcess
from service.postprocess import calibrated_quality
from sim_harness.dataset import image_stem
from sim_harness.trials import TrialConfig
from sim_harness.verify import split_indices, verify

BINS = (0.0, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.8, 1.0)  # reliability table


def isotonic(x: np.ndarray, y: np.ndarray, weights: np.ndarray | None = None) -> list[tuple[float, float, float]]:
    """Pool-adjacent-violators: blocks (mean x, mean y, weight) in increasing x whose mean y never decreases."""
    w = np.ones(len(x)) if weights is None else np.asarray(weights, float)
    order = np.argsort(x, kind="stable")
    blocks: list[list[float]] = []  # weighted sums of x and y, and the weight
    for xi, yi, wi in zip(x[order], y[order], w[order], strict=True):
        blocks.append([wi * xi, wi * yi, wi])
        while len(blocks) > 1 and blocks[-2][1] / blocks[-2][2] >= blocks[-1][1] / blocks[-1][2]:
            last = blocks.pop()
            blocks[-1] = [a + b for a, b in zip(blocks[-1], last, strict=True)]
    return [(sx / n, sy / n, n) for sx, sy, n in blocks]


def fit_knots(quality: np.ndarray, success: np.ndarray) -> list[tuple[float, float]]:
    """Knots (Q, P(success)) of the monotone fit; each block's rate is (successes + 1) / (grasps + 2), pooled again
    where that shrinkage broke the order. Rounded to 4 decimals for the manifest."""
    blocks = isotonic(np.asarray(quality, float), np.asarray(success, float))
    q, p, n = (np.array(column) for column in zip(*blocks, strict=True))
    pooled = isotonic(q, (p * n + 1) / (n + 2), n)
    return [(round(float(a), 4), round(float(b), 4)) for a, b, _ in pooled]


def reliability(quality: np.ndarray, success: np.ndarray) -> list[dict]:
    """Per quality bin: grasps, mean quality, observed success rate."""
    rows = []
    for lo, hi in zip(BINS[:-1], BINS[1:], strict=True):
        inside = (quality >= lo) & ((quality < hi) if hi < 1 else (quality <= hi))
        if inside.any():
            rows.append({"bin": [lo, hi], "grasps": int(inside.sum()),
                         "mean_quality": round(float(quality[inside].mean()), 4),
                         "success_rate": round(float(success[inside].mean()), 4)})
    return rows


def uncalibrated_copy(models: Path, dest: Path) -> None:
    """The model folder with every manifest's calibration removed; the ONNX and check files are linked."""
    dest.mkdir(parents=True, exist_ok=True)
    for path in models.iterdir():
        target = dest / path.name
        target.unlink(missing_ok=True)
        if path.suffix == ".json":
            manifest = json.loads(path.read_text())
            manifest.get("postprocess", {}).pop("quality_knots", None)
            target.write_text(json.dumps(manifest, indent=2) + "\n")
        elif path.is_file():
            target.symlink_to(path.resolve())


def family(models: Path, served: str) -> set[str]:
    """The served model, its float32 source and that source's other variants: the models that rank grasps alike."""
    manifests = {m["name"]: m for m in (json.loads(p.read_text()) for p in models.glob("*.json")) if "name" in m}
    root = (manifests.get(served, {}).get("training") or {}).get("source_model") or served
    return {name for name, m in manifests.items()
            if name == root or (m.get("training") or {}).get("source_model") == root}


def write_knots(models: Path, names: set[str], knots: list[tuple[float, float]], how: dict) -> list[str]:
    """Record the knots in the manifests of those models; returns the names written."""
    written = []
    for path in sorted(models.glob("*.json")):
        manifest = json.loads(path.read_text())
        if manifest.get("name") not in names or "postprocess" not in manifest:
            continue
        manifest["postprocess"]["quality_knots"] = [list(k) for k in knots]
        manifest.setdefault("evaluation", {})["quality_calibration"] = how
        path.write_text(json.dumps(manifest, indent=2) + "\n")
        written.append(manifest["name"])
    return written


def plot(before: list[dict], after: list[dict], knots: list[tuple[float, float]], path: Path, title: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, (left, right) = plt.subplots(1, 2, figsize=(10, 4.2))
    for rows, label, marker in ((before, "network Q", "o"), (after, "calibrated", "s")):
        left.plot([r["mean_quality"] for r in rows], [r["success_rate"] for r in rows], marker=marker, label=label)
    left.plot([0, 1], [0, 1], "k:", lw=1, label="perfectly calibrated")
    left.set(xlabel="reported quality (bin mean)", ylabel="grasps that held", xlim=(0, 1), ylim=(0, 1.02),
             title="reliability")
    left.legend(loc="lower right")
    raw, calibrated = zip(*knots, strict=True)
    right.plot(raw, calibrated, marker=".")
    right.set(xlabel="network Q (smoothed)", ylabel="reported quality", xlim=(0, 1), ylim=(0, 1.02),
              title="calibration map")
    fig.suptitle(title)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--models", type=Path, required=True, help="model folder whose manifests get the calibration")
    parser.add_argument("--mode", choices=("depth", "grey_depth", "rgbd"), required=True)
    parser.add_argument("--data", type=Path, required=True, help="a dataset written by `python -m sim_harness dataset`")
    parser.add_argument("--split", type=Path, required=True, help="split.json whose subsets hold the images to fit on")
    parser.add_argument("--subsets", nargs="+", choices=("train", "val", "test"), default=["val", "test"],
                        help="subsets of --split to fit on (default: val test, objects never trained on)")
    parser.add_argument("--images", type=int, help="at most this many images of each subset, in split order")
    parser.add_argument("--opening-margin", type=float, default=0.02, help="as verify and the trials (0.02 m)")
    parser.add_argument("--dry-run", action="store_true", help="fit and report, leave the manifests as they are")
    parser.add_argument("--out", type=Path, required=True, help="folder for calibration.json, .png and the service log")


def run(args: argparse.Namespace) -> int:
    args.out.mkdir(parents=True, exist_ok=True)
    wanted = sorted({i for subset in args.subsets for i in split_indices(args.split, subset)[:args.images]})
    indices = [i for i in wanted if Path(f"{image_stem(args.data, i)}meta.json").is_file()]
    if not indices:
        raise SystemExit(f"none of the {len(wanted)} images of {args.subsets} is in {args.data}")
    if len(indices) < len(wanted):
        print(f"{len(indices)} of the {len(wanted)} images of {'+'.join(args.subsets)} are in {args.data}: "
              "fitting on those")
    raw_models = args.out / "uncalibrated_models"
    shutil.rmtree(raw_models, ignore_errors=True)
    uncalibrated_copy(args.models, raw_models)
    with ExitStack() as stack:
        url = stack.enter_context(ServiceProcess(raw_models, args.out / "service.log")).url
        client = stack.enter_context(GraspClient(url, timeout=120.0))
        verified = verify(client, args.data, indices, args.mode, args.opening_margin)
    records = [r for r in verified if r["quality"] is not None]  # images with no valid grasp have no Q to fit
    quality = np.array([r["quality"] for r in records])
    success = np.array([r["top1"] for r in records], float)
    knots = fit_knots(quality, success)
    calibrated = calibrated_quality(quality, knots)
    robust = TrialConfig().robust_quality  # the trials' robust rate: success with quality above this
    how = {"method": "isotonic regression of top-1 success on Q, shrunk by (s + 1) / (n + 2)",
           "data": str(args.data), "split": f"{args.split}:{'+'.join(args.subsets)}", "images": len(records),
           "images_without_a_valid_grasp": len(verified) - len(records),
           "fitted_on": sorted({r["model"] for r in records}), "top1_success": round(float(success.mean()), 4),
           "robust_rate_before": round(float((success * (quality > robust)).mean()), 4),
           "robust_rate_after": round(float((success * (calibrated > robust)).mean()), 4)}
    report = {**how, "knots": knots, "reliability_before": reliability(quality, success),
              "reliability_after": reliability(calibrated, success), "per_image": records}
    served = set().union(*(family(args.models, name) for name in how["fitted_on"]))
    written = [] if args.dry_run else write_knots(args.models, served, knots, how)
    report["written_to"] = written
    (args.out / "calibration.json").write_text(json.dumps(report, indent=1) + "\n")
    plot(report["reliability_before"], report["reliability_after"], knots, args.out / "calibration.png",
         f"{args.mode}: {len(records)} top grasps executed, {success.mean():.1%} held")
    print(f"{args.mode}: {len(records)} images, top-1 held {success.mean():.1%}; grasps held with Q > 0.5: "
          f"{how['robust_rate_before']:.1%} before, {how['robust_rate_after']:.1%} after calibration; "
          f"{len(knots)} knots written to {', '.join(written) or 'no manifest (dry run)'}")
    return 0
