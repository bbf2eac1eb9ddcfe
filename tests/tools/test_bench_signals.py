"""`skyservo bench` stops on SIGINT and SIGTERM: the flight under way is abandoned, every stack stops,
the runs so far are reported as interrupted, and the exit code is 128 + the signal, within seconds."""
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[2]
EXIT_BOUND_S = 20.0  # generous: the stop itself takes a few seconds (Stack.stop waits up to 5 s per child)


def group_members(pgid: int) -> list[str]:
    """Live (not zombie) processes in process group `pgid`, as 'pid cmdline'."""
    out = []
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            stat = (d / "stat").read_text()
            fields = stat[stat.rindex(")") + 2:].split()  # after "pid (comm) ": state ppid pgrp ...
            if int(fields[2]) == pgid and fields[0] != "Z":
                cmd = (d / "cmdline").read_bytes().replace(b"\0", b" ").decode(errors="replace")
                out.append(f"{d.name} {cmd}")
        except (OSError, ValueError, IndexError):
            continue
    return out


def start_bench(out: Path) -> subprocess.Popen:
    log = open(out.parent / "bench.log", "w")
    return subprocess.Popen([sys.executable, "-m", "deploy.cli", "bench", "--scenes", "scenes/head_on.yaml",
                             "scenes/default.yaml", "--methods", "fsvs", "--jobs", "1", "--out", str(out)],
                            cwd=ROOT, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def wait_for_flight(proc: subprocess.Popen, out: Path, timeout_s: float = 60.0) -> None:
    """Until the first episode has flown a second (the sim logs its start in the stack's log folder)."""
    log = out / "_stacks" / "job0" / "logs" / "sim_bridge.log"
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        assert proc.poll() is None, (out.parent / "bench.log").read_text()
        if log.exists() and "episode start" in log.read_text(errors="replace"):
            time.sleep(1.0)
            return
        time.sleep(0.1)
    pytest.fail(f"no flight under way within {timeout_s:.0f} s")


@pytest.mark.parametrize("sig, to_group, twice, code", [
    (signal.SIGINT, True, False, 130),    # Ctrl-C in a terminal: the whole foreground group hears it
    (signal.SIGTERM, False, False, 143),  # kill PID: only the bench hears it, its stacks rely on it
    (signal.SIGINT, False, True, 130),    # Ctrl-C again and again: children killed, still 130
], ids=["sigint_group", "sigterm_bench", "sigint_twice"])
def test_bench_stops_on_signal(tmp_path, sig, to_group, twice, code):
    out = tmp_path / "bench"
    proc = start_bench(out)
    pgid = proc.pid  # start_new_session: the bench leads its own group, every child inherits it
    try:
        wait_for_flight(proc, out)
        t0 = time.monotonic()
        if to_group:
            os.killpg(pgid, sig)
        else:
            proc.send_signal(sig)
        deadline = t0 + EXIT_BOUND_S
        while twice and proc.poll() is None and time.monotonic() < deadline:
            time.sleep(0.1)  # a user hammering Ctrl-C: while stopping, and in the last moments before the exit
            try:
                proc.send_signal(sig)
            except ProcessLookupError:
                break
        try:
            rc = proc.wait(timeout=max(0.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:
            pytest.fail(f"bench still running {EXIT_BOUND_S:.0f} s after {sig.name}")
        took = time.monotonic() - t0
        log = (tmp_path / "bench.log").read_text(errors="replace")
        print(f"{sig.name}: exit {rc} after {took:.2f} s")
        assert rc == code, log
        deadline = time.monotonic() + 2.0  # an exiting child may still be tearing down
        while group_members(pgid) and time.monotonic() < deadline:
            time.sleep(0.1)
        assert not group_members(pgid), group_members(pgid)
        res = json.loads((out / "results.json").read_text())
        intr = res["interrupted"]
        assert intr["signal"] == sig.name and intr["planned"] == 2 and intr["finished"] + len(intr["abandoned"]) + \
            len(intr["not_started"]) == 2
        assert {"scene": "head_on", "method": "fsvs"} in intr["abandoned"]  # interrupted mid-flight, not judged
        assert len(res["runs"]) == intr["finished"] and res["summary"]["fsvs"]["total"] == intr["finished"]
        report = (out / "report.md").read_text()
        assert f"Interrupted by {sig.name}" in report and "| head_on | abandoned |" in report
        assert f"bench interrupted by {sig.name}" in log
    finally:
        try:
            os.killpg(pgid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        proc.wait()
