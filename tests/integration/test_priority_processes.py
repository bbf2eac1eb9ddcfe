"""The scheduling settings in real processes: a stack's router and services run every thread at the
policy, nice value, cores and cgroup quota asked for (read back from /proc of each thread), the sim
would not, and a process that may not take them refuses in one line."""
import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from common.scheduling import CGROUP_CPU
from deploy.stack.launcher import Stack
from tests.helpers import stack_config

ROOT = Path(__file__).resolve().parents[2]
# root without CAP_SYS_NICE: as refused as an unprivileged user, and still able to read a clone in a
# folder only root may enter (another uid could not import the project from a mktemp clone)
NOBODY = ["setpriv", "--bounding-set", "-sys_nice", "--inh-caps", "-sys_nice"]
root_only = pytest.mark.skipif(os.geteuid() != 0, reason="raising priority needs root here")


def threads(pid: int) -> dict[int, tuple]:
    """(policy, real-time priority, nice, cores) of every thread of pid."""
    return {tid: (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority,
                  os.getpriority(os.PRIO_PROCESS, tid), frozenset(os.sched_getaffinity(tid)))
            for tid in map(int, os.listdir(f"/proc/{pid}/task"))}


def cpu_group(pid: int) -> str:
    line = next(ln for ln in Path(f"/proc/{pid}/cgroup").read_text().splitlines() if ln.split(":")[1] == "cpu")
    return line.split(":", 2)[2]


@root_only
@pytest.mark.skipif(not os.access(CGROUP_CPU, os.W_OK), reason="no writable cgroup v1 cpu controller")
def test_a_stack_runs_its_router_and_services_at_the_setting_in_a_quota_of_its_own(tmp_path):
    cfg = stack_config("lockstep")
    cfg["scheduling"].update(nice=-5, policy="rr", rt_priority=2, cpus=0.5)
    first = min(os.sched_getaffinity(0))
    with Stack(cfg, ROOT / "scenes" / "empty.yaml", tmp_path, services=("control",), restart=None) as stack:
        group = stack.cfg["scheduling"]["cpu_group"]
        assert group == f"skyservo-{cfg['vehicle']}-{os.getpid()}"
        for name in ("router", "control"):
            pid = stack.procs[name].pid
            seen = threads(pid)
            assert len(seen) > 3, name  # Zenoh's threads are there: they were started after it, or given it
            assert set(seen.values()) == {(os.SCHED_RR, 2, -5, frozenset({first}))}, (name, seen)
            assert cpu_group(pid) == f"/{group}", name
        assert (CGROUP_CPU / group / "cpu.cfs_quota_us").read_text().strip() == "50000"
        assert (CGROUP_CPU / group / "cpu.rt_runtime_us").read_text().strip() == "500000"
    assert not (CGROUP_CPU / group).exists()  # the stack's own, gone with it
    assert os.sched_getscheduler(0) == os.SCHED_OTHER and os.sched_getaffinity(0) != {first}  # the launcher's own


@root_only
@pytest.mark.skipif(shutil.which("setpriv") is None, reason="no setpriv to drop CAP_SYS_NICE")
@pytest.mark.parametrize("argv,says", [
    (["services.control", "--set", "scheduling.nice=-5"],
     "control: cannot start: scheduling.nice -5: not permitted (needs root or CAP_SYS_NICE; a systemd unit: "
     "Nice=-5); run it so, or set scheduling.nice: 0"),
    (["deploy.stack.router", "--set", "scheduling.policy=fifo"],
     "router: cannot start: scheduling.policy fifo at rt_priority 1: not permitted"),
])
def test_a_process_that_may_not_take_it_refuses_in_one_line(argv, says, tmp_path):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("SKYSERVO", "ZENOH"))} | {"PYTHONPATH": str(ROOT)}
    p = subprocess.run([*NOBODY, sys.executable, "-m", *argv], cwd=tmp_path, env=env, capture_output=True, text=True,
                       timeout=60)
    assert p.returncode == 2 and p.stderr.count("\n") == 1 and p.stderr.startswith(says), p.stderr
