"""The learned Building-of-Concern saliency: loss, network, data, training, evaluation, backend.

Small on purpose (one tiny dataset and one tiny training shared by the tests, torch on one
thread): the point is behaviour that can break, not accuracy.
"""
import copy
import json
import math
import time
from pathlib import Path

import cv2
import numpy as np
import pytest
import torch

from common.camera import Intrinsics
from common.config import DEFAULTS
from deploy.saliency.dataset import SaliencyFolder, augment, make_dataset, random_look, relight, rotate
from deploy.saliency.evaluate import evaluate
from deploy.saliency.export import export
from deploy.saliency.loss import hybrid_loss, ssim, total_loss
from deploy.saliency.train import last_path, train
from services.perception.boc import boc_mask, box_distance, building_of_concern
from services.perception.saliency.backend import SaliencyMask
from services.perception.saliency.model import BASNetLite, count_parameters, load_model
from sim_bridge.camera import Camera
from sim_bridge.scene import load_scene
from sim_bridge.world import World

torch.set_num_threads(1)
SIZE = (160, 120)       # rendered frames (w, h)
INPUT = (80, 60)        # network input in these tests: a quarter of the pixels, same topology
N_FRAMES = 12
SCENES = Path(__file__).resolve().parents[2] / "scenes"


def square(h=60, w=80, top=10, left=14, side=20) -> np.ndarray:
    m = np.zeros((h, w), np.float32)
    m[top:top + side, left:left + side] = 1.0
    return m


@pytest.fixture(scope="module")
def data_dir(tmp_path_factory):
    out = tmp_path_factory.mktemp("saliency_data")
    make_dataset(out, N_FRAMES, seed=0, size=SIZE, progress=False)
    return out


@pytest.fixture(scope="module")
def trained(data_dir, tmp_path_factory):
    out = tmp_path_factory.mktemp("saliency_model") / "model.pt"
    final = train(data_dir, out, epochs=2, batch=4, seed=0, input_size=INPUT, threads=1, progress=False)
    export(out)  # the perception service runs the ONNX export beside it by default
    return out, final


# ------------------------------------------------------------------ loss

def test_hybrid_loss_is_zero_for_a_perfect_prediction_and_large_for_a_wrong_one():
    g = torch.from_numpy(square())[None, None]
    perfect = torch.where(g > 0, 30.0, -30.0)
    assert float(total_loss([perfect] * 3, g)) < 1e-3
    assert float(hybrid_loss(-perfect, g)) > 2.0
    half_right = perfect.clone()
    half_right[..., :, 24:] = -30.0  # the right part of the square missed
    assert 1e-2 < float(hybrid_loss(half_right, g)) < float(hybrid_loss(-perfect, g))


def test_empty_ground_truth_costs_nothing_when_predicted_empty_and_much_when_not():
    g = torch.zeros(1, 1, 60, 80)
    assert float(hybrid_loss(torch.full_like(g, -30.0), g)) < 1e-3
    assert float(hybrid_loss(torch.full_like(g, 30.0), g)) > 1.0


def test_ssim_is_one_for_identical_maps_and_lower_otherwise():
    a = torch.rand(2, 1, 40, 50)
    assert torch.allclose(ssim(a, a), torch.ones(2), atol=1e-5)
    assert float(ssim(a, torch.rand(2, 1, 40, 50)).max()) < 0.5


# ------------------------------------------------------------------ model

def test_model_outputs_every_supervised_map_at_input_size_and_predicts_probabilities():
    model = BASNetLite()
    assert 200_000 <= count_parameters(model) <= 1_500_000
    x = torch.rand(2, 3, 120, 160)
    outs = model.train()(x)
    assert len(outs) == 7  # refined, coarse, 4 decoder sides, bridge side
    assert all(o.shape == (2, 1, 120, 160) for o in outs)
    p = model.eval().predict(x)
    assert p.shape == (2, 1, 120, 160) and float(p.min()) >= 0.0 and float(p.max()) <= 1.0
    assert torch.allclose(p, torch.sigmoid(model(x)[0]), atol=1e-6)  # predict is the refined output


