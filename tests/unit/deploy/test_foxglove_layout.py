"""The Foxglove layout we ship is the one its script makes, and shows only channels the views write."""
import json
import re

from deploy.recording.foxglove.layout import OUT, layout
from deploy.recording.views import CHANNELS


def test_the_shipped_layout_is_generated_and_names_only_our_channels():
    shipped = OUT.read_text()
    assert json.loads(shipped) == json.loads(layout().to_json()), "run python -m deploy.recording.foxglove.layout"
    topics = {t.split(".")[0] for t in re.findall(r'"(/[a-z/_]+(?:\.[a-z_]+)?)"', shipped)}
    assert topics and topics <= set(CHANNELS), topics - set(CHANNELS)
    assert {"/camera", "/camera/mask", "/camera/flow", "/scene", "/command", "/status"} <= topics
