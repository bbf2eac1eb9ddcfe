"""Evaluation of a trained network on fresh frames of given scenes, against the BoC rule.

Frames are rendered as the simulator shows them (the scene's own look, no relighting) at
poses a flight toward the goal passes through. Metrics: IoU at 0.5 over frames with a BoC;
the saliency F-measure (beta^2 = 0.3: precision weighs more) as the maximum over 256
thresholds of F(mean precision, mean recall); MAE over all frames; on frames without a BoC
the share predicted empty (under 0.5 % of pixels above 0.5); inference time per frame with
the resizing, as the perception backend pays it.
"""
from __future__ import annotations

import json
import statistics
import time
from pathlib import Path

import matplotlib
import numpy as np
import torch
from tqdm import tqdm

from common.camera import Intrinsics
from common.config import DEFAULTS
from deploy.saliency.dataset import HFOV_DEG, render_labelled, sample_pose, scene_boxes
from services.perception.saliency.backend import SaliencyMask
from sim_bridge.camera import Camera
from sim_bridge.scene import load_scene
from sim_bridge.world import World

BETA2 = 0.3
EMPTY_AREA = 0.005
N_EXAMPLES = 6
THRESHOLDS = np.arange(256) / 255.0


def _pr_curves(prob: np.ndarray, gt: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Precision and recall at every threshold of THRESHOLDS (prob >= t), from two histograms."""
    bins = np.minimum((prob * 255.0 + 0.5).astype(np.int64), 255)  # pixel at bin k passes t <= k / 255
    pos = np.bincount(bins[gt], minlength=256)
    neg = np.bincount(bins[~gt], minlength=256)
    tp = np.cumsum(pos[::-1])[::-1]
    fp = np.cumsum(neg[::-1])[::-1]
    return tp / np.maximum(tp + fp, 1), tp / max(int(gt.sum()), 1)


def _flight_poses(scene, n: int, rng: np.random.Generator) -> list:
    poses = []
    while len(poses) < n:
        pose = sample_pose(scene, rng, lateral_m=8.0, heading_deg=30.0, p_free=0.0, p_any_heading=0.05)
        if pose is not None:
            poses.append(pose)
    return poses


def evaluate(scenes: list[str | Path], frames: int, model_path: str | Path, out_dir: str | Path, seed: int = 0,
             threads: int = 2, progress: bool = True) -> dict:
    """Evaluate on `frames` frames split over the scene files; writes saliency.json and examples.png."""
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    old_threads = torch.get_num_threads()
    try:
        masker = SaliencyMask(model_path, threads=threads)
        cam = DEFAULTS["camera"]
        intr = Intrinsics.from_hfov(int(cam["width"]), int(cam["height"]), HFOV_DEG)
        camera = Camera(intr)
        rng = np.random.default_rng([seed, 2])  # not the dataset's stream: fresh poses and textures
        loaded = [load_scene(s) for s in scenes]
        counts = [frames // len(loaded) + (i < frames % len(loaded)) for i in range(len(loaded))]
        keep = set(np.linspace(0, frames - 1, min(N_EXAMPLES, frames)).round().astype(int).tolist())
        ious, maes, precisions, recalls, empty_ok, ms, examples = [], [], [], [], [], [], []
        bar = tqdm(total=frames, desc="evaluate", unit="frame", disable=not progress)
        for scene, count in zip(loaded, counts, strict=True):
            boxes = scene_boxes(scene)
            with World(scene, seed=int(rng.integers(2 ** 31))) as world:
                for pos, yaw in _flight_poses(scene, count, rng):
                    rgb, _, mask, _, _, _ = render_labelled(world, camera, boxes, pos, yaw)
                    t = time.perf_counter()
                    prob = masker.probability(rgb)
                    ms.append((time.perf_counter() - t) * 1e3)
                    gt = mask > 0
                    maes.append(float(np.abs(prob - gt).mean()))
                    pred = prob >= 0.5
                    if gt.any():
                        ious.append(float((pred & gt).sum() / (pred | gt).sum()))
                        p, r = _pr_curves(prob, gt)
                        precisions.append(p)
                        recalls.append(r)
                    else:
                        empty_ok.append(float(pred.mean() < EMPTY_AREA))
                    if len(maes) - 1 in keep:
                        examples.append((rgb, gt, prob))
                    bar.update(1)
        bar.close()
    finally:
        torch.set_num_threads(old_threads)
    f_beta = None
    if precisions:
        p, r = np.mean(precisions, axis=0), np.mean(recalls, axis=0)
        f_beta = float(np.max((1 + BETA2) * p * r / np.maximum(BETA2 * p + r, 1e-12)))
    result = {"iou_mean": float(np.mean(ious)) if ious else None, "f_beta_max": f_beta,
              "mae": float(np.mean(maes)) if maes else None,
              "empty_frame_accuracy": float(np.mean(empty_ok)) if empty_ok else None,
              "ms_per_frame_p50": statistics.median(ms) if ms else None, "frames": len(maes),
              "frames_with_boc": len(ious), "frames_without_boc": len(empty_ok), "threads": threads,
              "model": str(model_path), "scenes": [str(s) for s in scenes], "seed": seed}
    (out / "saliency.json").write_text(json.dumps(result, indent=1), encoding="utf-8")
    _plot_examples(examples, out / "examples.png")
    return result


def _plot_examples(examples: list, path: Path) -> None:
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    n = max(len(examples), 1)
    fig, axes = plt.subplots(n, 3, figsize=(9, 2.3 * n), squeeze=False)
    for row, (rgb, gt, prob) in zip(axes, examples, strict=False):
        titles = ("image", "ground truth (BoC rule)", "prediction")
        for ax, img, title in zip(row, (rgb, gt, prob), titles, strict=True):
            ax.imshow(img, cmap=None if img.ndim == 3 else "gray", vmin=0, vmax=1)
            ax.set_title(title, fontsize=8)
    for ax in axes.flat:
        ax.axis("off")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