def test_fusing_batchnorm_keeps_the_prediction():
    torch.manual_seed(1)
    model = BASNetLite()
    model.train()(torch.rand(4, 3, 60, 80))  # non-trivial running statistics
    model.eval()
    x = torch.rand(1, 3, 60, 80)
    before = model.predict(x)
    assert torch.allclose(model.fuse().predict(x), before, atol=1e-5)


def test_coordinate_channels_let_the_network_tell_the_centre_from_the_edge():
    torch.manual_seed(2)
    plain = BASNetLite().eval()
    flat = torch.full((1, 3, 60, 80), 0.5)  # one colour: only the coordinates vary across the image
    coords = plain.with_coords().eval()
    assert coords.config["coords"] and coords.stem.conv.in_channels == 5
    x = torch.rand(2, 3, 60, 80)
    assert torch.allclose(coords.predict(x), plain.predict(x), atol=1e-6)  # zero weights: the same network
    with torch.no_grad():
        coords.stem.conv.weight[:, 3:] = torch.randn_like(coords.stem.conv.weight[:, 3:])
    assert float((coords.predict(flat) - plain.predict(flat)).abs().max()) > 1e-3  # the coordinates count
    assert torch.allclose(copy.deepcopy(coords).fuse().predict(x), coords.predict(x), atol=1e-5)


def test_fine_tuning_with_coords_keeps_the_rgb_weights_and_reloads(trained, data_dir, tmp_path):
    out, final = trained
    ft = train(data_dir, tmp_path / "c.pt", epochs=1, batch=4, lr=0.0, seed=0, input_size=INPUT, threads=1,
               progress=False, init=out, coords=True)
    assert ft["model_config"]["coords"] and ft["config"]["coords"]
    assert torch.equal(ft["model"]["stem.conv.weight"][:, :3], final["model"]["stem.conv.weight"])
    model, cfg = load_model(tmp_path / "c.pt")
    assert model.coords and model.stem.conv.in_channels == 5
    with pytest.raises(ValueError, match="coords"):  # resuming it as an RGB-only run is another run
        train(data_dir, tmp_path / "c.pt", epochs=2, batch=4, lr=0.0, seed=0, input_size=INPUT, threads=1,
              progress=False, init=out, resume=True)


# ------------------------------------------------------------------ dataset

def test_dataset_has_duts_layout_an_empty_share_and_rule_labels(data_dir):
    meta = json.loads((data_dir / "meta.json").read_text())
    images = sorted(p.stem for p in (data_dir / "images").glob("*.png"))
    masks = sorted(p.stem for p in (data_dir / "masks").glob("*.png"))
    assert images == masks == [f"{k:06d}" for k in range(N_FRAMES)]
    assert meta["n"] == N_FRAMES and len(meta["frames"]) == N_FRAMES and meta["seed"] == 0
    empty = [not f["has_boc"] for f in meta["frames"]]
    assert 0.2 <= np.mean(empty) <= 0.4
    for f in meta["frames"]:
        m = cv2.imread(str(data_dir / "masks" / f"{f['stem']}.png"), cv2.IMREAD_GRAYSCALE)
        assert m.shape == (SIZE[1], SIZE[0]) and set(np.unique(m)) <= {0, 255}
        assert bool(m.any()) == f["has_boc"]

    # the label of a frame with a BoC, recomputed from its pose with the rule itself
    f = next(f for f in meta["frames"] if f["has_boc"])
    scene = load_scene(data_dir / "scenes" / f"{f['scene']}.yaml")
    world_seed = next(s["world_seed"] for s in meta["scenes"] if s["name"] == f["scene"])
    boxes = np.array([[*b.center, *b.size, math.radians(b.yaw_deg)] for b in scene.buildings])
    pc = DEFAULTS["perception"]
    pos, yaw = np.array(f["position_enu"]), f["yaw_enu_rad"]
    idx, _ = building_of_concern(pos, yaw, boxes, pc["corridor_half_width_m"], pc["corridor_half_height_m"],
                                 pc["corridor_range_m"])
    assert scene.clearance(pos) > 0.5
    with World(scene, seed=world_seed) as world:
        _, _, labels = Camera(Intrinsics.from_hfov(SIZE[0], SIZE[1], 90.0)).render(world, pos, yaw)
    saved = cv2.imread(str(data_dir / "masks" / f"{f['stem']}.png"), cv2.IMREAD_GRAYSCALE)
    # the BoC's pixels, plus those of buildings alongside (flanks), and nothing else
    flanks = [i for i in range(len(boxes)) if i != idx and box_distance(pos, boxes[i]) < pc["flank_m"]]
    assert idx is not None and np.array_equal(saved, boc_mask(labels, idx) | np.isin(labels, np.array(flanks) + 1)
                                              .astype(np.uint8) * 255)


