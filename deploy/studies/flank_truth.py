"""`python -m deploy.studies.flank_truth DIR [DIR ...]`: a recorded flight's flow depth and the wall
points the safety envelope laid from it, against the truth.

DIR is a flight folder written by `skyservo demo ... --out DIR` (flight.mcap, config.yaml, scene.yaml,
trajectory.csv). Control's inputs are rebuilt frame by frame as control builds them (services/
control/inputs.py, the views' instants) and put through a Policy and a SafetyEnvelope. The truth is
each pixel's depth along the level view's axis, ray-cast from the true pose (trajectory.csv at the
view's instant) onto the scene's boxes and the ground.

Reports, per column band 20 deg or more off the axis (the envelope's flank rule), how far the band's
own inverse depth lies from the truth of the same pixels in units of its modelled error, and of the
points the envelope laid, how many lie more than PHANTOM_M off any building ("phantoms") and how many
of those within NEAR_M of the vehicle, by rule (the BoC's distance or a band's own flow). Writes
flank_truth.json and .png into --out (default out/flank_truth).
"""
from __future__ import annotations

import json
import math
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import yaml
from tqdm import tqdm

from common import config
from common.camera import Intrinsics
from common.geometry import enu_to_geodetic
from common.messages import Attitude, CameraInfo, FlowField, Goal, GpsFix, Image, Mask, decode
from common.samples import History, attitude_at, gps_at
from deploy.args import Parser
from deploy.recording.reading import raw_messages
from services.control import envelope as env_mod
from services.control.inputs import POLICY_DT_S, flow_per_period, observation
from services.control.policy import Policy
from sim_bridge.scene import Scene, load_scene

PHANTOM_M = 1.5  # a wall point farther than this from every building is in free air
NEAR_M = 3.0  # within this of the vehicle, a phantom can start a retreat (control.envelope.near_wall_m)
TOPICS = {"mask": ("perception/mask", Mask), "flow": ("perception/flow", FlowField),
          "gps": ("sensors/gps", GpsFix), "attitude": ("sensors/attitude", Attitude),
          "info": ("sensors/camera/info", CameraInfo), "image": ("sensors/camera/image", Image)}


