"""BASNet's hybrid loss: BCE (pixel) + (1 - SSIM) (patch) + IoU (map), summed over all outputs.

BCE pulls every pixel, SSIM weighs the structure near the boundary where the local
statistics change, IoU weighs the whole map so that a small building counts as much as a
facade filling the view. SSIM uses an 11 x 11 Gaussian window, sigma 1.5, C1 = 0.01^2,
C2 = 0.03^2 (maps in [0, 1]).
"""
from __future__ import annotations

import functools

import torch
import torch.nn.functional as F

WINDOW = 11
SIGMA = 1.5
C1 = 0.01 ** 2
C2 = 0.03 ** 2
# Smoothing of the IoU ratio, in pixels. Without it an empty ground truth (at least 20 % of our
# frames: no building in the corridor) gives 1 - 0/(sum p) -> loss 1 for *any* prediction, even an
# all-zero one, and 0/0 for an exact empty prediction: the term would push nothing and reward
# nothing. With (I + 1) / (U + 1) an empty/empty pair costs 0, a false positive of S pixels costs
# S / (S + 1) (a few stray pixels are already penalised almost fully), and for real masks of
# hundreds to thousands of pixels the +1 changes the ratio by well under 1 %.
IOU_SMOOTH = 1.0


@functools.lru_cache(maxsize=8)
def _kernel(device: str, dtype: torch.dtype) -> torch.Tensor:
    x = torch.arange(WINDOW, dtype=torch.float64) - WINDOW // 2
    g = torch.exp(-x ** 2 / (2 * SIGMA ** 2))
    return (g / g.sum()).to(device=device, dtype=dtype)


def _blur(x: torch.Tensor) -> torch.Tensor:
    """Gaussian window mean of every channel. Separable and depthwise: the 11 x 11 single-channel
    convolution's backward pass took 70 % of a training step on the CPU, this one a tenth of it.
    Reflect padding: pixels at the frame border (where facades are cut off) count like any other."""
    c = x.shape[1]
    g = _kernel(str(x.device), x.dtype)
    x = F.pad(x, [WINDOW // 2] * 4, mode="reflect")
    x = F.conv2d(x, g.view(1, 1, 1, WINDOW).expand(c, 1, 1, WINDOW), groups=c)
    return F.conv2d(x, g.view(1, 1, WINDOW, 1).expand(c, 1, WINDOW, 1), groups=c)


def ssim(p: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """Mean SSIM per image of (N, 1, H, W) maps in [0, 1] -> (N,)."""
    mp, mg, pp, gg, pg = _blur(torch.cat([p, g, p * p, g * g, p * g], 1)).split(1, dim=1)  # one pass for all five
    vp, vg, cov = pp - mp * mp, gg - mg * mg, pg - mp * mg
    s = ((2 * mp * mg + C1) * (2 * cov + C2)) / ((mp * mp + mg * mg + C1) * (vp + vg + C2))
    return s.flatten(1).mean(1)


def iou_loss(p: torch.Tensor, g: torch.Tensor) -> torch.Tensor:
    """Soft IoU loss per image (N,), smoothed so that an empty ground truth is learnable."""
    inter = (p * g).flatten(1).sum(1)
    union = p.flatten(1).sum(1) + g.flatten(1).sum(1) - inter
    return 1.0 - (inter + IOU_SMOOTH) / (union + IOU_SMOOTH)


def hybrid_loss(logits: torch.Tensor, target: torch.Tensor) -> torch.Tensor:
    """BCE + (1 - SSIM) + IoU of one output, averaged over the batch."""
    p = torch.sigmoid(logits)
    bce = F.binary_cross_entropy_with_logits(logits, target)  # on logits: stable where sigmoid saturates
    return bce + (1.0 - ssim(p, target)).mean() + iou_loss(p, target).mean()


def total_loss(outputs: list[torch.Tensor], target: torch.Tensor) -> torch.Tensor:
    """Sum of the hybrid loss over the refined, coarse and every side output (deep supervision)."""
    return sum(hybrid_loss(o, target) for o in outputs)