def test_rotation_moves_the_mask_with_the_image():
    m = square()
    img = np.dstack([m * 255.0] * 3)
    r_img, r_mask = rotate(img, m, 10.0)
    bright = r_img[..., 0] > 127.5
    assert np.mean(bright != (r_mask > 0.5)) < 0.003  # at most the odd edge pixel
    assert np.mean((r_mask > 0.5) != (m > 0.5)) > 0.01  # and it did rotate


@pytest.mark.parametrize("seed", range(6))
def test_augmentations_keep_image_and_mask_aligned(seed):
    m = square()
    img = np.dstack([m * 200.0 + 30.0] * 3)
    a_img, a_mask = augment(img, m, np.random.default_rng(seed))
    grey = a_img.mean(axis=2)
    bright = grey > (grey.max() + grey.min()) / 2

    def centroid(b):
        ys, xs = np.nonzero(b)
        return np.array([ys.mean(), xs.mean()])

    assert np.linalg.norm(centroid(bright) - centroid(a_mask > 0.5)) < 1.5


def test_augmentation_is_deterministic_for_a_seed_and_epoch(data_dir):
    a = SaliencyFolder(data_dir, INPUT, augment=True, seed=3)
    b = SaliencyFolder(data_dir, INPUT, augment=True, seed=3)
    xa, ya = a[1]
    xb, yb = b[1]
    assert xa.shape == (3, INPUT[1], INPUT[0]) and ya.shape == (1, INPUT[1], INPUT[0])
    assert torch.equal(xa, xb) and torch.equal(ya, yb)
    assert not torch.equal(SaliencyFolder(data_dir, INPUT, augment=True, seed=4)[1][0], xa)
    b.set_epoch(1)
    assert not torch.equal(b[1][0], xa)


def test_folder_reads_real_images_as_jpg_with_png_masks(tmp_path):
    (tmp_path / "images").mkdir()
    (tmp_path / "masks").mkdir()
    cv2.imwrite(str(tmp_path / "images" / "shot.jpg"), np.full((300, 400, 3), 128, np.uint8))
    cv2.imwrite(str(tmp_path / "masks" / "shot.png"), (square(300, 400, 50, 70, 100) * 255).astype(np.uint8))
    x, y = SaliencyFolder(tmp_path, INPUT)[0]
    assert x.shape == (3, 60, 80) and y.shape == (1, 60, 80)
    assert abs(float(x.mean()) - 128 / 255) < 0.02 and abs(float(y.sum()) - 20 * 20) < 2
    (tmp_path / "images" / "other.png").write_bytes(b"")
    with pytest.raises(FileNotFoundError, match="other.png"):
        SaliencyFolder(tmp_path, INPUT)


def test_relight_paints_the_ground_in_the_looks_colour_and_leaves_buildings_grey():
    intr = Intrinsics.from_hfov(80, 60, 90.0)
    rgb = np.full((60, 80, 3), 128, np.uint8)
    depth = np.full((60, 80), 10.0, np.float32)  # no sky: every pixel is ground or building
    ground = np.zeros((60, 80), bool)
    ground[30:] = True
    look = {**random_look(np.random.default_rng(0)), "ground_tint": np.array([200, 40, 40], np.float32),
            "ground_mix": 1.0}
    out = relight(rgb, depth, 400.0, intr, np.random.default_rng(1), ground=ground, look=look).astype(float)
    r_g = out[..., 0] / np.maximum(out[..., 1], 1)
    assert r_g[30:].min() > 3.0  # the ground took the tint
    assert 0.8 < r_g[:30].min() and r_g[:30].max() < 1.25  # buildings only the frame-wide exposure


