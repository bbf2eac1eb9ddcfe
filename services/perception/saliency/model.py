"""BASNetLite: BASNet's topology (Qin et al., CVPR 2019) scaled down to run in a 10 Hz loop.

Kept from BASNet: a residual (ResNet-like) encoder plus an extra stage, a dilated bridge,
a decoder with a skip connection per stage, deep supervision (a side output at the bridge
and at every decoder stage, each upsampled to the input size) and the residual refinement
module (RRM) that adds a correction to the coarse map. Changed for a CPU budget of
~15 ms per 160x120 frame: a stride-2 stem (the full-resolution encoder stage is what costs
most), one or two blocks per stage instead of ResNet-34's 3-6, channels `width` x
(1, 2, 4, 8, 8) instead of 64..512, two convolutions per decoder stage instead of three,
and the RRM at the last decoder stage's resolution (input / 2) with 8 channels: at the
input resolution it alone took 7 of 13 ms, at half of it 2 ms. Its output is upsampled like
every other output.

Added to BASNet: with `coords`, two input channels hold each pixel's column and row in
[-1, 1] (CoordConv, Liu et al. 2018). The BoC rule is about *where* a facade is: the building
under the image centre, below the horizon row by the corridor's height. A plain CNN can only
guess the position from the zero padding, and the held-out misses were mostly a neighbour of
the centre building taken for it.
"""
from __future__ import annotations

from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch import nn

from common.service import StartupError

# Fixed input normalisation inside the model, so every caller feeds plain RGB in [0, 1].
RGB_MEAN = (0.5, 0.5, 0.5)
RGB_STD = (0.25, 0.25, 0.25)


