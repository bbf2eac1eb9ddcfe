"""ONNX export of a BASNetLite checkpoint, for the torch-free runtime (backend.OnnxSaliencyMask).

The graph is what `predict` computes after `fuse()`, as the torch backend runs it: (1, 3, h, w)
RGB in [0, 1] at the network input size -> (1, 1, h, w) refined probability. Normalisation and
the coordinate channels are built inside `forward`, so they are in the graph and the runtime
feeds exactly what preprocess.to_batch gives. The metadata says which checkpoint it came from,
which the runtime checks against the .pt beside it.
"""
from __future__ import annotations

import json
import os
import warnings
from pathlib import Path

import numpy as np
import torch

from services.perception.saliency.backend import OnnxSaliencyMask, file_sha256
from services.perception.saliency.model import BASNetLite, load_model

OPSET = 17  # read by ONNX Runtime 1.11 on: older companion-computer builds too
CHECK_TOLERANCE = 1e-3


class _Predict(torch.nn.Module):
    """`predict` as a module: the trace then sees no side heads."""

    def __init__(self, model: BASNetLite):
        super().__init__()
        self.model = model

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return self.model.predict(x)


def export_model(model: BASNetLite, input_size: tuple[int, int], out: str | Path, metadata: dict[str, str]) -> Path:
    """Write the fused model's `predict` at input_size (w, h) to `out` with metadata; -> out."""
    import onnx
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    model = model.eval().fuse()
    w, h = input_size
    tmp = out.with_name(out.name + ".tmp")
    with warnings.catch_warnings():
        # the legacy TorchScript exporter on purpose: the dynamo one needs onnxscript, not a dependency
        warnings.simplefilter("ignore", DeprecationWarning)
        torch.onnx.export(_Predict(model), (torch.rand(1, 3, h, w),), str(tmp), dynamo=False,
                          opset_version=OPSET, input_names=["rgb"], output_names=["probability"])
    graph = onnx.load(str(tmp))
    meta = {"input_size": f"{w}x{h}", "coords": str(model.coords).lower(), "opset": str(OPSET),
            "input": "1x3xHxW RGB in [0, 1]", "output": "1x1xHxW probability", **metadata}
    for key, value in meta.items():
        graph.metadata_props.add(key=key, value=value)
    graph.producer_name, graph.doc_string = "skyservo saliency export", "BASNetLite Building-of-Concern saliency"
    onnx.save(graph, str(tmp))
    os.replace(tmp, out)  # a reader never sees half a file
    return out


def export(checkpoint: str | Path, out: str | Path | None = None) -> dict:
    """Export a checkpoint (default out: beside it, .onnx) and check the graph against torch on
    a random frame; -> {"out", "bytes", "max_abs_diff", "metadata"}."""
    checkpoint = Path(checkpoint)
    out = checkpoint.with_suffix(".onnx") if out is None else Path(out)
    if out.suffix != ".onnx":  # the runtime finds the export by that suffix
        raise ValueError(f"{out}: the export's name must end in .onnx")
    model, cfg = load_model(checkpoint)
    size = tuple(cfg["input_size"])
    export_model(model, size, out, {"source": checkpoint.name, "source_sha256": file_sha256(checkpoint),
                                    "model_config": json.dumps(model.config), "torch": torch.__version__})
    x = np.random.default_rng(0).random((1, 3, size[1], size[0]), dtype=np.float32)
    runtime = OnnxSaliencyMask(out)
    diff = float(np.abs(runtime._predict(x) - model.predict(torch.from_numpy(x))[0, 0].numpy()).max())
    if diff > CHECK_TOLERANCE:
        raise RuntimeError(f"{out}: ONNX Runtime differs from torch by {diff:.2g} (> {CHECK_TOLERANCE})")
    return {"out": str(out), "bytes": out.stat().st_size, "max_abs_diff": diff, "metadata": runtime.metadata}
