"""Mission configuration: the shipped files load, and every invalid value fails
before anything runs with a message naming the key, the value and the range."""
import math

import pytest

from sling_ros.core.config import (PARAMS, ConfigError, final_spin_accel_bound, load_mission,
                                   mission_from_dict, parse_override)
from tests.conftest import CONFIG

BASE = dict(scenario="A", payload_mass=1000.0, hub_radius=500.0, hub_inertia=2.5e8,
            final_length=20000.0, final_rate=0.05, control_period=1.0)


@pytest.mark.parametrize("path", sorted(CONFIG.glob("*.yaml")), ids=lambda p: p.stem)
def test_shipped_missions_load(path):
    ms = load_mission(path)
    assert ms.final_length > ms.hub_radius
    assert 0 < ms.deploy_start_rate <= ms.deploy_end_rate <= ms.final_rate


def test_defaults_are_resolved_from_the_scenario():
    ms = mission_from_dict(BASE)
    assert ms.deploy_start_rate == ms.deploy_end_rate == 0.05
    assert ms.power_limit == math.inf and ms.unlimited_power
    assert ms.initial_length == pytest.approx(2.0)  # 1e-4 final_length
    b = mission_from_dict({**BASE, "scenario": "B", "deploy_start_rate": 0.025})
    assert b.deploy_end_rate == 0.025 and b.has_final_spin
    assert b.final_spin_accel == pytest.approx(final_spin_accel_bound(500.0, 20000.0, 0.025))
    d = mission_from_dict({**BASE, "scenario": "D", "deploy_start_rate": 0.025})
    assert d.deploy_end_rate == 0.05 and not d.has_final_spin


@pytest.mark.parametrize("key,value,words", [
    ("payload_mass", 0.0, ["payload_mass", "0", "(0, .inf)"]),
    ("payload_mass", -3.0, ["payload_mass", "-3", "(0, .inf)"]),
    ("hub_radius", 0.0, ["hub_radius", "(0, .inf)"]),
    ("hub_inertia", -1.0, ["hub_inertia", "-1", "(0, .inf)"]),
    # no physical meaning at infinity (a limit may be infinite: no limit)
    ("payload_mass", math.inf, ["payload_mass = .inf", "(0, .inf) kg"]),
    ("hub_inertia", math.inf, ["hub_inertia = .inf", "(0, .inf) kg m^2"]),
    ("final_length", math.inf, ["final_length = .inf", "(0, .inf) m"]),
    ("final_rate", math.inf, ["final_rate = .inf"]),
    ("control_period", math.inf, ["control_period = .inf"]),
    ("control_period", 1e-300, ["control_period = 1e-300", "[1e-05, .inf) s"]),
    ("deploy_start_rate", math.inf, ["deploy_start_rate = .inf"]),
    ("initial_length", math.inf, ["initial_length = .inf"]),
    ("final_length", 400.0, ["final_length", "400", "hub_radius = 500"]),
    ("beta", 1.0, ["beta", "1", "[0, 1)"]),
    ("beta", -0.1, ["beta", "-0.1", "[0, 1)"]),
    ("power_limit", 0.0, ["power_limit", "(0, .inf]"]),
    ("power_limit", -5.0, ["power_limit", "-5"]),
    ("control_period", math.nan, ["control_period", "nan"]),
    ("final_rate", math.nan, ["final_rate", "nan"]),
    ("deploy_angle", 2.0, ["deploy_angle", "2", "(0, 1.5708]"]),
    ("scenario", "E", ["scenario", "'E'", "A, B, C, D"]),
    ("deploy_law", "magic", ["deploy_law", "measured, scheduled"]),
    ("payload_mass", "heavy", ["payload_mass", "'heavy'", "not str"]),
    ("payload_mass", True, ["payload_mass", "True", "not bool"]),
    ("hub_radius", [1, 2], ["hub_radius", "not list"]),
])
def test_invalid_values_name_key_value_and_range(key, value, words):
    with pytest.raises(ConfigError) as err:
        mission_from_dict({**BASE, key: value})
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_unknown_and_missing_keys():
    with pytest.raises(ConfigError, match=r"unknown key\(s\) 'payload_mas'"):
        mission_from_dict({**BASE, "payload_mas": 1.0})
    short = dict(BASE)
    del short["hub_inertia"]
    with pytest.raises(ConfigError, match=r"missing key 'hub_inertia'.*\(0, \.inf\) kg m\^2"):
        mission_from_dict(short)


