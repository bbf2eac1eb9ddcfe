"""result.json's envelope summary: this episode's counts on a stack reused across episodes."""
from deploy.stack.launcher import envelope_summary


def test_a_reused_stacks_counters_count_this_episode_only():
    before = {"counters": {"mode.retreat": 40, "envelope.wall": 7, "envelope.unseen": 3, "overload_ms": 900}}
    after = {"counters": {"mode.retreat": 52, "mode.hold": 5, "envelope.wall": 7, "envelope.unseen": 9,
                          "envelope.overload": 5, "overload_ms": 1250, "mode.goal": 300}}
    s = envelope_summary(after, before)
    assert s == {"overload_s": 1.25, "hold_commands": 5, "retreat_commands": 12, "turn_commands": 0,
                 "cuts": {"overload": 5, "unseen": 6}}
    assert envelope_summary({})["cuts"] == {} and envelope_summary({})["overload_s"] == 0.0
