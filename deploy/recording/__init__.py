"""Flight recording, replay and live view: MCAP files and Foxglove (docs/recording.md).

The wire format stays ours: every Zenoh sample is stored as its msgpack payload, losslessly, so a
recording replays through the services unchanged. Beside it, Foxglove's own schemas (camera, mask,
flow, pose, GPS, buildings and path) make the file and the live view readable in Foxglove with no
plugin; both are made by one converter (views.py).
"""


class RecordingError(ValueError):
    """Not a readable recording: one line naming the file (exit 2)."""
