"""`skyservo saliency dataset|train|eval|export|speed`: the learned Building-of-Concern mask, end to end.

The work itself lives in deploy/saliency/ (data, training, evaluation, export) and
services/perception/saliency/ (the network and its runtimes); this is only its command line.
"""
from __future__ import annotations

import json
import sys

DEFAULT_MODEL = "models/boc_saliency.pt"


def add_parser(subparsers) -> None:
    p = subparsers.add_parser("saliency", help="data, training, evaluation and speed of the learned BoC mask",
                              description="The BASNet-style Building-of-Concern network: render a labelled "
                              "dataset, train it, evaluate it on fresh frames of any scene files, time it.")
    sub = p.add_subparsers(dest="saliency_cmd", required=True)
    d = sub.add_parser("dataset", help="render N labelled frames (DUTS layout: images/, masks/) to DIR")
    d.add_argument("--n", type=int, required=True, help="number of frames")
    d.add_argument("--seed", type=int, default=0, help="the same seed renders the same frames")
    d.add_argument("--out", required=True, help="output folder (created; its images/ must be empty)")
    d.add_argument("--scenes", nargs="*", default=None, help="scene files flown besides the generated ones")
    d.add_argument("--per-scene", type=int, default=10, help="frames per scene (fewer: more scenes, slower)")
    t = sub.add_parser("train", help="train on a DUTS-layout folder (ours or real images with masks)")
    t.add_argument("--data", required=True, nargs="+", help="one or more DUTS-layout folders, read as one set")
    t.add_argument("--out", default=DEFAULT_MODEL, help="checkpoint written at the end (best validation IoU)")
    t.add_argument("--epochs", type=int, default=30, help="passes over the training set")
    t.add_argument("--batch", type=int, default=8, help="frames per optimiser step")
    t.add_argument("--lr", type=float, default=1e-3, help="learning rate (Adam)")
    t.add_argument("--seed", type=int, default=0,
                   help="seed of the split, the initial weights, the shuffling and the augmentations")
    t.add_argument("--resume", action="store_true", help="continue from <out>.last.pt")
    t.add_argument("--init", default=None, help="start from this checkpoint's weights (fine-tune, e.g. on real "
                   "footage); a fresh optimiser, the checkpoint's network size")
    t.add_argument("--width", type=int, default=8, help="channels of the first encoder stage")
    t.add_argument("--coords", action="store_true", help="pixel column and row as two more input channels "
                   "(CoordConv); with --init, an RGB-only checkpoint gains them at zero weight")
    t.add_argument("--average-from", type=int, default=None, metavar="EPOCH",
                   help="also average the weights of every epoch from this one on (SWA) and keep the average "
                   "if it validates better than the best epoch; may be switched on at a --resume")
    t.add_argument("--size", type=int, nargs=2, default=(160, 120), metavar=("W", "H"),
                   help="network input [px]")
    t.add_argument("--threads", type=int, default=2, help="torch CPU threads")
    e = sub.add_parser("eval", help="IoU, F-beta, MAE, empty-frame accuracy and speed on fresh frames")
    e.add_argument("--scenes", nargs="+", required=True, help="scene files or folders of them")
    e.add_argument("--frames", type=int, default=200, help="total, split over the scenes")
    e.add_argument("--model", default=DEFAULT_MODEL, help="checkpoint to evaluate")
    e.add_argument("--out", required=True, help="output folder (created): saliency.json, examples.png")
    e.add_argument("--seed", type=int, default=0, help="the same seed renders the same frames")
    e.add_argument("--threads", type=int, default=1, help="torch CPU threads")
    x = sub.add_parser("export", help="ONNX graph of a checkpoint for the torch-free runtime (perception.inference: "
                       "onnx)")
    x.add_argument("--model", default=DEFAULT_MODEL, help="checkpoint to export")
    x.add_argument("--out", default=None, help="default: the checkpoint's path with .onnx")
    s = sub.add_parser("speed", help="parameter count and CPU latency of the network per thread count")
    s.add_argument("--width", type=int, default=8, help="channels of the first encoder stage")
    s.add_argument("--coords", action="store_true", help="with the two coordinate channels")
    s.add_argument("--size", type=int, nargs=2, default=(160, 120), metavar=("W", "H"), help="network input [px]")
    s.add_argument("--threads", type=int, nargs="+", default=[1, 2], help="torch CPU thread counts to time")
    s.add_argument("--rounds", type=int, default=10, help="configurations alternate, so load changes hit all alike")
    s.add_argument("--frames", type=int, default=20, help="frames per configuration and round")
    s.add_argument("--models", nargs="+", default=None, metavar="CHECKPOINT",
                   help="time these checkpoints instead, as the perception backend runs them (320x240 frame, "
                   "resize included, 1 thread), alternating, with each one's ratio to the first")
    s.add_argument("--runtimes", nargs="+", choices=("torch", "onnx"), default=None,
                   help="time each checkpoint under these runtimes (the .onnx beside it for onnx); "
                   f"without --models: {DEFAULT_MODEL}")


