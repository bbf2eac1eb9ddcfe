"""Training of BASNetLite on a SaliencyFolder, resumable epoch by epoch.

Two files: `<out>.last.pt` after every epoch (model, optimiser, epoch, config, history and the
best weights so far) to resume from, and `out` at the end with the best-validation-IoU weights
and the model config that `load_model` rebuilds the network from.

With `average_from`, the weights after each epoch from that one on are also averaged (SWA,
Izmailov et al. 2018: the mean of the points a constant learning rate bounces between sits in a
flatter, better-generalising spot than any one of them), the average's BatchNorm statistics are
measured again on training batches, and the average is validated like an epoch. The final
file holds whichever of the average and the best epoch validates better. Everything random is a
function of (seed, epoch): the split, the shuffling and the augmentations, so a resumed run
is the same run.
"""
from __future__ import annotations

import copy
import time
from pathlib import Path

import numpy as np
import torch
from tqdm import tqdm

from deploy.saliency.dataset import SaliencyFolder
from deploy.saliency.loss import total_loss
from services.perception.saliency import check_threads
from services.perception.saliency.model import BASNetLite, count_parameters, load_model

DEFAULT_WIDTH = 8
BN_BATCHES = 100  # training batches that re-measure the averaged weights' BatchNorm statistics
BETAS = (0.9, 0.999)


def last_path(out_path: str | Path) -> Path:
    """Where the per-epoch checkpoint of a run writing `out_path` lives."""
    out = Path(out_path)
    return out.with_name(out.stem + ".last" + out.suffix)


def split(n: int, val_fraction: float, seed: int) -> tuple[list[int], list[int]]:
    """(train, val) indices from a seeded permutation; at least one of each when n >= 2."""
    perm = np.random.default_rng([seed, 7]).permutation(n).tolist()  # own stream: not the model's init
    n_val = min(max(1, round(val_fraction * n)), n - 1) if n >= 2 and val_fraction > 0 else 0
    return sorted(perm[n_val:]), sorted(perm[:n_val])


def image_iou(prob: torch.Tensor, target: torch.Tensor, threshold: float = 0.5) -> torch.Tensor:
    """IoU per image of the binarised maps; 1 when both are empty (a correct "no BoC")."""
    p, g = prob.flatten(1) >= threshold, target.flatten(1) >= 0.5
    inter, union = (p & g).sum(1).float(), (p | g).sum(1).float()
    return torch.where(union > 0, inter / union.clamp(min=1), torch.ones_like(union))


def validate(model: BASNetLite, data: SaliencyFolder, batch: int) -> dict:
    """Mean hybrid loss and mean IoU (empty frames included: a false alarm there scores 0)."""
    if len(data) == 0:
        return {"val_loss": None, "val_iou": None}
    model.eval()
    losses, ious = [], []
    with torch.inference_mode():
        for x, y in torch.utils.data.DataLoader(data, batch_size=batch):
            out = model(x)
            losses.append(float(total_loss(out, y)) * len(x))
            ious.append(image_iou(torch.sigmoid(out[0]), y))
    return {"val_loss": sum(losses) / len(data), "val_iou": float(torch.cat(ious).mean())}


def train(data_dir: str | Path | list, out_path: str | Path, epochs: int, batch: int, lr: float = 1e-3,
          seed: int = 0, resume: bool = False, val_fraction: float = 0.1, input_size: tuple[int, int] = (160, 120),
          width: int = DEFAULT_WIDTH, threads: int = 2, progress: bool = True, init: str | Path | None = None,
          coords: bool = False, average_from: int | None = None) -> dict:
    """Train up to `epochs` epochs in total; with resume, continue from `<out>.last.pt` if there is one
    (its epochs count). `init` starts from another checkpoint's weights (fine-tuning, e.g. on real
    footage) with a fresh optimiser; its network settings replace `width`, and `coords` adds the
    coordinate channels to it if it lacks them. `data_dir` may be a list of folders. Returns the
    final checkpoint (also saved to out_path)."""
    check_threads(threads)
    old_threads = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        dirs = [Path(d) for d in (data_dir if isinstance(data_dir, (list, tuple)) else [data_dir])]
        return _train(dirs, Path(out_path), epochs, batch, lr, seed, resume, val_fraction,
                      tuple(input_size), width, progress, None if init is None else Path(init), coords,
                      average_from)
    finally:
        torch.set_num_threads(old_threads)