@pytest.mark.parametrize("changes,words", [
    ({"deploy_start_rate": 0.06}, ["deploy_start_rate = 0.06", "final_rate = 0.05"]),
    ({"scenario": "B", "deploy_start_rate": 0.03, "deploy_end_rate": 0.06},
     ["deploy_end_rate = 0.06", "must not exceed final_rate"]),
    ({"scenario": "C", "deploy_start_rate": 0.03, "deploy_end_rate": 0.02},
     ["deploy_end_rate = 0.02", "below deploy_start_rate = 0.03", "never decrease"]),
    ({"scenario": "A", "deploy_start_rate": 0.02}, ["scenario A deploys at final_rate"]),
    ({"scenario": "B", "deploy_start_rate": 0.02, "deploy_end_rate": 0.03},
     ["scenario B deploys at a constant rate"]),
    ({"scenario": "C", "deploy_start_rate": 0.02}, ["deploy_end_rate is required for scenario C"]),
    ({"scenario": "D", "deploy_start_rate": 0.05}, ["scenario D accelerates"]),
    ({"scenario": "C", "deploy_start_rate": 0.02, "deploy_end_rate": 0.03, "beta": 0.5},
     ["beta = 0.5", "scenarios A and B only"]),
    ({"power_limit": 5000.0, "beta": 0.5}, ["beta = 0.5", "unlimited-power"]),
    ({"initial_length": 30000.0}, ["initial_length = 30000", "final_length = 20000"]),
])
def test_cross_key_rules(changes, words):
    with pytest.raises(ConfigError) as err:
        mission_from_dict({**BASE, **changes})
    for w in words:
        assert w in str(err.value), (w, str(err.value))


def test_final_spin_accel_beyond_eq18_bound():
    bound = final_spin_accel_bound(500.0, 20000.0, 0.025)
    ok = mission_from_dict({**BASE, "scenario": "B", "deploy_start_rate": 0.025,
                            "final_spin_accel": bound})
    assert ok.final_spin_accel == bound
    with pytest.raises(ConfigError) as err:
        mission_from_dict({**BASE, "scenario": "B", "deploy_start_rate": 0.025,
                           "final_spin_accel": 1.01 * bound})
    assert "final_spin_accel" in str(err.value) and "Eq. 18" in str(err.value)
    assert f"{bound:.6g}" in str(err.value)


def test_yaml_file_errors(tmp_path):
    with pytest.raises(ConfigError, match="does not exist"):
        load_mission(tmp_path / "nope.yaml")
    bad = tmp_path / "bad.yaml"
    bad.write_text("scenario: [A\n")
    with pytest.raises(ConfigError, match="not valid YAML"):
        load_mission(bad)
    listy = tmp_path / "list.yaml"
    listy.write_text("- 1\n- 2\n")
    with pytest.raises(ConfigError, match="mapping"):
        load_mission(listy)
    f = tmp_path / "m.yaml"
    f.write_text("".join(f"{k}: {v}\n" for k, v in BASE.items()) + "hub_inertia: 2.5e8\n"
                 "power_limit: .inf\n")
    assert load_mission(f).hub_inertia == 2.5e8  # YAML 1.2 floats: 2.5e8 is a number
    with pytest.raises(ConfigError, match=str(f)):
        load_mission(f, {"beta": 2.0})


def test_overrides():
    assert parse_override("power_limit=.inf") == ("power_limit", math.inf)
    assert parse_override("scenario=B") == ("scenario", "B")
    assert parse_override("payload_mass=1e3") == ("payload_mass", 1000.0)
    with pytest.raises(ConfigError, match="expected key=value"):
        parse_override("payload_mass")
    with pytest.raises(ConfigError, match="unknown key 'mass'"):
        parse_override("mass=3")


def test_every_key_has_unit_description_and_range():
    for p in PARAMS.values():
        assert p.description and p.range_text()


def test_msg_docs_lists_exactly_the_schema():
    text = (CONFIG.parent / "msg_docs" / "mission_parameters.md").read_text()
    rows = [line.split("|")[1:-1] for line in text.splitlines() if line.startswith("| `")]
    documented = {cells[0].strip().strip("`"): [c.strip() for c in cells] for cells in rows}
    assert set(documented) == set(PARAMS)
    for name, cells in documented.items():
        p = PARAMS[name]
        assert cells[1] == (p.unit or "—") and cells[3] == p.range_text(), name
        assert cells[4] == p.description, name


@pytest.mark.parametrize("content,words", [
    (b"\x00\x01\xff\xfe binary", "not UTF-8 text"),
    ("scenario: A\npayload_mass: caf\u00e9\n".encode("latin-1"), "not UTF-8 text"),
    (None, "is a directory"),
    (b"scenario: [A\n", "is not valid YAML"),
])
def test_unreadable_mission_files_give_one_line_naming_the_file(tmp_path, content, words):
    path = tmp_path / "mission.yaml"
    if content is None:
        path.mkdir()
    else:
        path.write_bytes(content)
    with pytest.raises(ConfigError) as err:
        load_mission(path)
    assert words in str(err.value) and str(path) in str(err.value)
    assert "\n" not in str(err.value)


def test_a_mission_of_too_many_control_periods_is_refused_before_it_runs():
    from sling_ros.core.phases import prepare
    with pytest.raises(ConfigError, match=r"control_period = 1e-05: .* more than 1e\+08"):
        prepare(mission_from_dict({**BASE, "control_period": 1e-5}))