def test_a_scene_look_changes_the_shading_not_the_geometry():
    scene = load_scene(SCENES / "head_on.yaml")
    intr = Intrinsics.from_hfov(*SIZE, 90.0)
    pose = (np.array(scene.start.position, float), scene.start.yaw_rad)
    with World(scene, seed=0) as world:
        a = Camera(intr).render(world, *pose)
        # a sun behind the camera lights the facade it faces, which the default sun leaves in shade
        b = Camera(intr, light={**random_look(np.random.default_rng(5))["light"],
                                "lightDirection": [-1.0, 0.2, 0.5]}).render(world, *pose)
    building = a[2] > 0
    assert building.any()
    assert np.abs(a[0][building].astype(int) - b[0][building]).mean() > 5  # another sun on the facades
    assert np.array_equal(a[1], b[1]) and np.array_equal(a[2], b[2])


# ------------------------------------------------------------------ training

def test_training_checkpoints_resumes_exactly_and_reloads(trained, data_dir, tmp_path):
    out, final = trained
    last = torch.load(last_path(out), weights_only=False)
    assert last["epoch"] == 2 and [h["epoch"] for h in last["history"]] == [1, 2]
    assert final["model_config"]["width"] == 8 and final["config"]["input_size"] == list(INPUT)

    # resume from a copy of the 2-epoch run, against a run straight through 3 epochs
    resumed = tmp_path / "resumed.pt"
    last_path(resumed).write_bytes(last_path(out).read_bytes())
    r = train(data_dir, resumed, epochs=3, batch=4, seed=0, input_size=INPUT, threads=1, resume=True,
              progress=False)
    assert [h["epoch"] for h in r["history"]] == [1, 2, 3]
    assert r["history"][:2] == last["history"]
    straight = tmp_path / "straight.pt"
    train(data_dir, straight, epochs=3, batch=4, seed=0, input_size=INPUT, threads=1, progress=False)
    a = torch.load(last_path(resumed), weights_only=False)["model"]
    b = torch.load(last_path(straight), weights_only=False)["model"]
    assert all(torch.equal(a[k], b[k]) for k in a)

    with pytest.raises(ValueError, match="width"):
        train(data_dir, resumed, epochs=4, batch=4, seed=0, input_size=INPUT, width=16, threads=1, resume=True,
              progress=False)

    model, cfg = load_model(out)
    assert cfg["input_size"] == INPUT
    ref = BASNetLite(**final["model_config"])
    ref.load_state_dict(final["model"])
    x = torch.rand(1, 3, INPUT[1], INPUT[0])
    assert torch.equal(model.predict(x), ref.eval().predict(x))


# ------------------------------------------------------------------ evaluation and backend

def test_fine_tuning_starts_from_the_given_weights_and_reads_several_folders(trained, data_dir, tmp_path):
    out, final = trained
    # lr 0: Adam moves nothing, so the result holds exactly the weights it started from
    ft = train([data_dir, data_dir], tmp_path / "ft.pt", epochs=1, batch=4, lr=0.0, seed=0, input_size=INPUT,
               threads=1, progress=False, init=out)
    assert ft["config"]["n_images"] == 2 * N_FRAMES and ft["config"]["init"] == str(out)
    names = [n for n, _ in BASNetLite(**final["model_config"]).named_parameters()]
    assert all(torch.equal(ft["model"][n], final["model"][n]) for n in names)
    moved = train(data_dir, tmp_path / "moved.pt", epochs=1, batch=4, lr=1e-3, seed=0, input_size=INPUT,
                  threads=1, progress=False, init=out)
    assert not all(torch.equal(moved["model"][n], final["model"][n]) for n in names)
    with pytest.raises(ValueError, match="input"):
        train(data_dir, tmp_path / "bad.pt", epochs=1, batch=4, input_size=SIZE, threads=1, progress=False, init=out)


