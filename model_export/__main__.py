"""Command line: python -m model_export {params,train,evaluate,export,held-out,...} --help."""
from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

from model_export.labels import Q_TARGETS
from model_export.network import ARCHITECTURES
from service.manifest import MODES


def cmd_params(args: argparse.Namespace) -> None:
    from model_export.params import describe

    figures = describe(args.arch, MODES[args.mode], args.input_size)
    print(f"parameters: {figures['parameters']:,}")
    print(f"multiply-accumulates per frame: {figures['macs']:,} ({figures['macs'] / 1e9:.2f} GMAC)")
    print(f"architecture {args.arch}, mode {args.mode} ({MODES[args.mode]} input channels), "
          f"input {args.input_size}x{args.input_size}")


def cmd_train(args: argparse.Namespace) -> None:
    from model_export.train import TrainConfig, train

    cfg = TrainConfig(
        data=args.data, mode=args.mode, out=args.out, epochs=args.epochs, batch_size=args.batch_size, lr=args.lr,
        arch=args.arch, seed=args.seed, split=args.split, split_within_data=args.split_within_data,
        extend_split=args.extend_split, split_kind=args.split_kind,
        extra_data=tuple(args.extra_data),
        layout=args.layout, resume=args.resume, max_steps=args.max_steps, val_every=args.val_every,
        checkpoint_every=args.checkpoint_every, threads=args.threads, workers=args.workers,
        augment=not args.no_augment, mirror=args.mirror, input_size=args.input_size, preprocess=args.preprocess,
        crop_fraction=args.crop_fraction, field_of_view_m=args.field_of_view, unlabelled_weight=args.unlabelled_weight,
        q_target=args.q_target,
        train_crop=args.train_crop, width_weight=args.width_weight,
        bf16=args.bf16, init_from=args.init_from, lr_schedule=args.lr_schedule,
    )
    best = train(cfg)
    print(json.dumps({"best": best, "run": args.out}, indent=1))


def cmd_evaluate(args: argparse.Namespace) -> None:
    import torch

    from model_export.checkpoint import configs_from_checkpoint, load_checkpoint, model_from_checkpoint
    from model_export.datasets import load_dataset
    from model_export.datasets.splits import Split
    from model_export.evaluate import evaluate, onnx_predictor, record_evaluation, torch_predictor, write_report
    from service.manifest import Manifest

    if args.record and not args.onnx:
        raise SystemExit("--record writes into an ONNX model's manifest: give --onnx")
    torch.set_num_threads(args.threads)
    if args.checkpoint:
        model_path = Path(args.checkpoint)
        state = load_checkpoint(model_path)
        mode = state["mode"]
        pre, post = configs_from_checkpoint(state)
        predict = torch_predictor(model_from_checkpoint(state))
    else:
        model_path = Path(args.onnx)
        manifest = Manifest.load(model_path.with_suffix(".json"))
        mode, pre, post = manifest.mode, manifest.preprocess, manifest.postprocess
        predict = onnx_predictor(model_path, args.threads)
    samples = load_dataset(args.data, args.layout)
    if args.split:
        samples = Split.load(args.split).select(samples, args.subset)
    report = {"model": str(model_path), "data": args.data, "split": args.split,
              "subset": args.subset if args.split else "all",
              **evaluate(predict, samples, mode, pre, post, args.batch_size)}
    out = Path(args.out) if args.out else model_path.with_name(f"{model_path.stem}_eval_{report['subset']}.json")
    write_report(report, out)
    if args.record:
        record_evaluation(model_path.with_suffix(".json"), args.record, report)
        print(f"recorded as evaluation.{args.record} in {model_path.with_suffix('.json')}")
    print(f"{report['images']} images ({report['subset']}): top-1 {report['top1_accuracy']:.3f}, "
          f"top-5 {report['top5_accuracy']:.3f}  ({report['metric']})")
    print(f"wrote {out}")


