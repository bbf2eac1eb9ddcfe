"""`python -m deploy.recording.foxglove.layout`: writes deploy/recording/foxglove/skyservo.json, the Foxglove
layout for a recording or `skyservo view` (Layouts -> Import from file).

Made with foxglove-sdk's layout types, so it names the channels deploy/recording/views.py writes:
left, the camera with the mask and the flow arrows; right, the 3-D buildings and flown path
following the vehicle; below, the commands over time and the mode / failsafe states.
"""
from __future__ import annotations

import sys
from pathlib import Path

from foxglove import layouts as L

OUT = Path(__file__).with_name("skyservo.json")


def layout() -> L.Layout:
    camera = L.ImagePanel(title="camera, flow", config=L.ImageConfig(image_mode=L.ImageModeConfig(
        image_topic="/camera", annotations={"/camera/flow": L.ImageAnnotationSettings(visible=True)})))
    mask = L.ImagePanel(title="Building-of-Concern mask", config=L.ImageConfig(
        image_mode=L.ImageModeConfig(image_topic="/camera/mask")))
    scene = L.ThreeDeePanel(title="buildings and path", config=L.ThreeDeeConfig(
        follow_tf="base_link", topics={"/scene": L.BaseRendererSceneUpdateTopicSettings(visible=True)}))
    plot = L.PlotPanel(title="command", config=L.PlotConfig(paths=[
        L.PlotSeries(value=f"/command.{f}", label=f, timestamp_method="receiveTime")
        for f in ("vx", "vy", "vz", "yaw_rate")]))
    states = L.StateTransitionsPanel(title="modes", config=L.StateTransitionsConfig(paths=[
        L.StateTransitionsSeries(value=v, label=lbl, timestamp_method="receiveTime")
        for v, lbl in (("/command.mode", "control mode"), ("/status.failsafe", "vehicle_io failsafe"),
                       ("/status.link", "autopilot link"))]))
    top = L.SplitContainer(direction="row", items=[L.SplitItem(proportion=1, content=c) for c in (camera, mask, scene)])
    bottom = L.SplitContainer(direction="row", items=[L.SplitItem(proportion=2, content=plot),
                                                      L.SplitItem(proportion=1, content=states)])
    return L.Layout(content=L.SplitContainer(direction="column", items=[L.SplitItem(proportion=3, content=top),
                                                                        L.SplitItem(proportion=2, content=bottom)]))


def main() -> int:
    OUT.write_text(layout().to_json() + "\n")
    print(f"wrote {OUT}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