def test_weight_averaging_is_the_mean_of_the_epochs_and_can_start_at_a_resume(data_dir, tmp_path):
    kw = dict(batch=4, seed=0, input_size=INPUT, threads=1, progress=False)
    one = train(data_dir, tmp_path / "a.pt", epochs=3, average_from=2, **kw)
    hist = one["history"]
    assert "avg_val_iou" not in hist[0] and all("avg_val_iou" in h for h in hist[1:])
    assert one["average_val_iou"] == hist[-1]["avg_val_iou"]
    ck = torch.load(last_path(tmp_path / "a.pt"), weights_only=False)
    assert ck["avg_epochs"] == [2, 3]
    # the mean of epoch 2's and epoch 3's weights: epoch 2's from a run stopped there
    train(data_dir, tmp_path / "b.pt", epochs=2, **kw)
    w2 = torch.load(last_path(tmp_path / "b.pt"), weights_only=False)["model"]
    name = "decoder.0.0.conv.weight"
    assert torch.allclose(ck["avg_model"][name], (w2[name] + ck["model"][name]) / 2, atol=1e-6)
    # switched on when resuming that run: the same average, the same choice
    resumed = train(data_dir, tmp_path / "b.pt", epochs=3, resume=True, average_from=2, **kw)
    assert resumed["averaged_epochs"] == one["averaged_epochs"]
    assert all(torch.equal(resumed["model"][k], one["model"][k]) for k in one["model"])
    # BatchNorm statistics measured again on training batches, not the mean of the epochs' statistics
    bn = "decoder.0.0.bn.running_var"
    assert not torch.allclose(ck["avg_model"][bn], (w2[bn] + ck["model"][bn]) / 2, rtol=1e-3)
    with pytest.raises(ValueError, match="average"):  # the run averages from 2: no other start, no stop
        train(data_dir, tmp_path / "a.pt", epochs=4, resume=True, average_from=3, **kw)
    train(data_dir, tmp_path / "c.pt", epochs=2, **kw)
    with pytest.raises(ValueError, match="needs its weights"):  # epoch 1's weights are gone at epoch 2
        train(data_dir, tmp_path / "c.pt", epochs=3, resume=True, average_from=1, **kw)


def test_without_a_validation_set_the_average_is_kept(data_dir, tmp_path):
    res = train(data_dir, tmp_path / "n.pt", epochs=2, batch=4, seed=0, input_size=INPUT, threads=1,
                progress=False, val_fraction=0.0, average_from=1)
    ck = torch.load(last_path(tmp_path / "n.pt"), weights_only=False)
    assert res["averaged_epochs"] == [1, 2] and res["best_val_iou"] is None
    assert all(torch.equal(res["model"][k], ck["avg_model"][k]) for k in res["model"])
    assert not torch.equal(res["model"]["stem.conv.weight"], ck["model"]["stem.conv.weight"])


def test_evaluate_writes_metrics_and_examples(trained, tmp_path):
    res = evaluate(["scenes/head_on.yaml"], 4, trained[0], tmp_path, seed=0, threads=1, progress=False)
    saved = json.loads((tmp_path / "saliency.json").read_text())
    for key in ("iou_mean", "f_beta_max", "mae", "empty_frame_accuracy", "ms_per_frame_p50", "frames", "threads"):
        assert key in saved
    assert saved == json.loads(json.dumps(res))
    assert saved["frames"] == 4 and saved["threads"] == 1
    assert saved["frames_with_boc"] + saved["frames_without_boc"] == 4
    assert 0.0 <= saved["mae"] <= 1.0 and saved["ms_per_frame_p50"] > 0
    assert cv2.imread(str(tmp_path / "examples.png")) is not None


def test_saliency_mask_backend_gives_a_full_size_float16_probability(trained):
    masker = SaliencyMask(trained[0], threads=1)
    assert masker.needs_truth is False and masker.source == "learned"
    rgb = np.random.default_rng(0).integers(0, 256, (240, 320, 3), dtype=np.uint8)
    mask, distance, track = masker(rgb, np.zeros(3), 0.0, None)
    assert mask.shape == (240, 320) and mask.dtype == np.float16
    assert float(mask.min()) >= 0.0 and float(mask.max()) <= 1.0
    assert distance is None and track is None
    assert np.allclose(mask, masker.probability(rgb), atol=1e-3)