def level_view_truth(intr: Intrinsics, scene: Scene, position, yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """(inverse depth m^-1 along the level view's axis, 0 for the sky; kind 0 sky, 1 ground, 2 building)
    per pixel of a level camera at position (ENU) and heading yaw. A level pixel (x, y) looks along
    fwd + x right - y up, so the ray's parameter is the depth along the axis itself."""
    x, y = intr.normalized_grid()
    fwd, right = np.array([math.cos(yaw), math.sin(yaw)]), np.array([math.sin(yaw), -math.cos(yaw)])
    dx, dy, dz = fwd[0] + x * right[0], fwd[1] + x * right[1], -y
    p = np.asarray(position, dtype=np.float64)
    with np.errstate(divide="ignore"):
        t = np.where(y > 1e-6, p[2] / np.maximum(y, 1e-6), np.inf)  # the ground, z = 0
    kind = np.where(np.isfinite(t), 1, 0)
    for b in scene.buildings:
        c, s = math.cos(math.radians(b.yaw_deg)), math.sin(math.radians(b.yaw_deg))
        qx = c * (p[0] - b.center[0]) + s * (p[1] - b.center[1])
        qy = -s * (p[0] - b.center[0]) + c * (p[1] - b.center[1])
        ux, uy = c * dx + s * dy, -s * dx + c * dy
        with np.errstate(divide="ignore", invalid="ignore"):  # a ray parallel to a face: +-inf, fine
            ax, bx = (-b.size[0] / 2 - qx) / ux, (b.size[0] / 2 - qx) / ux
            ay, by = (-b.size[1] / 2 - qy) / uy, (b.size[1] / 2 - qy) / uy
        t0 = np.maximum(np.minimum(ax, bx), np.minimum(ay, by))
        t1 = np.minimum(np.maximum(ax, bx), np.maximum(ay, by))
        t0 = np.maximum(t0, 0.0)
        z = p[2] + t0 * dz
        hit = (t0 <= t1) & (t1 > 0) & (z >= 0) & (z <= b.size[2]) & (t0 < t)
        t, kind = np.where(hit, t0, t), np.where(hit, 2, kind)
    return np.where(np.isfinite(t), 1.0 / np.maximum(t, 1e-3), 0.0), kind


def _messages(path: Path) -> dict[str, dict[int, object]]:
    by: dict[str, dict[int, object]] = {}
    for name, (key, cls) in TOPICS.items():
        by[name] = {}
        for r in raw_messages(path, [key]):
            m = decode(r.payload, cls)
            by[name][m.header.seq] = m
    return by


def _history(msgs) -> History:
    h = History(10**6)
    for m in sorted(msgs, key=lambda m: m.header.stamp_ns):
        h.add(m)
    return h


def study(folder: Path) -> dict:
    cfg = yaml.safe_load((folder / "config.yaml").read_text())
    scene = load_scene(folder / "scene.yaml")
    by = _messages(folder / "flight.mcap")
    info = next(iter(by["info"].values()))
    intr = Intrinsics(info.width, info.height, info.fx, info.fy, info.cx, info.cy)
    policy = Policy(intr, POLICY_DT_S, config.section("control.policy", cfg["control"]["policy"], "config"))
    envelope = env_mod.SafetyEnvelope(config.section("control.envelope", cfg["control"]["envelope"], "config"),
                                      intr, decel=float(cfg["airframe"]["brake_decel_mps2"]),
                                      response_s=float(cfg["airframe"]["response_s"]), hold_s=0.3)
    laid: list[tuple[np.ndarray, np.ndarray]] = []
    add = envelope.walls.add

    def spy(t, points, at_range=None):
        laid.append((np.asarray(points), np.ones(len(points), bool) if at_range is None else np.asarray(at_range)))
        add(t, points, at_range)
    envelope.walls.add = spy  # type: ignore[method-assign]  # the study's own window on the envelope
    o = scene.origin
    lat, lon, alt = enu_to_geodetic(scene.goal.position, o.lat, o.lon, o.alt)
    goal = Goal(lat_deg=lat, lon_deg=lon, alt_amsl=alt, radius_m=scene.goal.radius)
    gps_h, att_h = _history(by["gps"].values()), _history(by["attitude"].values())
    truth = np.loadtxt(folder / "trajectory.csv", delimiter=",", skiprows=1)
    first = by["image"][min(by["image"])]
    period = float(cfg["timing"]["frame_period_s"])
    position_max_s, attitude_max_s = float(cfg["timing"]["position_stale_s"]), float(cfg["timing"]["stale_s"])

    def sim_time(ns: int) -> float:  # frame k shows at sim time k * period (the sim's cadence)
        return (ns - first.shown_ns) * 1e-9 + first.header.seq * period
    bands, points, origin = [], [], None
    for seq in tqdm(sorted(by["mask"]), desc=folder.name, unit="frame"):
        mask, flow, img = by["mask"][seq], by["flow"].get(seq), by["image"].get(seq)
        if flow is None or img is None:
            continue
        # a flow recorded before it carried its exposure: the image's, as perception now passes it on
        flow = replace(flow, exposure_ns=flow.exposure_ns or img.exposure_ns)
        view = flow.shown_ns
        g, a = gps_h.at(view), att_h.at(view)
        if g is None or a is None:
            continue
        gps, att = gps_at(g, view, position_max_s), attitude_at(a, view, attitude_max_s)  # control's limits
        origin = origin or (gps.lat_deg, gps.lon_deg)
        fpx, fyaw = flow_per_period(flow, att_h, POLICY_DT_S, (intr.h, intr.w))
        obs = observation(mask, fpx, fyaw, gps, att, goal, origin, None, flow_dt_s=flow.dt_s)
        d = policy.step(obs)
        inv, sig = d.diagnostics.get("inv_depth"), d.diagnostics.get("inv_sigma")
        laid.clear()
        envelope.see(obs.time_s, obs.position_enu, obs.yaw_enu, obs.mask, d.diagnostics.get("boc"), True, inv, sig)
        k = int(np.argmin(np.abs(truth[:, 0] - sim_time(view))))
        p_true, yaw_true = truth[k, 1:4], float(truth[k, 4])
        speed = float(np.hypot(*obs.velocity_enu[:2]))
        if inv is not None and sig is not None:
            rho_t, kind = level_view_truth(intr, scene, p_true, yaw_true)
            for i, (lo, hi) in enumerate(envelope.bands):
                if abs(envelope.band_tan[i]) < env_mod.BAND_EDGE_TAN:
                    continue
                used = (obs.mask[:, lo:hi] >= 0.5) & np.isfinite(inv[:, lo:hi])
                if used.sum() < env_mod.MIN_BAND_PIXELS:
                    continue
                rho, err = float(np.median(inv[:, lo:hi][used])), float(np.median(sig[:, lo:hi][used]))
                truth_rho = float(np.median(rho_t[:, lo:hi][used]))
                bands.append((i, speed, (rho - truth_rho) / max(err, 1e-9),
                              float((kind[:, lo:hi][used] == 2).mean())))
        # each point laid, placed by the true pose as the estimated pose placed it
        pe, ye = np.asarray(obs.position_enu)[:2], obs.yaw_enu
        f_e, r_e = np.array([math.cos(ye), math.sin(ye)]), np.array([math.sin(ye), -math.cos(ye)])
        f_t, r_t = np.array([math.cos(yaw_true), math.sin(yaw_true)]), np.array([math.sin(yaw_true),
                                                                                 -math.cos(yaw_true)])
        for pts, ranged in laid:
            rel = pts - pe
            z, x = rel @ f_e, rel @ r_e
            q = p_true[:2] + z[:, None] * f_t + x[:, None] * r_t
            q3 = np.column_stack([q, np.full(len(q), p_true[2])])
            off = np.min([b.distance(q3) for b in scene.buildings], axis=0) if scene.buildings else \
                np.full(len(q), np.inf)
            points.extend((seq, float(np.hypot(z[j], x[j])), float(off[j]), bool(ranged[j])) for j in range(len(q)))
    b, pt = np.array(bands).reshape(-1, 4), np.array(points, dtype=float).reshape(-1, 4)
    phantom, near = pt[:, 2] > PHANTOM_M, pt[:, 1] < NEAR_M
    out = {"flight": str(folder), "frames": len(by["mask"]), "band_rows": len(b),
           "band_error_sigmas": {"median_abs": _q(np.abs(b[:, 2]), 50), "p90_abs": _q(np.abs(b[:, 2]), 90)},
           "band_pixels_on_buildings": _q(b[:, 3], 50),
           "points": {}}
    for name, rule in (("boc_distance", 1.0), ("band_flow", 0.0)):
        s = pt[:, 3] == rule
        out["points"][name] = {"laid": int(s.sum()), "phantom": int((phantom & s).sum()),
                               "phantom_within_near": int((phantom & near & s).sum())}
    out["_bands"], out["_points"] = b, pt
    return out


def _q(x: np.ndarray, q: float) -> float | None:
    return round(float(np.percentile(x, q)), 2) if len(x) else None


def plot(results: list[dict], path: Path) -> None:
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(1, 2, figsize=(11, 4))
    for r in results:
        b = r["_bands"]
        ax[0].hist(np.clip(b[:, 2], -15, 15), bins=60, histtype="step", label=Path(r["flight"]).name)
        pt = r["_points"]
        s = pt[:, 3] == 0.0
        ax[1].scatter(pt[s, 1], pt[s, 2], s=3, label=Path(r["flight"]).name)
    ax[0].set_xlabel("flank band: (flow - truth) / modelled error")
    ax[0].set_ylabel("band frames")
    ax[1].axhline(PHANTOM_M, color="k", lw=0.5)
    ax[1].axvline(NEAR_M, color="k", lw=0.5)
    ax[1].set_xlabel("band point's range from the vehicle when laid, m")
    ax[1].set_ylabel("its distance from any building, m")
    ax[1].set_xlim(0, 20)
    for a in ax:
        a.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=90)


def main(argv=None) -> int:
    ap = Parser(prog="python -m deploy.studies.flank_truth", description=__doc__.split("\n\n")[0])
    ap.add_argument("flights", nargs="+", type=Path, help="flight folders of `skyservo demo ... --out DIR`")
    ap.add_argument("--out", type=Path, default=Path("out/flank_truth"))
    a = ap.parse_args(argv)
    results = [study(f) for f in a.flights]
    a.out.mkdir(parents=True, exist_ok=True)
    plot(results, a.out / "flank_truth.png")
    public = [{k: v for k, v in r.items() if not k.startswith("_")} for r in results]
    (a.out / "flank_truth.json").write_text(json.dumps(public, indent=2))
    for r in public:
        print(json.dumps(r))
    print(f"wrote {a.out}/flank_truth.json and .png")
    return 0


if __name__ == "__main__":
    sys.exit(main())
