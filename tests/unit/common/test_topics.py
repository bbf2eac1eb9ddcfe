"""The one topic table: every row well formed, and the rights where a wrong one would fly a vehicle."""
import pytest

from common import keys, topics
from common.messages import MESSAGE_TYPES, Header


def putters(topic: str) -> set[str]:
    return set(topics.TOPICS[topic].put)


def test_every_row_has_its_own_key_a_message_type_a_producer_and_known_roles():
    assert len(topics.BY_KEY) == len(topics.TOPICS), "two topics on one key"
    for name, t in topics.TOPICS.items():
        assert not t.key.startswith(("/", keys.ROOT)) and "*" not in t.key, name
        assert t.type in set(MESSAGE_TYPES.values()) | {Header}, f"{name} carries no message type"
        assert t.put or t.serve, f"nobody may produce {name}"
        for verb in topics.VERBS:
            assert set(getattr(t, verb)) <= set(topics.ROLES), (name, verb)


def test_least_privilege_where_it_matters():
    assert putters("command") == {"control"}
    assert putters("setpoint") == {"vehicle_io"} and putters("vehicle_status") == {"vehicle_io"}
    assert putters("goal") == {"operator"} and putters("vehicle_request") == {"operator"}
    assert putters("launcher_event") == {"operator"}
    camera = {t for t in topics.TOPICS if topics.allowed("camera", "put", t)}
    assert camera == {"image", "camera_info", "clock"}
    for role in ("perception", "camera", "sim_bridge", "operator"):
        assert not topics.allowed(role, "put", "command") and not topics.allowed(role, "put", "setpoint"), role
    assert not any(topics.allowed(r, "serve", "goal") for r in topics.ROLES if r != "operator")
    assert topics.allowed("operator", "sub", "image") and not topics.allowed("operator", "put", "command")


def test_a_right_that_is_not_one_is_refused_not_read_off_the_row():
    # getattr on the row would find `key`, a string, and "control" is in "control/command"
    with pytest.raises(ValueError, match="unknown right"):
        topics.allowed("control", "key", "command")
