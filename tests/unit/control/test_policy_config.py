"""control.policy is one flat section; its keys belong to the shared rules or to one law's settings."""
from pathlib import Path

import pytest

from common import config
from common.settings import LAW_SETTINGS, METHODS, PolicySettings
from common.settings.policy import PolicyShared
from services.control.flow_depth import INV_DEPTH_PRIOR
from services.control.laws import LAWS

ROOT = Path(__file__).resolve().parents[3]


def test_the_laws_are_the_schemas_methods_with_its_settings():
    assert tuple(LAWS) == METHODS
    assert {name: law.Settings for name, law in LAWS.items()} == LAW_SETTINGS


def test_every_key_has_one_owner():
    owners = [set(PolicyShared.__struct_fields__)] + [set(s.__struct_fields__) for s in LAW_SETTINGS.values()]
    assert sum(map(len, owners)) == len(set().union(*owners))  # no key in two places
    assert set(PolicySettings.__struct_fields__) == set().union(*owners)  # and the section has them all


def test_a_law_reads_its_own_keys_from_the_section():
    cfg = config.section("control.policy", {"method": "flow_balance", "mu": 0.2, "fb_gain": 3.0}, "test")
    assert cfg.fb_gain == 3.0 and cfg.mu == 0.2 and cfg.method == "flow_balance"
    assert cfg.rfb_gain == LAW_SETTINGS["radial_flow_balance"]().rfb_gain  # a law left alone: its defaults


def test_a_default_that_mirrors_a_constant_of_control_stays_equal_to_it():
    assert PolicySettings().inv_depth_prior == INV_DEPTH_PRIOR


@pytest.mark.parametrize("key,says", [("bogus", "unknown setting 'control.policy.bogus'"),
                                      ("fb_gian", "did you mean control.policy.fb_gain?")])
def test_an_unknown_key_is_named(key, says):
    with pytest.raises(config.ConfigError) as e:
        config.section("control.policy", {key: 1}, "reset")
    assert says in str(e.value) and str(e.value).startswith("reset: ")


def test_a_rule_between_keys_is_named_with_both():
    with pytest.raises(config.ConfigError, match=r"control.policy: cem_top_k 64 is more than cem_samples 32"):
        config.section("control.policy", {"cem_samples": 32, "cem_top_k": 64}, "--set")
    with pytest.raises(config.ConfigError, match=r"release_area 0.5 is above engage_area 0.3"):
        config.section("control.policy", {"release_area": 0.5}, "--set")


def test_the_shipped_config_with_policy_keys_loads():
    resolved = config.resolve(str(ROOT / "deploy" / "edge" / "skyservo.yaml"), env={})
    assert any(k.startswith("control.policy.") for k in resolved.sources)  # it sets policy keys, all known


def test_a_reset_checks_the_policy_by_itself():
    # the bench's reset raises the cruise with the policy's own limit; vehicle_io's are the stack's business
    cfg = config.section("control.policy", {"cruise_speed": 4, "max_speed": [4, 2, 1, 0.5]}, "reset")
    assert cfg.cruise_speed == 4.0 and cfg.max_speed == (4.0, 2.0, 1.0, 0.5)