def cmd_export(args: argparse.Namespace) -> None:
    from model_export.export import export

    manifest = export(args.checkpoint, args.out, args.evaluation, args.name, args.version, width=args.width,
                      select_sigma=args.select_sigma)
    print(f"wrote {args.out} and {Path(args.out).with_suffix('.json')}: {manifest.mode}, "
          f"{manifest.parameters:,} parameters, parity {manifest.evaluation['onnx_parity_max_abs_diff']:.1e}, "
          f"sha256 {manifest.sha256[:12]}...")


def cmd_optimise(args: argparse.Namespace) -> None:
    from model_export.graph import optimise_file

    for path in args.onnx:
        result = optimise_file(path)
        done = [f"{result[key]} {what}" for key, what in (("fused_heads", "output heads fused into one convolution"),
                ("channels_last_shuffles", "pixel shuffles made channels-last"),
                ("any_input_size", "axes or reshapes freed for any input size")) if result[key]]
        if done:
            print(f"{path}: {', '.join(done)}; outputs within {result['max_abs_diff']:.1e}, sha256 "
                  f"{result['sha256'][:12]}... recorded in its manifest")
        else:
            print(f"{path}: nothing to rewrite")


def cmd_held_out(args: argparse.Namespace) -> None:
    from model_export.datasets import load_dataset
    from model_export.datasets.splits import Split, held_out_objects

    objects = sorted(held_out_objects(Split.load(args.split), load_dataset(args.data)))
    Path(args.out).write_text(json.dumps(objects, indent=1))
    print(f"{len(objects)} objects of the split's validation and test images in {args.data}: wrote {args.out}")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m model_export",
                                     description="UG-Net V2 grasp network: size, training, evaluation, ONNX export.")
    sub = parser.add_subparsers(dest="command", required=True)
    modes, archs = sorted(MODES), sorted(ARCHITECTURES)

    p = sub.add_parser("params", help="print parameters and multiply-accumulates per frame",
                       description="Print the parameter count and multiply-accumulates per frame of a network.")
    p.add_argument("--mode", choices=modes, default="rgbd", help="input channels: depth 1, grey_depth 2, rgbd 4")
    p.add_argument("--arch", choices=archs, default="ugnet_v2",
                   help="ugnet_v2 (the paper's network, default); ggcnn2 and grconvnet are the baselines")
    p.add_argument("--input-size", type=int, default=304, help="input side in pixels (default 304)")
    p.set_defaults(func=cmd_params)

    p = sub.add_parser("train", help="train on a Cornell-layout or Jacquard dataset",
                       description="Train with MSE on the four maps and Adam. Writes split.json, last.pt, best.pt, "
                                   "metrics.json and curves.png into --out; rerun with --resume to continue.")
    p.add_argument("--data", required=True, help="dataset folder (Cornell layout, generator output, or Jacquard)")
    p.add_argument("--mode", choices=modes, required=True, help="input channels: depth 1, grey_depth 2, rgbd 4")
    p.add_argument("--out", required=True, help="run folder, e.g. runs/ugnet_rgbd")
    p.add_argument("--epochs", type=int, default=10, help="total epochs (paper: 10)")
    p.add_argument("--batch-size", type=int, default=4, help="paper: 4")
    p.add_argument("--lr", type=float, default=1e-3, help="Adam learning rate")
    p.add_argument("--arch", choices=archs, default="ugnet_v2",
                   help="ugnet_v2 (the paper's network, default); ggcnn2 and grconvnet are the baselines")
    p.add_argument("--seed", type=int, default=0,
                   help="seeds the split, the initial weights, the batch order and the augmentation")
    split = p.add_mutually_exclusive_group()
    split.add_argument("--split", help="split JSON to use (default: make one and save it as OUT/split.json)")
    split.add_argument("--extend-split", metavar="SPLIT",
                       help="object-wise split JSON of an earlier, smaller generation of the same data: its objects "
                            "keep their side, new objects are split by --seed (to go on training a model on more data)")
    split.add_argument("--split-kind", choices=["image", "object"], default="image",
                       help="how to make the split: image-wise or object-wise 80/20")
    p.add_argument("--split-within-data", action="store_true",
                   help="with --split: use the split's images that DATA holds (a smaller generation of the same "
                        "seeded data, e.g. its first 1,200 images); without it a missing image is an error")
    p.add_argument("--extra-data", nargs="+", default=[], metavar="DIR",
                   help="more datasets whose images only train (e.g. cluttered scenes of the same object pool): an "
                        "image showing any object of the split's validation or test images is left out")
    p.add_argument("--layout", choices=["auto", "cornell", "jacquard"], default="auto")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.pt, mid-epoch if it stopped there")
    p.add_argument("--max-steps", type=int, help="stop after this many optimiser steps in total (resumable)")
    p.add_argument("--val-every", type=int, default=0, help="also validate every N steps (0: once per epoch)")
    p.add_argument("--checkpoint-every", type=int, default=250, help="save OUT/last.pt every N steps")
    p.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    p.add_argument("--workers", type=int, default=0, help="data-loading worker processes")
    p.add_argument("--no-augment", action="store_true", help="train without rotation/zoom/shift augmentation")
    p.add_argument("--mirror", action="store_true", help="the augmentation also mirrors half the frames")
    p.add_argument("--input-size", type=int, default=304, help="network input side, divisible by 16 (paper: 304)")
    p.add_argument("--preprocess", choices=("metric", "paper"), default="metric",
                   help="metric (default: a crop of fixed metres at the scene's depth, relief depth, width in "
                        "metres) or paper (a fixed share of the image, min-max depth, width in model pixels)")
    p.add_argument("--field-of-view", type=float, default=0.25,
                   help="metric view: the crop's side in metres at the reference depth (default 0.25)")
    p.add_argument("--crop-fraction", type=float, default=1.0,
                   help="paper view: side of the centred square crop as a fraction of the image's shorter side")
    p.add_argument("--unlabelled-weight", type=float, default=0.1,
                   help="weight in the Q loss of untested pixels on or near objects (tested and bare-table "
                        "pixels weigh 1; default 0.1)")
    p.add_argument("--q-target", choices=Q_TARGETS, default="any",
                   help="Q where several tested grasps cover a pixel: 1 if any held (default, the paper's labels), "
                        "the share that held, or the best robustness of the positives there (data re-tested by "
                        "`sim_harness robust-labels`; model_export/labels.py)")
    p.add_argument("--train-crop", type=int, default=0,
                   help="train on square windows of this side (a multiple of 16) of the prepared input, mostly "
                        "around positives; validation and inference use the whole input (default 0: whole input)")
    p.add_argument("--width-weight", type=float, default=1.0,
                   help="lambda of the width map's error (the other maps: 1; default 1, the paper's)")
    p.add_argument("--bf16", action="store_true",
                   help="bfloat16 autocast for the forward pass (about 2x faster on CPUs with AMX/AVX-512 BF16)")
    p.add_argument("--init-from", help="start from this checkpoint (any mode: the first convolution is mapped "
                                       "channel by channel, e.g. fine-tune depth from rgbd)")
    p.add_argument("--lr-schedule", choices=("constant", "cosine"), default="constant",
                   help="constant (paper), or cosine decay to 2%% of --lr over --max-steps (or all epochs)")
    p.set_defaults(func=cmd_train)

    p = sub.add_parser("evaluate", help="rectangle-metric accuracy of a checkpoint or an ONNX model",
                       description="Top-1 and top-5 rectangle metric (IoU > 0.25, angle < 30 deg) using the "
                                   "service's own preprocessing and decoding. Prints and writes a JSON report.")
    source = p.add_mutually_exclusive_group(required=True)
    source.add_argument("--checkpoint", help="a .pt file written by train")
    source.add_argument("--onnx", help="a .onnx file with its NAME.json manifest beside it")
    p.add_argument("--data", required=True, help="dataset folder")
    p.add_argument("--split", help="split JSON (e.g. runs/NAME/split.json); without it every image is used")
    p.add_argument("--subset", choices=["train", "val", "test"], default="test")
    p.add_argument("--layout", choices=["auto", "cornell", "jacquard"], default="auto")
    p.add_argument("--out", help="report path (default: beside the model, MODEL_eval_SUBSET.json)")
    p.add_argument("--batch-size", type=int, default=4)
    p.add_argument("--threads", type=int, default=2)
    p.add_argument("--record", choices=["object_wise", "image_wise"],
                   help="with --onnx: also write the report into the model's manifest under this key (object_wise: "
                        "unseen objects, the figure the service ranks its defaults by after closed-loop success)")
    p.set_defaults(func=cmd_evaluate)

    p = sub.add_parser("export", help="export a checkpoint to ONNX plus its manifest",
                       description="Write NAME.onnx (input 'input', outputs q, cos2, sin2, width, dynamic batch) "
                                   "and NAME.json beside it, after checking onnxruntime matches torch.")
    p.add_argument("--checkpoint", required=True, help="a .pt file written by train, usually runs/NAME/best.pt")
    p.add_argument("--out", required=True, help="e.g. service/models/ugnet_rgbd.onnx")
    p.add_argument("--evaluation", nargs="+", help="evaluate reports to record in the manifest, keyed by file "
                                                   "stem when several (default: the checkpoint's validation figures)")
    p.add_argument("--name", help="model name in the manifest (default: the file name)")
    p.add_argument("--version", help="model version (default: package version + sha256 prefix)")
    p.add_argument("--width", choices=["measured", "network"], default="measured",
                   help="metric models: the opening the service reports, measured along the closing line in the "
                        "input's relief (default) or read from the network's width map")
    p.add_argument("--select-sigma", type=float,
                   help="pick grasps on the Q map smoothed with this Gaussian, in model pixels (default: the Q "
                        "smoothing, 2); the reported quality keeps the Q smoothing. Choose it on validation images "
                        "(`sim_harness verify --split`)")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("optimise", help="apply the exact graph rewrites to shipped ONNX models in place",
                       description="Rewrite NAME.onnx so that ONNX Runtime reads the last feature map once for all "
                                   "four output maps, runs an int8 graph's pixel shuffles channels-last and takes "
                                   "inputs of any height and width (multiples of 16) "
                                   "(model_export.graph), check the outputs are unchanged, and record the new "
                                   "sha256 in NAME.json. New exports and int8 variants are written this way already.")
    p.add_argument("--onnx", nargs="+", required=True, type=Path, help="models to rewrite, e.g. service/models/*.onnx")
    p.set_defaults(func=cmd_optimise)

    p = sub.add_parser("held-out", help="the objects of a split's validation and test images, as a JSON list",
                       description="Write the ids of every object the split's validation or test images show, for "
                                   "`sim_harness dataset --exclude-objects`: extra training data (e.g. clutter) "
                                   "drawn without them joins the split's training side whole.")
    p.add_argument("--data", required=True, help="the split's dataset folder")
    p.add_argument("--split", required=True, type=Path, help="split JSON")
    p.add_argument("--out", required=True, type=Path, help="JSON list to write")
    p.set_defaults(func=cmd_held_out)

    from model_export import quantize, triton

    p = sub.add_parser("quantize", help="int8 (static, calibrated) and fp16 variants of a shipped model",
                       description="Write NAME_int8.onnx / NAME_fp16.onnx with their manifests beside the source "
                                   "model, calibrated on dataset frames, and record their accuracy cost.")
    quantize.add_arguments(p)
    p.set_defaults(func=quantize.run)

    p = sub.add_parser("triton", help="write a Triton Inference Server model repository of the shipped models",
                       description="ugnet_<mode>/config.pbtxt + ugnet_<mode>/1/model.onnx per shipped model, with "
                                   "dynamic batching and a CPU instance group; names and shapes read from the ONNX.")
    triton.add_arguments(p)
    p.set_defaults(func=triton.run)
    return parser


def main(argv: list[str] | None = None) -> None:
    args = build_parser().parse_args(argv)
    args.func(args)


if __name__ == "__main__":
    sys.exit(main())
