"""`skyservo health`'s verdict on a service that answered (deploy/stack/mission.py): a main loop that has
not turned, or an input that has not become a frame, for longer than STALL_S is a stall."""
from deploy.stack.mission import STALL_S, stalled


def test_a_service_that_answers_and_keeps_up_is_healthy():
    assert stalled({"frames": 591, "health.loop_age_ms": 20, "health.input_wait_ms": 0}) is None
    assert stalled({}) is None  # a service of an older build: answering is all it can show


def test_a_stuck_main_loop_is_a_stall_though_the_service_answers():
    why = stalled({"health.loop_age_ms": int(STALL_S * 1e3) + 1, "health.input_wait_ms": 0})
    assert why and "main loop" in why


def test_an_input_without_its_frame_is_a_stall():
    why = stalled({"frames": 12, "health.loop_age_ms": 5, "health.input_wait_ms": int(STALL_S * 1e3) + 1})
    assert why and "waited" in why and "12 frames" in why
    assert stalled({"health.input_wait_ms": int(STALL_S * 1e3) - 1}) is None
