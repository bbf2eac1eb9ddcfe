"""Control's commands do not depend on the machine: the same frames give the same commands, to the
last bit, at any memory alignment, with numpy's SIMD dispatch cut to its baseline and with another
OpenBLAS kernel. The CEM turns a last-bit difference in its loss into a different command (8.6e-4
m/s on one frame, when A's sums were float32 BLAS products and OpenBLAS picked its Haswell kernel
instead of SkylakeX), so nothing short of == is tested."""
import dataclasses
import hashlib
import os
import pickle
import platform
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from common.camera import Intrinsics
from common.geometry import body_frd_to_enu
from common.settings import PolicySettings
from services.control.interaction import interaction_matrix
from services.control.policy import Policy
from tests.helpers import obs, policy

ROOT = Path(__file__).resolve().parents[3]
INTR = Intrinsics.from_hfov(320, 240, 90.0)  # the default camera
DT = 0.1
CONFIGS = (PolicySettings(), policy(loss_over="mask"),
           policy(loss_over="balanced", lam=10.0),
           policy(method="flow_balance"), policy(method="radial_flow_balance"))


def frames(n: int = 8, seed: int = 21) -> list:
    """Observations of a soft building mask anywhere in the view, nearer than the rest, with noisy flow
    and failed matches; with and without a BoC distance and a measured yaw rate."""
    rng = np.random.default_rng(seed)
    x, y = INTR.normalized_grid()
    out = []
    for k in range(n):
        cx, cy, size = rng.uniform(-0.4, 0.4), rng.uniform(-0.3, 0.3), rng.uniform(0.4, 0.9)
        t = (1 - np.hypot(x - cx, y - cy) / size) / rng.uniform(0.02, 0.2)
        mask = (0.5 + 0.5 * t / np.sqrt(1 + t * t)).astype(np.float32)
        inv = np.where(mask > 0.5, 1 / rng.uniform(6, 40), 1 / rng.uniform(40, 150)).astype(np.float32)
        v = np.array([rng.uniform(0.5, 2), rng.uniform(-0.5, 0.5), rng.uniform(-0.3, 0.3)])
        yaw_rate, yaw = rng.uniform(-0.4, 0.4), rng.uniform(-3, 3)
        flow = interaction_matrix(INTR, inv, DT) @ np.array([*v, yaw_rate])
        flow = (flow + rng.normal(0, 0.3, flow.shape)).astype(np.float32)
        flow[:3, :5] = np.nan
        out.append(obs(mask, flow=flow, yaw_enu=yaw, track_id=None, velocity_enu=body_frd_to_enu(*v, yaw),
                       boc_distance_m=rng.uniform(6, 40) if k % 3 == 2 else None, last_command=np.array([*v, yaw_rate]),
                       flow_yaw_rate=yaw_rate if k % 2 else None, goal_enu=np.array([150.0, 20.0, 30.0])))
    return out


def commands(observations) -> list:
    """Each configuration's policy through the frames in turn (warm starts carried): every step's mode,
    command bits, flow-measured distance and loss."""
    out = []
    for cfg in CONFIGS:
        p = Policy(INTR, DT, cfg)
        for o in observations:
            d = p.step(o)
            out.append((d.mode, d.command.tobytes(), d.diagnostics.get("boc_distance_flow"), d.diagnostics.get("loss")))
    return out


def blas_fingerprint() -> str:
    """Which BLAS code ran: the bits of a float64 dot, a float32 matrix-vector and matrix product."""
    rng = np.random.default_rng(0)
    a, b = rng.standard_normal((2, 4099))
    M, v = rng.standard_normal((64, 257)).astype(np.float32), rng.standard_normal(257).astype(np.float32)
    return hashlib.sha1(np.array(a @ b).tobytes() + (M @ v).tobytes() + (M @ M.T).tobytes()).hexdigest()


def simd_found() -> list[str]:
    """numpy's dispatch targets above its baseline that this CPU has (and that are not disabled)."""
    return np.show_config(mode="dicts")["SIMD Extensions"].get("found", [])


@pytest.fixture(scope="module")
def flown():
    fr = frames()
    out = commands(fr)
    modes = [m for m, *_ in out]
    assert modes.count("avoid") >= 20 and any(d is not None for _, _, d, _ in out)  # the paths that sum images ran
    return fr, out


def shifted(a: np.ndarray, offset: int) -> np.ndarray:
    """A copy of a whose data starts offset bytes past a 64-byte boundary."""
    raw = np.empty(a.nbytes + 64 + offset, np.uint8)
    start = -raw.ctypes.data % 64 + offset
    out = raw[start:start + a.nbytes].view(a.dtype).reshape(a.shape)
    out[...] = a
    return out


# aligned to their item size, as every array numpy allocates, but not to 8, 16, 32 or 64 bytes
@pytest.mark.parametrize("offset", [4, 36])
def test_commands_are_bit_identical_at_any_memory_alignment(flown, offset):
    fr, ref = flown
    moved = [dataclasses.replace(o, mask=shifted(o.mask, offset), flow=shifted(o.flow, offset)) for o in fr]
    assert moved[0].flow.ctypes.data % 64 == offset
    assert commands(moved) == ref


@pytest.mark.parametrize("restriction", ["numpy_baseline_simd", "openblas_nehalem_kernels"])
def test_commands_are_bit_identical_on_other_cpu_code(flown, restriction, tmp_path):
    """The same frames in a process with numpy's SIMD dispatch cut to its baseline (as on a CPU without
    AVX2), or with OpenBLAS's Nehalem kernels instead of this CPU's; both must be set before numpy loads."""
    if restriction == "numpy_baseline_simd":
        if not simd_found():
            pytest.skip("this CPU has nothing above numpy's SIMD baseline")
        env = {"NPY_DISABLE_CPU_FEATURES": " ".join(simd_found())}
    else:
        if platform.machine().lower() not in ("x86_64", "amd64"):
            pytest.skip("OpenBLAS's Nehalem kernels are x86")
        env = {"OPENBLAS_CORETYPE": "Nehalem"}
    fr, ref = flown
    with open(tmp_path / "frames.pkl", "wb") as f:
        pickle.dump(fr, f)
    pythonpath = os.pathsep.join(p for p in (str(ROOT), os.environ.get("PYTHONPATH")) if p)
    subprocess.run([sys.executable, __file__, str(tmp_path)], check=True, timeout=120,
                   env={**os.environ, **env, "PYTHONPATH": pythonpath})
    with open(tmp_path / "commands.pkl", "rb") as f:
        child = pickle.load(f)
    if restriction == "numpy_baseline_simd":
        assert child["simd_found"] == []  # the restriction took
    elif child["blas"] == blas_fingerprint():
        pytest.skip("OPENBLAS_CORETYPE=Nehalem ran the same BLAS code as this CPU's default")
    assert child["commands"] == ref


if __name__ == "__main__":  # the subprocess of the test above: frames.pkl in, commands.pkl out
    folder = Path(sys.argv[1])
    with open(folder / "frames.pkl", "rb") as f:
        observations = pickle.load(f)
    with open(folder / "commands.pkl", "wb") as f:
        pickle.dump({"commands": commands(observations), "simd_found": simd_found(), "blas": blas_fingerprint()}, f)
