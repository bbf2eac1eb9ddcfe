"""control.policy is one flat section; its keys belong to the Policy or to one law's settings."""
from dataclasses import fields
from pathlib import Path

import pytest

from common import config
from services.control.laws import LAWS
from services.control.policy import PolicyConfig

ROOT = Path(__file__).resolve().parents[3]


def test_every_key_has_one_owner():
    owners = [{f.name for f in fields(PolicyConfig)} - {"laws"}] + [{f.name for f in fields(law.Settings)}
                                                                     for law in LAWS.values()]
    assert sum(map(len, owners)) == len(set().union(*owners))  # no key in two places


def test_a_section_is_split_between_the_policy_and_the_laws():
    cfg = PolicyConfig.from_keys(method="flow_balance", cruise_speed=1.5, mu=0.2, fb_gain=3.0, dr_stop=1.0)
    assert cfg.cruise_speed == 1.5 and cfg.method == "flow_balance"
    assert cfg.laws["fsvs"].mu == 0.2 and cfg.laws["flow_balance"].fb_gain == 3.0
    assert cfg.laws["depth_reactive"].dr_stop == 1.0
    assert cfg.laws["radial_flow_balance"] == LAWS["radial_flow_balance"].Settings()
    assert PolicyConfig().laws == PolicyConfig.from_keys().laws  # every law, at its defaults


@pytest.mark.parametrize("key,says", [("bogus", "bogus;"), ("fb_gian", "did you mean fb_gain?"), ("laws", "laws")])
def test_an_unknown_key_is_named(key, says):
    with pytest.raises(TypeError, match="no control.policy key") as e:
        PolicyConfig.from_keys(**{key: 1})
    assert says in str(e.value)


def test_the_shipped_config_with_policy_keys_loads():
    section = config.load(str(ROOT / "deploy" / "edge" / "skyservo.yaml"), env={})["control"]["policy"]
    assert section  # the edge config sets policy keys: the split has something to route
    PolicyConfig.from_keys(**section)
