"""The ONNX export of the saliency network and its torch-free runtime (perception.inference: onnx)."""
import json
import logging
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch

from common.camera import Intrinsics
from common.config import DEFAULTS
from deploy.saliency.dataset import HFOV_DEG, sample_pose
from deploy.saliency.export import OPSET
from services.perception.saliency.backend import OnnxModelError, file_sha256, load_backend
from services.perception.saliency.model import BASNetLite, load_model
from sim_bridge.camera import Camera
from sim_bridge.scene import load_scene
from sim_bridge.world import World

torch.set_num_threads(1)
ROOT = Path(__file__).resolve().parents[2]
MODEL = ROOT / "models" / "boc_saliency.pt"
SCENES = ("urban_01", "campus_01", "head_on", "urban_03", "campus_06")
FRAMES_PER_SCENE = 10
FRESH_INPUT = (80, 60)


@pytest.fixture(scope="module")
def frames() -> list[np.ndarray]:
    """50 camera frames of public scenes, at poses a flight toward the goal passes through."""
    cam = DEFAULTS["camera"]
    camera = Camera(Intrinsics.from_hfov(int(cam["width"]), int(cam["height"]), HFOV_DEG))
    rng, out = np.random.default_rng(5), []
    for name in SCENES:
        scene = load_scene(ROOT / "scenes" / f"{name}.yaml")
        with World(scene, seed=0) as world:
            poses = []
            while len(poses) < FRAMES_PER_SCENE:
                pose = sample_pose(scene, rng)
                if pose is not None:
                    poses.append(pose)
            out += [camera.render(world, *pose)[0] for pose in poses]
    return out


def test_shipped_onnx_is_an_export_of_the_shipped_checkpoint():
    meta = load_backend(MODEL, "onnx").metadata
    _, cfg = load_model(MODEL)
    assert meta["source_sha256"] == file_sha256(MODEL), "stale: run `skyservo saliency export`"
    assert meta["input_size"] == "{}x{}".format(*cfg["input_size"]) and meta["opset"] == str(OPSET)
    assert meta["coords"] == str(cfg["model_config"]["coords"]).lower()


def test_shipped_onnx_and_checkpoint_agree_on_rendered_frames(frames):
    runtimes = {r: load_backend(MODEL, r, threads=1) for r in ("torch", "onnx")}
    assert runtimes["onnx"].size == runtimes["torch"].size
    worst, same, pixels = 0.0, 0, 0
    for rgb in frames:
        p_torch, p_onnx = (runtimes[r].probability(rgb) for r in ("torch", "onnx"))
        assert p_onnx.shape == rgb.shape[:2] and p_onnx.dtype == np.float32
        worst = max(worst, float(np.abs(p_torch - p_onnx).max()))
        same += int(((p_torch >= 0.5) == (p_onnx >= 0.5)).sum())
        pixels += p_torch.size
    assert len(frames) == 50 and worst <= 1e-3 and same / pixels >= 0.999
    mask, distance, track = runtimes["onnx"](frames[0], np.zeros(3), 0.0, None)
    assert mask.dtype == np.float16 and mask.shape == (240, 320) and distance is None and track is None
    assert 0.0 <= float(mask.min()) and float(mask.max()) <= 1.0
    assert runtimes["onnx"].needs_truth is False and runtimes["onnx"].source == "learned"


NO_TORCH = """
import importlib.abc, sys
BLOCKED = ("torch", "pybullet", "matplotlib", "tqdm", "sim_bridge", "deploy")
def blocked(name):
    return any(name == b or name.startswith(b + ".") for b in BLOCKED)
class Refuse(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if blocked(name):
            raise ModuleNotFoundError(f"imported {name}")
sys.meta_path.insert(0, Refuse())
import numpy as np
from services.perception.saliency.backend import load_backend
masker = load_backend(sys.argv[1], "onnx", threads=1)
mask, _, _ = masker(np.full((240, 320, 3), 128, np.uint8), np.zeros(3), 0.0, None)
assert mask.shape == (240, 320), mask.shape
print(sorted(n for n in sys.modules if blocked(n)))
"""


def test_onnx_runtime_imports_neither_torch_nor_the_simulator():
    run = subprocess.run([sys.executable, "-c", NO_TORCH, str(MODEL)], cwd=ROOT, capture_output=True, text=True,
                         timeout=120)
    assert run.returncode == 0, run.stderr
    assert run.stdout.strip() == "[]"


def test_unknown_runtime_missing_and_corrupt_exports_say_what_to_do(tmp_path):
    with pytest.raises(ValueError, match="'tensorrt'.*onnx, torch"):
        load_backend(MODEL, "tensorrt")
    with pytest.raises(OnnxModelError, match="no such ONNX model.*skyservo saliency export"):
        load_backend(tmp_path / "missing.pt", "onnx")
    (tmp_path / "corrupt.onnx").write_bytes(b"not a graph")
    with pytest.raises(OnnxModelError, match="corrupt.onnx: not a usable ONNX.*skyservo saliency export"):
        load_backend(tmp_path / "corrupt.pt", "onnx")
    with pytest.raises(ValueError, match="threads"):
        load_backend(MODEL, "onnx", threads=0)


def _fresh_checkpoint(path: Path, seed: int) -> None:
    torch.manual_seed(seed)
    model = BASNetLite(width=4, coords=True).eval()
    for m in model.modules():  # non-trivial statistics, so that folding them is exercised
        if isinstance(m, torch.nn.BatchNorm2d):
            m.running_mean.uniform_(-0.2, 0.2)
            m.running_var.uniform_(0.5, 2.0)
    torch.save({"model": model.state_dict(), "model_config": model.config,
                "config": {"input_size": list(FRESH_INPUT)}}, path)


def test_export_of_a_fresh_network_round_trips_and_a_stale_one_is_reported(tmp_path, caplog, capsys):
    from deploy.cli.skyservo import main
    pt = tmp_path / "fresh.pt"
    _fresh_checkpoint(pt, seed=1)
    assert main(["saliency", "export", "--model", str(pt)]) == 0
    assert "max |onnx - torch|" in capsys.readouterr().out
    assert json.loads(load_backend(pt, "onnx").metadata["model_config"])["width"] == 4
    rgb = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    onnx_rt, torch_rt = load_backend(pt.with_suffix(".onnx"), "onnx"), load_backend(pt, "torch")
    assert onnx_rt.size == FRESH_INPUT
    assert float(np.abs(onnx_rt.probability(rgb) - torch_rt.probability(rgb)).max()) <= 1e-4
    assert main(["saliency", "speed", "--models", str(pt), "--runtimes", "torch", "onnx", "--rounds", "1",
                 "--frames", "2"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "p50" in ln]
    assert len(lines) == 2 and "(torch)" in lines[0] and lines[0].endswith("x1.00") and "(onnx)" in lines[1]
    assert not any("stale" in r.message for r in caplog.records)
    _fresh_checkpoint(pt, seed=2)  # retrained, not exported again
    with caplog.at_level(logging.WARNING, logger="services.perception.saliency.backend"):
        load_backend(pt, "onnx")
    assert any("stale export" in r.getMessage() for r in caplog.records)
