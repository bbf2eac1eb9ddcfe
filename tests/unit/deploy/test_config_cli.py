"""A bad setting is one line and exit 2 before any process starts, from the launcher, a hand-started
service or `skyservo config`; `config show` names each value's source."""
import copy
import json
import subprocess
import sys

import pytest

from common import config
from deploy.cli.skyservo import main
from deploy.stack.launcher import Stack

BAD = [
    (["--set", "control.policy.cruise_speed=fast"], "control.policy.cruise_speed expects a number > 0, got 'fast'"),
    (["--set", "vehicle_io.watchdog_s=-1"], "vehicle_io.watchdog_s expects a number > 0, got -1"),
    (["--set", "control.policy.bogus=1"], "unknown setting 'control.policy.bogus'"),
    (["--set", "perception.mask_backend=bogus"], "perception.mask_backend expects one of 'learned', 'oracle'"),
    (["--speed", "100"], "--speed: speed 100 m/s is above airframe.top_speed 18 m/s"),
]


@pytest.mark.parametrize("options,says", BAD)
def test_the_demo_refuses_a_bad_setting_in_one_line_before_it_starts_anything(options, says, tmp_path, capsys):
    out = tmp_path / "demo"
    assert main(["demo", *options, "--out", str(out)]) == 2
    err = capsys.readouterr().err.splitlines()
    assert len(err) == 1 and err[0].startswith("skyservo demo: ") and says in err[0]
    assert not out.exists()  # nothing ran: the out folder is the first thing a flight makes


def test_two_bad_settings_are_two_lines(capsys):
    assert main(["stack", "--set", "vehicle_io.watchdog_s=0", "--set", "camera.width=abc"]) == 2
    err = capsys.readouterr().err.splitlines()
    assert sorted(line.split(": ", 3)[3] for line in err) == [
        "camera.width expects an integer >= 16 and <= 4096, got 'abc'",
        "vehicle_io.watchdog_s expects a number > 0, got 0"]


def test_a_hand_started_service_says_the_same():
    p = subprocess.run([sys.executable, "-m", "services.vehicle_io", "--set", "vehicle_io.watchdog_s=-1"],
                       capture_output=True, text=True, timeout=60)
    assert p.returncode == 2
    assert p.stderr.strip() == ("vehicle_io: bad config: --set vehicle_io.watchdog_s=-1: vehicle_io.watchdog_s "
                                "expects a number > 0, got -1")


def test_the_launcher_checks_a_config_a_tool_changed_before_it_starts_a_process(tmp_path):
    cfg = copy.deepcopy(config.load(env={}))
    cfg["perception"]["threads"] = 0  # as a tool might, after loading
    with pytest.raises(config.ConfigError, match="perception.threads expects an integer >= 1"):
        Stack(cfg, "scenes/empty.yaml", tmp_path / "run").__enter__()
    assert not (tmp_path / "run" / "logs").exists()


def test_config_show_names_each_values_source(tmp_path, capsys, monkeypatch):
    monkeypatch.setenv("SKYSERVO__CAMERA__WIDTH", "160")
    f = tmp_path / "c.yaml"
    f.write_text("camera: {height: 120}\n")
    assert main(["config", "show", "camera", "--config", str(f), "--set", "camera.hfov_deg=60"]) == 0
    lines = [" ".join(line.split()) for line in capsys.readouterr().out.splitlines()]
    assert lines == ["camera.width = 160 # environment SKYSERVO__CAMERA__WIDTH",
                     f"camera.height = 120 # config file {f}", "camera.hfov_deg = 60.0 # --set camera.hfov_deg=60",
                     'camera.mount = "body" # default', "camera.tilt_deg = 0.0 # default"]
    assert main(["config", "show", "vehicle_io.watchdog_s", "--long"]) == 0
    out = capsys.readouterr().out
    assert "# default" in out and "accepts a number > 0" in out and ", s" in out


def test_config_schema_writes_a_json_schema_that_names_every_section(tmp_path):
    assert main(["config", "schema", "-o", str(tmp_path / "s.json")]) == 0
    doc = json.loads((tmp_path / "s.json").read_text())
    assert doc["$schema"].endswith("2020-12/schema") and doc["additionalProperties"] is False
    assert set(doc["properties"]) == set(config.DEFAULTS)
