"""A signal handler that wakes a waiting loop must not take the lock the loop may be holding."""
import threading

from common.service import set_from_signal


def test_set_from_signal_does_not_wait_for_a_lock_the_interrupted_thread_holds():
    ev = threading.Event()
    with ev._cond:  # where a signal can land: inside ev.wait(), its lock held by this very thread
        set_from_signal(ev)  # ev.set() here would wait for this thread's own lock forever
        assert not ev.is_set()
    assert ev.wait(2.0)
