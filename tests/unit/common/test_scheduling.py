"""The scheduling settings' plan: which cores, quota and priorities a role takes (the real processes:
tests/integration/test_priority_processes.py)."""
import pytest

from common import config, scheduling


def sched(*sets: str) -> dict:
    return config.load(None, [f"scheduling.{s}" for s in sets], env={})["scheduling"]


def test_the_defaults_change_nothing_and_the_sim_is_no_role():
    p = scheduling.plan(sched(), "control", "uav1", {0, 1})
    assert p == scheduling.Plan(None, None, 1, None, None, None) and scheduling.describe(p) == "as started"
    assert scheduling.plan(sched("nice=-5"), "sim_bridge", "uav1", {0, 1}) is None
    with pytest.raises(config.ConfigError, match="scheduling.roles"):
        sched("roles=[control, sim_bridge]")  # the sim is the world: it cannot be given the priority
    assert scheduling.plan(sched("nice=-5", "roles=[router]"), "control", "uav1", {0, 1}) is None


def test_whole_cores_pin_and_a_fraction_adds_a_quota_of_its_own_group():
    allowed = {2, 3, 5}
    one = scheduling.plan(sched("cpus=1", "policy=rr", "rt_priority=3"), "router", "uav1", allowed)
    assert (one.cores, one.quota, one.policy, one.rt_priority) == ((2,), None, "rr", 3)
    half = scheduling.plan(sched("cpus=0.5"), "perception", "uav1", allowed)
    assert (half.cores, half.quota, half.group) == ((2,), 0.5, "skyservo-uav1")
    named = scheduling.plan(sched("cpus=1.5", "cpu_group=mine"), "vehicle_io", "uav1", allowed)
    assert (named.cores, named.quota, named.group) == ((2, 3), 1.5, "mine")
    assert scheduling.describe(named) == "cores 2,3, quota 1.5 core in cgroup mine"


def test_more_cores_than_the_process_may_use_is_refused_in_one_line():
    with pytest.raises(scheduling.Refused) as e:
        scheduling.plan(sched("cpus=3"), "control", "uav1", {0, 1})
    assert str(e.value) == ("scheduling.cpus 3: more than the 2 cores this process may use (0,1); set at most 2, "
                            "or 0 for all")


def test_quota_and_real_time_runtime():
    assert scheduling.quota_us(0.5, 100_000) == 50_000
    assert scheduling.quota_us(0.001, 100_000) == 1000  # the kernel's least
    assert scheduling.rt_runtime_us(0.5, 1, 1_000_000) == 500_000
    assert scheduling.rt_runtime_us(1.5, 2, 1_000_000) == 750_000  # per core, over both


@pytest.mark.parametrize("argv,says", [
    (["latency", "--scene", "scenes/empty.yaml", "--cpus", "-1"], "--cpus -1: expected 0 (every core) up to the"),
    (["bench", "--scenes", "scenes/empty.yaml", "--cpus", "1", "--jobs", "2"],
     "--cpus 1 with --jobs 2: the stacks would share those cores; give --jobs 1"),
])
def test_the_cpus_option_refuses_before_anything_starts(argv, says, capsys):
    from deploy.cli.skyservo import main
    assert main([*argv, "--out", "/nonexistent/never-written"]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and says in err, err