def _train(data_dirs: list[Path], out_path: Path, epochs: int, batch: int, lr: float, seed: int, resume: bool,
           val_fraction: float, input_size: tuple[int, int], width: int, progress: bool, init: Path | None,
           coords: bool, average_from: int | None) -> dict:
    n_images = len(SaliencyFolder(data_dirs, input_size))
    torch.manual_seed(seed)
    if init is not None:
        model, init_cfg = load_model(init)
        if list(init_cfg["input_size"]) != list(input_size):
            raise ValueError(f"init: {init} takes input {init_cfg['input_size']}, not {input_size}")
        width = model.config["width"]
        if coords:
            model = model.with_coords()
    else:
        model = BASNetLite(width=width, coords=coords)
    config = {"data_dir": [str(d) for d in data_dirs], "n_images": n_images, "batch": batch, "lr": lr,
              "betas": BETAS, "seed": seed, "val_fraction": val_fraction, "input_size": list(input_size),
              "width": width, "init": None if init is None else str(init),
              "coords": model.coords}
    opt = torch.optim.Adam(model.parameters(), lr=lr, betas=BETAS, weight_decay=0.0)
    state = {"epoch": 0, "history": [], "best_iou": None, "best_epoch": 0, "best_model": None,
             "avg_model": None, "avg_epochs": [], "average_from": average_from}
    if resume and last_path(out_path).is_file():
        ck = torch.load(last_path(out_path), map_location="cpu", weights_only=False)
        # else not the same run; runs saved before coords existed had none
        for key in ("input_size", "width", "seed", "batch", "val_fraction", "n_images", "init", "coords"):
            if ck["config"].get(key, False if key == "coords" else None) != config[key]:
                raise ValueError(f"resume: {key} is {config[key]!r}, the checkpoint was trained with "
                                 f"{ck['config'].get(key)!r}")
        model.load_state_dict(ck["model"])
        opt.load_state_dict(ck["optimizer"])
        # runs saved before averaging existed have neither key; the first averaged epoch is where it began
        saved_from = ck.get("average_from", (ck.get("avg_epochs") or [None])[0])
        state = {k: ck.get(k, state[k]) for k in state}
        if saved_from is not None and saved_from != average_from:
            raise ValueError(f"resume: average_from is {average_from!r}, the run averages from epoch {saved_from}")
        if saved_from is None and average_from is not None:  # switched on at this resume
            if state["epoch"] > average_from:
                raise ValueError(f"resume: averaging from epoch {average_from} needs its weights; the run is "
                                 f"at epoch {state['epoch']}")
            if state["epoch"] == average_from:  # the saved weights are the first averaged ones
                state.update(avg_model=copy.deepcopy(model.state_dict()), avg_epochs=[state["epoch"]])
            state["average_from"] = average_from
    train_idx, val_idx = split(n_images, val_fraction, seed)
    train_set = SaliencyFolder(data_dirs, input_size, augment=True, seed=seed, indices=train_idx)
    val_set = SaliencyFolder(data_dirs, input_size, augment=False, indices=val_idx)
    steps = -(-len(train_set) // batch)
    bar = tqdm(total=max(0, epochs - state["epoch"]) * steps, desc="train", unit="batch", disable=not progress)
    bar.set_postfix_str(f"{count_parameters(model)} params")
    for epoch in range(state["epoch"] + 1, epochs + 1):
        t0 = time.perf_counter()
        train_set.set_epoch(epoch)
        order = torch.Generator().manual_seed(seed * 100003 + epoch)  # one shuffle per (seed, epoch)
        loader = torch.utils.data.DataLoader(train_set, batch_size=batch, shuffle=True, generator=order)
        model.train()
        total, seen = 0.0, 0
        for x, y in loader:
            loss = total_loss(model(x), y)
            opt.zero_grad(set_to_none=True)
            loss.backward()
            opt.step()
            total, seen = total + loss.item() * len(x), seen + len(x)
            bar.update(1)
            bar.set_postfix(epoch=epoch, loss=f"{total / seen:.3f}", val_iou=_fmt(state["history"]))
        metrics = {"epoch": epoch, "train_loss": total / max(seen, 1), **validate(model, val_set, batch)}
        if average_from is not None and epoch >= average_from:
            state["avg_model"] = _running_mean(state["avg_model"], model.state_dict(), len(state["avg_epochs"]))
            state["avg_epochs"].append(epoch)
            avg = _averaged(model, state["avg_model"], train_set, batch, seed, epoch)
            state["avg_model"] = avg.state_dict()
            metrics["avg_val_iou"] = validate(avg, val_set, batch)["val_iou"]
        metrics["seconds"] = time.perf_counter() - t0
        state["history"].append(metrics)
        score = metrics["val_iou"]
        if score is None or state["best_model"] is None or score > state["best_iou"]:  # no val set: the latest
            state.update(best_iou=score, best_epoch=epoch, best_model=copy.deepcopy(model.state_dict()))
        state["epoch"] = epoch
        bar.set_postfix(epoch=epoch, loss=f"{metrics['train_loss']:.3f}", val_iou=_fmt(state["history"]))
        _save(last_path(out_path), {"model": model.state_dict(), "optimizer": opt.state_dict(), "config": config,
                                    "model_config": model.config, **state})
    bar.close()
    weights = state["best_model"] if state["best_model"] is not None else model.state_dict()
    avg_iou = state["history"][-1].get("avg_val_iou") if state["history"] else None
    averaged = bool(state["avg_epochs"]) and (  # without a validation set the average is the better bet
        (avg_iou is None and state["best_iou"] is None)
        or (avg_iou is not None and state["best_iou"] is not None and avg_iou >= state["best_iou"]))
    if averaged:
        weights = state["avg_model"]
    final = {"model": weights, "averaged_epochs": list(state["avg_epochs"]) if averaged else None,
             "model_config": model.config, "config": config, "epoch": state["epoch"],
             "best_epoch": state["best_epoch"], "best_val_iou": state["best_iou"], "history": state["history"],
             "average_val_iou": avg_iou,
             "parameters": count_parameters(model)}
    _save(out_path, final)
    return final


def _running_mean(mean: dict | None, new: dict, count: int) -> dict:
    """Equal-weight mean of `count` earlier state dicts (`mean`) and `new`; integer buffers
    (BatchNorm's batch counter) are taken from `new`."""
    if mean is None:
        return copy.deepcopy(new)
    return {k: (mean[k] + (v - mean[k]) / (count + 1)) if v.is_floating_point() else v.clone()
            for k, v in new.items()}


def _averaged(model: BASNetLite, weights: dict, train_set: SaliencyFolder, batch: int, seed: int,
              epoch: int) -> BASNetLite:
    """A copy of `model` with `weights`, its BatchNorm statistics measured on BN_BATCHES training batches
    (averaged weights do not match any epoch's running statistics)."""
    avg = copy.deepcopy(model)
    avg.load_state_dict(weights)
    pick = torch.randperm(len(train_set), generator=torch.Generator().manual_seed(seed * 100003 + epoch + 50021))
    subset = torch.utils.data.Subset(train_set, pick[:BN_BATCHES * batch].tolist())
    torch.optim.swa_utils.update_bn(torch.utils.data.DataLoader(subset, batch_size=batch), avg)
    return avg.eval()


def _fmt(history: list[dict]) -> str:
    v = history[-1]["val_iou"] if history else None
    return "-" if v is None else f"{v:.3f}"


def _save(path: Path, obj: dict) -> None:
    # write then rename: an interrupted save must not destroy the checkpoint a resume needs
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + ".tmp")
    torch.save(obj, tmp)
    tmp.replace(path)
