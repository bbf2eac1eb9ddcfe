"""The learned mask backend: the same call as masks.OracleMask, but from the image alone.

Two runtimes of one network: "onnx" (ONNX Runtime on the graph `skyservo saliency export` writes
beside the checkpoint; needs neither torch nor the simulator, so it is what a vehicle runs) and
"torch" (the checkpoint itself, as trained). This module imports torch only inside the torch one.
"""
from __future__ import annotations

import hashlib
import logging
from pathlib import Path

import cv2
import numpy as np

from common.messages import half
from common.service import StartupError
from services.perception.saliency import check_threads
from services.perception.saliency.preprocess import to_batch

RUNTIMES = ("onnx", "torch")
log = logging.getLogger(__name__)


class OnnxModelError(StartupError):
    """An exported model that is missing or cannot be run."""


def file_sha256(path: str | Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


class _LearnedMask:
    """Distance and track id are None: the network sees neither. The perception node gives the
    mask its identity from overlap along the optical flow (services/perception/track.py), and
    control estimates the distance from flow depth."""
    needs_truth = False
    source = "learned"
    size: tuple[int, int]  # network input (w, h)

    def _predict(self, batch: np.ndarray) -> np.ndarray:
        """(1, 3, h, w) RGB in [0, 1] -> (h, w) float32 probabilities at the network size."""
        raise NotImplementedError

    def probability(self, rgb: np.ndarray) -> np.ndarray:
        """(h, w, 3) uint8 RGB -> (h, w) float32 probabilities (resize in, network, resize out)."""
        p = self._predict(to_batch(rgb, self.size))
        return cv2.resize(p, (rgb.shape[1], rgb.shape[0]), interpolation=cv2.INTER_LINEAR)

    def __call__(self, rgb: np.ndarray, position_enu: np.ndarray, yaw_enu: float, labels: np.ndarray | None
                 ) -> tuple[np.ndarray, None, None]:
        return half(np.clip(self.probability(rgb), 0.0, 1.0)), None, None


class SaliencyMask(_LearnedMask):
    """BASNetLite from its torch checkpoint -> Building-of-Concern probability at the frame's size."""

    def __init__(self, model_path: str | Path, threads: int = 1, fuse: bool = True):
        import torch

        from services.perception.saliency.model import load_model
        # torch's thread count is per process: the perception service owns its process
        check_threads(threads)
        torch.set_num_threads(int(threads))
        self._torch = torch
        self.model, self.cfg = load_model(model_path)
        if fuse:
            self.model.fuse()  # same output to ~1e-6, one layer fewer per convolution
        self.size = tuple(self.cfg["input_size"])

    def _predict(self, batch: np.ndarray) -> np.ndarray:
        return self.model.predict(self._torch.from_numpy(batch))[0, 0].numpy()


class OnnxSaliencyMask(_LearnedMask):
    """The exported graph under ONNX Runtime, on the CPU, with `threads` threads and nothing else."""

    def __init__(self, model_path: str | Path, threads: int = 1):
        path = Path(model_path).with_suffix(".onnx")
        pt = path.with_suffix(".pt")
        if not path.is_file():
            how = "" if pt.is_file() else f"{pt} is missing too: train one with `skyservo saliency train`, then "
            raise OnnxModelError(f"{path}: no such ONNX model ({how}make it with "
                                 f"`skyservo saliency export --model {pt} --out {path}`, see models/README.md)")
        if int(threads) < 1:  # ONNX Runtime reads 0 as "every core", which the other services need
            raise ValueError(f"threads must be >= 1, not {threads}")
        import onnxruntime as ort
        opts = ort.SessionOptions()
        opts.intra_op_num_threads, opts.inter_op_num_threads = int(threads), 1
        opts.execution_mode = ort.ExecutionMode.ORT_SEQUENTIAL
        # spinning pool threads steal the shared cores, as OpenMP's do for torch (see __init__.py)
        opts.add_session_config_entry("session.intra_op.allow_spinning", "0")
        try:
            self.session = ort.InferenceSession(str(path), opts, providers=["CPUExecutionProvider"])
            self.metadata = dict(self.session.get_modelmeta().custom_metadata_map)
            w, h = (int(v) for v in self.metadata["input_size"].split("x"))
            inp = self.session.get_inputs()[0]
            if list(inp.shape) != [1, 3, h, w]:
                raise ValueError(f"input {inp.shape} is not the metadata's 1x3x{h}x{w}")
        except Exception as e:  # another file, an old export, a truncated one: one answer for the user
            raise OnnxModelError(f"{path}: not a usable ONNX saliency model ({type(e).__name__}: {e}); "
                                 f"export it again with `skyservo saliency export --model {pt} --out {path}`") from e
        self.path, self.size, self._input = path, (w, h), inp.name
        if pt.is_file() and file_sha256(pt) != self.metadata.get("source_sha256"):
            log.warning("%s is a stale export: it was made from another checkpoint than %s beside it; run "
                        "`skyservo saliency export --model %s --out %s`", path, pt, pt, path)

    def _predict(self, batch: np.ndarray) -> np.ndarray:
        return self.session.run(None, {self._input: batch})[0][0, 0]


def load_backend(model_path: str | Path, runtime: str = "onnx", threads: int = 1) -> _LearnedMask:
    """The learned mask for `runtime`. The path may name the checkpoint (.pt) or its export (.onnx):
    each runtime reads its own file of the pair."""
    if runtime == "onnx":
        return OnnxSaliencyMask(model_path, threads)
    if runtime == "torch":
        path = Path(model_path)
        return SaliencyMask(path.with_suffix(".pt") if path.suffix == ".onnx" else path, threads)
    raise ValueError(f"unknown saliency runtime {runtime!r} (choices: {', '.join(RUNTIMES)})")