def _speed(args) -> int:
    import copy
    import os
    import statistics

    if args.models or args.runtimes:  # before torch: the onnx runtime is timed where torch is not installed
        return _speed_of_checkpoints(args)
    import torch

    from services.perception.saliency.model import BASNetLite, count_parameters, inference_ms
    torch.manual_seed(0)
    plain = BASNetLite(width=args.width, coords=args.coords).eval()
    models = {"plain": plain, "fused": copy.deepcopy(plain).fuse()}
    print(f"width {args.width}: {count_parameters(plain)} parameters; load average {os.getloadavg()[0]:.2f}")
    times: dict = {(m, n): [] for m in models for n in args.threads}
    for _ in range(args.rounds):
        for (m, n), t in times.items():
            t += inference_ms(models[m], tuple(args.size), n, args.frames, warmup=3)
    for (m, n), t in times.items():
        print(f"  {m} threads {n}: p50 {statistics.median(t):.2f} ms, p95 {statistics.quantiles(t, n=20)[-1]:.2f} ms")
    return 0


def _speed_of_checkpoints(args) -> int:
    import os
    import statistics
    import time

    import numpy as np

    from services.perception.saliency.backend import load_backend
    models, runtimes = args.models or [DEFAULT_MODEL], args.runtimes or ["torch"]
    # a list: the same file twice is allowed
    maskers = [(f"{m} ({r})", load_backend(m, r, threads=1)) for m in models for r in runtimes]
    rgb = (np.random.default_rng(0).random((240, 320, 3)) * 255).astype(np.uint8)
    times: list[list[float]] = [[] for _ in maskers]
    for _ in range(args.rounds):
        for (_, masker), t in zip(maskers, times, strict=True):
            for i in range(args.frames + 3):
                start = time.perf_counter()
                masker.probability(rgb)
                if i >= 3:
                    t.append((time.perf_counter() - start) * 1e3)
    first = statistics.median(times[0])
    print(f"1 thread, load average {os.getloadavg()[0]:.2f}")
    for (m, _), t in zip(maskers, times, strict=True):
        p50 = statistics.median(t)
        print(f"  {m}: p50 {p50:.2f} ms, p95 {statistics.quantiles(t, n=20)[-1]:.2f} ms, x{p50 / first:.2f}")
    return 0


def run(args) -> int:
    """Run a parsed `saliency` command. A missing or unusable checkpoint, model or data folder is one
    line on stderr and exit 2 (the loaders' messages name the file); anything else keeps its traceback."""
    from common.service import StartupError  # CheckpointError, OnnxModelError
    try:
        return _run(args)
    except (StartupError, FileNotFoundError, FileExistsError) as e:
        print(f"skyservo saliency {args.saliency_cmd}: {' '.join(str(e).split())}", file=sys.stderr)
        return 2


def _run(args) -> int:
    import services.perception.saliency  # noqa: F401  (sets OpenMP's passive wait before torch loads)
    cmd = args.saliency_cmd
    if cmd == "dataset":
        from deploy.saliency.dataset import make_dataset
        meta = make_dataset(args.out, args.n, args.seed, scenes=args.scenes, frames_per_scene=args.per_scene)
        print(f"wrote {args.n} frames to {args.out} ({meta['empty_fraction']:.0%} without a BoC)")
    elif cmd == "train":
        from deploy.saliency.train import train
        res = train(args.data, args.out, args.epochs, args.batch, args.lr, args.seed, args.resume,
                    input_size=tuple(args.size), width=args.width, threads=args.threads, init=args.init,
                    coords=args.coords, average_from=args.average_from)
        kept = (f"the average of epochs {res['averaged_epochs']}" if res["averaged_epochs"]
                else f"epoch {res['best_epoch']}")
        print(f"best val IoU {res['best_val_iou']} at epoch {res['best_epoch']}; kept {kept} -> {args.out}")
    elif cmd == "eval":
        from deploy.saliency.evaluate import evaluate
        from sim_bridge.scene import scene_files
        res = evaluate(scene_files(args.scenes), args.frames, args.model, args.out, args.seed, args.threads)
        print(json.dumps(res, indent=1))
    elif cmd == "export":
        from deploy.saliency.export import export
        res = export(args.model, args.out)
        meta = res["metadata"]
        print(f"wrote {res['out']} ({res['bytes'] / 1e6:.2f} MB, input {meta['input_size']}, coords {meta['coords']}, "
              f"opset {meta['opset']}); max |onnx - torch| {res['max_abs_diff']:.1e} on a random frame")
    elif cmd == "speed":
        return _speed(args)
    else:
        raise SystemExit(f"saliency: unknown subcommand {cmd!r}")
    return 0