class ConvBN(nn.Module):
    """3x3 (or k x k) convolution + BatchNorm that can fold the BatchNorm into the convolution."""

    def __init__(self, cin: int, cout: int, k: int = 3, stride: int = 1, dilation: int = 1):
        super().__init__()
        self.conv = nn.Conv2d(cin, cout, k, stride, padding=dilation * (k // 2), dilation=dilation, bias=False)
        self.bn: nn.Module = nn.BatchNorm2d(cout)

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.bn(self.conv(x))

    @torch.no_grad()
    def fuse(self) -> None:
        """Fold the running BatchNorm statistics into the convolution (inference only)."""
        if not isinstance(self.bn, nn.BatchNorm2d):
            return
        bn, conv = self.bn, self.conv
        assert bn.running_var is not None and bn.running_mean is not None  # BatchNorm2d tracks its statistics here
        scale = bn.weight / torch.sqrt(bn.running_var + bn.eps)
        fused = nn.Conv2d(conv.in_channels, conv.out_channels, conv.kernel_size,  # type: ignore[arg-type]
                          conv.stride, conv.padding, conv.dilation, bias=True)  # type: ignore[arg-type]
        assert fused.bias is not None
        fused.weight.copy_(conv.weight * scale[:, None, None, None])
        fused.bias.copy_(bn.bias - bn.running_mean * scale)
        self.conv, self.bn = fused, nn.Identity()


class ConvBNReLU(ConvBN):
    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.bn(self.conv(x)))


class BasicBlock(nn.Module):
    """ResNet basic block; a 1x1 projection on the shortcut when the shape changes."""

    def __init__(self, cin: int, cout: int, stride: int = 1):
        super().__init__()
        self.a = ConvBNReLU(cin, cout, stride=stride)
        self.b = ConvBN(cout, cout)
        self.short = ConvBN(cin, cout, k=1, stride=stride) if (stride != 1 or cin != cout) else None

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        s = x if self.short is None else self.short(x)
        return F.relu(self.b(self.a(x)) + s)


def _resize(x: torch.Tensor, size) -> torch.Tensor:
    return F.interpolate(x, size=size, mode="bilinear", align_corners=False)


def _up_to(x: torch.Tensor, ref: torch.Tensor) -> torch.Tensor:
    # sizes are taken from the skip: odd sizes (15 -> 8 rows) do not upsample back exactly by 2
    return _resize(x, ref.shape[-2:])


class DecoderStage(nn.Sequential):
    def __init__(self, cin: int, cout: int):
        super().__init__(ConvBNReLU(cin, cout), ConvBNReLU(cout, cout))


class Refiner(nn.Module):
    """BASNet's residual refinement module: a small U-Net on the coarse logits whose output is
    added to them, so it only has to learn the correction (sharper edges, filled holes)."""

    def __init__(self, width: int = 8, levels: int = 4):
        super().__init__()
        self.inp = nn.Conv2d(1, width, 3, padding=1)
        self.enc = nn.ModuleList(ConvBNReLU(width, width) for _ in range(levels))
        self.mid = ConvBNReLU(width, width)
        self.dec = nn.ModuleList(ConvBNReLU(2 * width, width) for _ in range(levels))
        self.out = nn.Conv2d(width, 1, 3, padding=1)

    def forward(self, coarse: torch.Tensor) -> torch.Tensor:
        x = self.inp(coarse)
        skips = []
        for enc in self.enc:
            x = enc(x)
            skips.append(x)
            x = F.max_pool2d(x, 2, ceil_mode=True)
        x = self.mid(x)
        for dec, skip in zip(self.dec, reversed(skips), strict=False):
            x = dec(torch.cat([_up_to(x, skip), skip], 1))
        return coarse + self.out(x)


class BASNetLite(nn.Module):
    """Forward -> list of logits at the input size: [refined, coarse, sides of decoder stages 2..5,
    side of the bridge]; `predict` -> refined probabilities only (no side heads evaluated)."""

    def __init__(self, width: int = 8, refine_width: int = 8, refine_levels: int = 4,
                 blocks: tuple[int, ...] = (1, 1, 2, 2, 1), coords: bool = False):
        super().__init__()
        self.config: dict[str, Any] = {"width": width, "refine_width": refine_width, "refine_levels": refine_levels,
                       "blocks": tuple(blocks), "coords": bool(coords)}
        self.coords = bool(coords)
        self._coord_grids: dict = {}  # (h, w, dtype) -> (1, 2, h, w) column and row channels
        ch = [width * m for m in (1, 2, 4, 8, 8)]
        self.register_buffer("mean", torch.tensor(RGB_MEAN).view(1, 3, 1, 1), persistent=False)
        self.register_buffer("std", torch.tensor(RGB_STD).view(1, 3, 1, 1), persistent=False)
        self.mean: torch.Tensor
        self.std: torch.Tensor
        self.stem = ConvBNReLU(5 if coords else 3, ch[0], stride=2)
        stages, cin = [], ch[0]
        for i, (c, n) in enumerate(zip(ch, blocks, strict=False)):
            # stage 0 works at the stem's resolution, 1-3 halve with a strided block,
            # the extra stage 4 halves with a max-pool as BASNet's extra stages do
            first = BasicBlock(cin, c, stride=2 if i in (1, 2, 3) else 1)
            layers = ([nn.MaxPool2d(2, ceil_mode=True)] if i == 4 else []) + [first]
            layers += [BasicBlock(c, c) for _ in range(n - 1)]
            stages.append(nn.Sequential(*layers))
            cin = c
        self.encoder = nn.ModuleList(stages)
        # dilated bridge: a wider receptive field at the coarsest scale, where a facade spans the view
        self.bridge = nn.Sequential(*(ConvBNReLU(ch[4], ch[4], dilation=2) for _ in range(3)))
        outs = [ch[4], ch[3], ch[2], ch[1], ch[0]]  # decoder stage k outputs the next skip's width
        skips = ch[::-1]
        self.decoder = nn.ModuleList()
        cin = ch[4]
        for skip, cout in zip(skips, outs, strict=False):
            self.decoder.append(DecoderStage(cin + skip, cout))
            cin = cout
        self.side_bridge = nn.Conv2d(ch[4], 1, 3, padding=1)
        self.sides = nn.ModuleList(nn.Conv2d(c, 1, 3, padding=1) for c in outs)
        self.refiner = Refiner(refine_width, refine_levels)

    def _decode(self, x: torch.Tensor, with_sides: bool) -> tuple[torch.Tensor, list[torch.Tensor]]:
        """-> (coarse logits at the last decoder stage's resolution, i.e. input / 2; side logits at the
        input size, from the bridge up to decoder stage 2 -- empty unless with_sides)."""
        size = x.shape[-2:]
        h = self.stem(self._inputs(x))
        feats = []
        for stage in self.encoder:
            h = stage(h)
            feats.append(h)
        h = self.bridge(h)
        sides = [_resize(self.side_bridge(h), size)] if with_sides else []
        for k, (dec, skip) in enumerate(zip(self.decoder, reversed(feats), strict=False)):
            h = dec(torch.cat([_up_to(h, skip), skip], 1))
            if with_sides and k < len(self.decoder) - 1:
                sides.append(_resize(self.sides[k](h), size))
        return self.sides[-1](h), sides

    def _inputs(self, x: torch.Tensor) -> torch.Tensor:
        x = (x - self.mean) / self.std
        if not self.coords:
            return x
        n, _, h, w = x.shape
        key = (h, w, x.dtype)
        if key not in self._coord_grids:  # built once per input size, not per frame
            col = torch.linspace(-1 + 1 / w, 1 - 1 / w, w, dtype=x.dtype).view(1, 1, w).expand(1, h, w)
            row = torch.linspace(-1 + 1 / h, 1 - 1 / h, h, dtype=x.dtype).view(1, h, 1).expand(1, h, w)
            self._coord_grids[key] = torch.cat([col, row])[None]
        return torch.cat([x, self._coord_grids[key].expand(n, -1, -1, -1)], 1)

    def with_coords(self) -> BASNetLite:
        """A copy that also sees the coordinate channels and computes exactly what this one does
        (their stem weights start at zero): fine-tuning an RGB-only checkpoint into one with coords."""
        if self.coords:
            return self
        new = BASNetLite(**{**self.config, "coords": True})
        state = self.state_dict()
        w = state["stem.conv.weight"]
        state["stem.conv.weight"] = torch.cat([w, w.new_zeros(w.shape[0], 2, *w.shape[2:])], 1)
        new.load_state_dict(state)
        return new

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        coarse, sides = self._decode(x, with_sides=True)
        size = x.shape[-2:]
        return [_resize(self.refiner(coarse), size), _resize(coarse, size), *reversed(sides)]

    @torch.inference_mode()
    def predict(self, x: torch.Tensor) -> torch.Tensor:
        """(N, 3, H, W) RGB in [0, 1] -> (N, 1, H, W) Building-of-Concern probability. Call eval() first."""
        coarse, _ = self._decode(x, with_sides=False)
        return torch.sigmoid(_resize(self.refiner(coarse), x.shape[-2:]))

    def fuse(self) -> BASNetLite:
        """Fold every BatchNorm into its convolution; only for inference (eval mode)."""
        for m in self.modules():
            if isinstance(m, ConvBN):
                m.fuse()
        return self


def count_parameters(model: nn.Module) -> int:
    """Trainable parameters (what the size budget is about)."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def inference_ms(model: BASNetLite, size: tuple[int, int] = (160, 120), threads: int = 1, frames: int = 100,
                 warmup: int = 10) -> list[float]:
    """Per-frame wall times of `predict` on one (w, h) frame, for the latency budget."""
    import time
    old = torch.get_num_threads()
    torch.set_num_threads(threads)
    try:
        model.eval()
        x = torch.rand(1, 3, size[1], size[0])
        times = []
        for i in range(warmup + frames):
            t = time.perf_counter()
            model.predict(x)
            if i >= warmup:
                times.append((time.perf_counter() - t) * 1e3)
        return times
    finally:
        torch.set_num_threads(old)


class CheckpointError(StartupError):
    """A checkpoint that is missing or cannot be loaded into BASNetLite."""


def load_model(path: str | Path) -> tuple[BASNetLite, dict]:
    """-> (model in eval mode, config with input_size, width, ...) from a final or per-epoch checkpoint.

    Raises CheckpointError, naming the file, if it is missing or is not a checkpoint of this model."""
    path = Path(path)
    if not path.is_file():
        raise CheckpointError(f"{path}: no such checkpoint (train one with `skyservo saliency train`, "
                              "see models/README.md)")
    try:
        ck = torch.load(path, map_location="cpu", weights_only=False)
        mc = dict(ck["model_config"])
        mc["blocks"] = tuple(mc["blocks"])
        model = BASNetLite(**mc)
        model.load_state_dict(ck["model"])
        cfg = {**ck["config"], "model_config": mc, "input_size": tuple(ck["config"]["input_size"])}
    except Exception as e:  # truncated, another format, another network: all one answer for the user
        raise CheckpointError(f"{path}: not a usable saliency checkpoint ({type(e).__name__}: {e})") from e
    return model.eval(), cfg
