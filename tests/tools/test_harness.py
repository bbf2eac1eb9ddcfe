"""The measurement harness: every tool's command line reads back into its run() keywords and the
recorded command parses back into the same settings; ABBA order; medians and ratios; usage errors
as one line and exit 2."""
import inspect
import shlex
import subprocess
import sys
from pathlib import Path

import pytest

from deploy.args import UsageError
from deploy.bench import families, harness, latency
from deploy.studies import (
    bandwidth,
    boc_distance,
    control_speed,
    faults,
    flow_decimation,
    priority,
    recording_cost,
    security_cost,
    soak,
)

ROOT = Path(__file__).resolve().parents[2]
CONFIG = ["--set", "control.policy.cruise_speed=1.5", "--set", "vehicle_io.watchdog_s=0.5", "--vehicle-id", "u7"]
ARGV = {  # a command line of each tool with options of every kind (numbers, lists, flags, renamed dests)
    soak: ["--scene", "scenes/empty.yaml", "--duration", "12", "--interval", "1", "--tracemalloc", "5",
           "--perception", "oracle"],
    faults: ["--kill", "control,router", "--kill-at", "3.5", "--timing", "lockstep"],
    bandwidth: ["--router", "tcp/127.0.0.1:7447", "--duration", "5"],
    boc_distance: ["--scenes", "a.yaml", "b.yaml", "--from", "rec", "--keep", "k"],
    control_speed: ["--frames", "40", "--compare-with", "HEAD~1", "--rounds", "3"],
    flow_decimation: ["--scene", "scenes/urban_02.yaml", "--k", "2", "3", "4"],
    security_cost: ["--rounds", "3", "--duration", "10"],
    recording_cost: ["--rounds", "1", "--duration", "5", "--scene", "scenes/empty.yaml"],
    latency: ["--scene", "scenes/default.yaml", "--load", "1", "--duration", "8", "--record", "f.mcap", "--cpus", "1"],
    priority: ["--rounds", "1", "--load", "3", "--cpus", "0.5", "--policy", "fifo", "--rt-priority", "2", "--nice",
               "-3"],
    families: ["--n", "4", "--masks", "oracle", "--speeds", "2", "--extra", "out/gen30", "out/gen31",
               "--report", "docs/results", "--name", "families_rfb", "--seed", "1000", "--timing", "realtime",
               "--load", "2", "--beside", "lockstep,realtime", "--clearance-target", "1.5", "--jobs", "1"],
}


def _settings(tool, argv):
    return harness.settings(tool.parser().parse_args(argv), tool.run)


@pytest.mark.parametrize("tool", list(ARGV), ids=lambda t: t.__name__.rsplit(".", 1)[-1])
def test_the_recorded_command_reads_back_into_the_same_settings(tool, monkeypatch):
    for k in ("SKYSERVO_CONFIG", "SKYSERVO_VEHICLE", "SKYSERVO_ROUTER", "SKYSERVO_TIMING", "ZENOH_CONFIG"):
        monkeypatch.delenv(k, raising=False)
    argv = ARGV[tool] + CONFIG + ["--out", "out/x"]
    got = _settings(tool, argv)
    inspect.signature(tool.run).bind(**got)  # every option is one of run's keywords
    cmd = harness.command(tool.parser(), got)
    prog = tool.parser().prog
    assert cmd.startswith(prog + " ")
    again = _settings(tool, shlex.split(cmd)[len(prog.split()):])
    assert again == got
    assert "--set control.policy.cruise_speed=1.5 --set vehicle_io.watchdog_s=0.5" in cmd


@pytest.mark.parametrize("tool", list(ARGV), ids=lambda t: t.__name__.rsplit(".", 1)[-1])
def test_the_parsers_defaults_are_runs_and_go_unsaid(tool):
    required = ["--scene", "s.yaml"] if tool is latency else []
    got = _settings(tool, required)
    params = inspect.signature(tool.run).parameters
    # add_options gives run()'s defaults to the options it knows: this catches an option a tool adds
    # after it with a default of its own, and a type= that turns a default into something else
    for k, v in got.items():
        default = params[k].default
        if default is inspect.Parameter.empty:  # a required option
            continue
        assert v == (list(default) if isinstance(default, tuple) else default), k
    assert got["out"] == f"out/{tool.__name__.rsplit('.', 1)[-1]}"
    assert harness.command(tool.parser(), got).split() == tool.parser().prog.split() + required


def test_the_config_a_command_depends_on_leads_it(monkeypatch):
    monkeypatch.setenv("SKYSERVO_TIMING", "realtime")
    monkeypatch.setenv("SKYSERVO__CONTROL__POLICY__CRUISE_SPEED", "1.5")
    cmd = harness.command(soak.parser(), {"duration": 30.0})
    assert cmd == ("SKYSERVO_TIMING=realtime SKYSERVO__CONTROL__POLICY__CRUISE_SPEED=1.5 "
                   "python -m deploy.studies.soak --duration 30")


def test_a_tool_that_flies_one_timing_refuses_another():
    assert harness.REALTIME.load(timing="realtime")["timing"]["mode"] == "realtime"
    assert harness.DEFAULT_CONFIG.load(timing="realtime")["timing"]["mode"] == "realtime"
    with pytest.raises(UsageError, match="--timing lockstep"):
        harness.LOCKSTEP.load(timing="realtime")


def test_abba_alternates_the_conditions_round_by_round():
    order = []
    runs = harness.abba(("a", "b", "c"), 3, lambda c, r: order.append((c, r)) or {"r": r}, "test")
    assert order == [("a", 0), ("b", 0), ("c", 0), ("c", 1), ("b", 1), ("a", 1), ("a", 2), ("b", 2), ("c", 2)]
    assert runs == {c: [{"r": 0}, {"r": 1}, {"r": 2}] for c in "abc"}


def test_medians_leave_out_missing_values_and_ratios_zero_denominators():
    med = harness.medians({"tcp": [{"x": 1.0, "y": 0.0, "z": None}, {"x": 3.0, "y": 0.0, "z": None}],
                           "tls": [{"x": 4.0, "y": 1.0, "z": 2.0}, {"x": None, "y": 1.0, "z": 4.0}]})
    assert med == {"tcp": {"x": 2.0, "y": 0.0, "z": None}, "tls": {"x": 4.0, "y": 1.0, "z": 3.0}}
    assert harness.ratios(med["tls"], med["tcp"], ("x", "y", "z")) == {"x": 2.0, "y": None, "z": None}


def test_a_bad_option_value_is_one_line_and_exit_2(tmp_path):
    """Through the command line itself: checked before any stack starts."""
    r = subprocess.run([sys.executable, "-m", "deploy.studies.faults", "--kill", "perception,nobody", "--out",
                        str(tmp_path)], cwd=ROOT, capture_output=True, text=True, timeout=60)
    assert r.returncode == 2, r.stderr
    assert r.stderr.strip().splitlines() == ["python -m deploy.studies.faults: --kill perception,nobody: unknown "
                                             "service nobody (known: perception, control, vehicle_io, router)"]
