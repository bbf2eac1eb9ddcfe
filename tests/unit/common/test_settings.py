"""The one settings schema: types, units, ranges, unknown keys at any depth, and where values came from."""
import json
from pathlib import Path

import pytest

from common import config
from common.settings.explain import schema_at
from deploy.cli.settings import schema_document

ROOT = Path(__file__).resolve().parents[3]


def _leaf_schemas(where=""):
    props = schema_at(where)["properties"]
    for key in props:
        path = f"{where}.{key}" if where else key
        node = schema_at(path)
        if node.get("type") == "object":
            yield from _leaf_schemas(path)
        else:
            yield path, node


def test_every_setting_says_what_it_is_and_every_number_has_a_range():
    leaves = dict(_leaf_schemas())
    assert len(leaves) > 100  # the walk reached the nested sections
    for path, node in leaves.items():
        assert len(node.get("description", "")) > 10, f"{path} has no description"
        kinds = [n for n in node.get("anyOf", [node]) if n.get("type") in ("number", "integer")]
        for n in kinds:
            assert set(n) & {"minimum", "exclusiveMinimum"}, f"{path} is a number without a lower bound"


def test_every_bad_value_is_its_own_line_naming_its_source_and_what_it_accepts(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("vehicle_io: {watchdog_s: '0,5', mavlink: {baud: true}}\ncamera: {hfov_deg: 200}\n")
    env = {"SKYSERVO__PERCEPTION__FLOW_PRESET": "slow"}
    with pytest.raises(config.ConfigError) as e:
        config.load(str(f), ["sim.truth=maybe", "control.policy.cem_samples=1.5"], env=env)
    assert sorted(e.value.lines) == sorted([
        f"config file {f}: vehicle_io.watchdog_s expects a number > 0, got '0,5'",
        f"config file {f}: vehicle_io.mavlink.baud expects an integer > 0, got True",
        f"config file {f}: camera.hfov_deg expects a number > 0 and < 180, got 200",
        "environment SKYSERVO__PERCEPTION__FLOW_PRESET: perception.flow_preset expects one of 'fast', 'medium', "
        "'ultrafast', got 'slow'",
        "--set sim.truth=maybe: sim.truth expects true or false or 'auto', got 'maybe'",
        "--set control.policy.cem_samples=1.5: control.policy.cem_samples expects an integer >= 2 and <= 65536, "
        "got 1.5"])


@pytest.mark.parametrize("key,says", [
    ("vehicle_oi.watchdog_s", "unknown setting 'vehicle_oi'; did you mean vehicle_io? (known sections: "),
    ("vehicle_io.mavlink.bauds", "unknown setting 'vehicle_io.mavlink.bauds'; did you mean vehicle_io.mavlink.baud?"),
    ("control.policy.fb_gian", "unknown setting 'control.policy.fb_gian'; did you mean control.policy.fb_gain?"),
])
def test_an_unknown_key_at_any_depth_is_named_with_the_nearest_one(key, says):
    with pytest.raises(config.ConfigError) as e:
        config.load(None, [f"{key}=1"], env={})
    assert e.value.lines[0].startswith(f"--set {key}=1: {says}")


def test_values_keep_their_types():
    cfg = config.load(None, ["vehicle=007", "vehicle_io.watchdog_s=1", "control.policy.max_speed=[3, 2, 1, 0.5]"],
                      env={})
    assert cfg["vehicle"] == "007" and cfg["vehicle_io"]["watchdog_s"] == 1.0
    assert cfg["control"]["policy"]["max_speed"] == [3.0, 2.0, 1.0, 0.5]
    with pytest.raises(config.ConfigError, match="watchdog_s expects a number > 0, got True"):
        config.load(None, ["vehicle_io.watchdog_s=true"], env={})
    with pytest.raises(config.ConfigError, match="max_speed expects a list of 4 numbers > 0"):
        config.load(None, ["control.policy.max_speed=[1, 2]"], env={})


def test_each_value_remembers_where_it_came_from(tmp_path):
    f = tmp_path / "c.yaml"
    f.write_text("camera: {width: 160, height: 120}\ncontrol: {policy: {mu: 0.2}}\n")
    env = {"SKYSERVO_TIMING": "realtime", "SKYSERVO__CAMERA__HEIGHT": "100"}
    r = config.resolve(str(f), ["control.policy.mu=0.3"], env=env)
    assert r.sources["camera.width"] == f"config file {f}"
    assert r.sources["camera.height"] == "environment SKYSERVO__CAMERA__HEIGHT" and r.cfg["camera"]["height"] == 100
    assert r.sources["timing.mode"] == "environment SKYSERVO_TIMING"
    assert r.sources["control.policy.mu"] == "--set control.policy.mu=0.3" and r.cfg["control"]["policy"]["mu"] == 0.3
    assert "vehicle_io.watchdog_s" not in r.sources  # a default


def test_the_shipped_config_files_load():
    for f in ("deploy/edge/skyservo.yaml", "deploy/compose/skyservo.yaml"):
        assert config.resolve(str(ROOT / f), env={}).sources  # they set something, and all of it is known


def test_the_json_schema_in_docs_is_the_schemas_own():
    shipped = json.loads((ROOT / "docs" / "settings.schema.json").read_text())
    assert shipped == json.loads(json.dumps(schema_document())), "run: skyservo config schema -o " \
        "docs/settings.schema.json"


def test_the_defaults_are_valid_settings():
    assert config.validate(config.DEFAULTS) == config.DEFAULTS