def test_perception_service_publishes_learned_masks_without_truth(trained, tmp_path):
    """The whole stack with `perception.mask_backend: learned`: every frame gets a float16 mask
    from the network (source 'learned'), and the flight needs none of the sim's truth: the sim
    publishes none (sim.truth auto) and answers no scene query."""
    import zenoh

    from common import keys
    from common.messages import Mask
    from deploy.stack.launcher import Stack
    from tests.helpers import Tap, stack_config
    scene_path = SCENES / "empty.yaml"
    cfg = stack_config("lockstep")
    cfg["perception"].update(mask_backend="learned", model_path=str(trained[0]))
    with Stack(cfg, scene_path, tmp_path) as stack:
        masks = Tap(stack.session, cfg["vehicle"], "mask", Mask)
        truth = stack.session.declare_subscriber(f"{keys.ROOT}/{cfg['vehicle']}/sim_bridge/truth/**",
                                                 zenoh.handlers.FifoChannel(64))
        result = stack.fly(load_scene(scene_path), on_done_timeout_s=240)
        stats = stack.stats()
        got = [m for _, m in masks.poll()]
        assert truth.handler.try_recv() is None, "the sim published ground truth in learned mode"
        assert not list(stack.session.get(stack.key("scene"), timeout=1.0)), "the scene query was answered"
    frames = result["steps"] // 2
    assert len(got) >= frames - 1 and all(m.source == "learned" and m.data.dtype == np.float16 for m in got)
    assert got[0].data.shape == (240, 320) and got[0].boc_distance_m is None
    counters = stats["perception"]["counters"]
    assert counters["frames"] >= frames - 1 and "rejected.truth_missing" not in counters


def test_cli_dataset_and_eval(trained, tmp_path, capsys):
    from deploy.cli.skyservo import main
    assert main(["saliency", "dataset", "--n", "5", "--seed", "3", "--out", str(tmp_path / "d")]) == 0
    assert len(list((tmp_path / "d" / "images").glob("*.png"))) == 5
    assert main(["saliency", "eval", "--scenes", str(SCENES / "head_on.yaml"), "--frames", "4", "--model",
                 str(trained[0]), "--out", str(tmp_path / "e")]) == 0
    res = json.loads((tmp_path / "e" / "saliency.json").read_text())
    assert res["frames"] == 4 and res["threads"] == 1 and '"iou_mean"' in capsys.readouterr().out
    assert main(["saliency", "speed", "--models", str(trained[0]), str(trained[0]), "--rounds", "1",
                 "--frames", "3"]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if "p50" in ln]
    assert len(lines) == 2 and lines[0].endswith("x1.00") and str(trained[0]) in lines[1]


def test_perception_refuses_a_missing_or_corrupt_checkpoint_without_a_traceback(tmp_path):
    import subprocess
    import sys

    from deploy.stack.launcher import free_port
    ep = f"tcp/127.0.0.1:{free_port()}"
    root = Path(__file__).resolve().parents[2]
    router = subprocess.Popen([sys.executable, "-m", "deploy.stack.router", "--listen", ep], cwd=root,
                              stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    corrupt = tmp_path / "corrupt.pt"
    corrupt.write_bytes(b"\x80\x02 not a checkpoint")
    try:
        time.sleep(1.5)
        for path, says in ((tmp_path / "missing.pt", "no such checkpoint"),
                           (corrupt, "not a usable saliency checkpoint")):
            run = subprocess.run([sys.executable, "-m", "services.perception", "--router", ep,
                                  "--set", "perception.mask_backend=learned", "--set", f"perception.model_path={path}",
                                  "--set", "perception.inference=torch"],
                                 cwd=root, capture_output=True, text=True, timeout=120)
            assert run.returncode != 0
            assert says in run.stderr and str(path) in run.stderr
            assert "Traceback" not in run.stderr
    finally:
        router.terminate()
        router.wait(10)
