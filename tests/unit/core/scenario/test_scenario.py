"""Scenario loading, validation and overrides (swarm.core.scenario)."""

from __future__ import annotations

import copy
import math
import tomllib
from dataclasses import fields, is_dataclass

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from swarm.core.scenario import (
    SERVICE_NAMES,
    AgentConfig,
    BeaconsConfig,
    ChatterConfig,
    MessagesConfig,
    MotionConfig,
    RadioConfig,
    RobotConfig,
    Scenario,
    ScenarioError,
    apply_overrides,
    channel_rules,
    load_scenario,
    parse_scenario,
    reserved_name,
    scenario_text,
    signal_model,
)
from swarm.core.geometry import beacon_frame, enhanced_layout
from swarm.core.radio import LogDistanceModel, WebotsModel
from swarm.runtime.security import SERVICES

DEMO = tomllib.loads(scenario_text("demo"))  # robots: A, B, C (beacons), r1, r2 (agents)


def demo(**changes) -> dict:
    data = copy.deepcopy(DEMO)
    for path, value in changes.items():
        set_path(data, path.split("__"), value)
    return data


def set_path(data, parts, value):
    node = data
    for part in parts[:-1]:
        node = node[int(part)] if isinstance(node, list) else node.setdefault(part, {})
    last = parts[-1]
    if isinstance(node, list):
        node[int(last)] = value
    else:
        node[last] = value


def refused(data, path, *words, overrides=()):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(data, "test.toml", overrides)
    err = info.value
    assert err.path == path, str(err)
    assert str(err).startswith(f"test.toml: {path or '<top>'}: ")
    for word in words:
        assert word in err.problem, str(err)
    return err


# --- what loads --------------------------------------------------------------------------------


def test_embedded_demo_is_the_default():
    scenario = load_scenario()
    assert scenario.name == "demo" and scenario.seed == 7
    assert [r.id for r in scenario.robots] == ["A", "B", "C", "r1", "r2"]
    assert scenario.beacon_channels == {"A": 1, "B": 2, "C": 3}
    assert scenario.radio == RadioConfig(model="webots", sigma=0.1)
    assert scenario.layout_of(scenario.robot("r1")) == enhanced_layout(0.2)
    assert "demo.toml" in scenario.source


@pytest.mark.parametrize("name", ["demo", "paper-noise", "paper-distance", "paper-swarm"])
def test_shipped_scenarios_load_by_name(name):
    assert load_scenario(name).name == name


def test_a_file_loads_and_names_itself(tmp_path):
    path = tmp_path / "mine.toml"
    path.write_text(scenario_text("demo").replace("seed = 7", "seed = 99"))
    scenario = load_scenario(path)
    assert scenario.seed == 99 and scenario.source == str(path)


def test_models_built_from_the_config():
    webots = signal_model(RadioConfig(model="webots", power=2.0, sigma=0.3))
    assert webots == WebotsModel(power=2.0, sigma=0.3)
    log = signal_model(RadioConfig(model="log-distance", p0_dbm=-30.0, d0_m=0.5, exponent=3.0, sigma_db=2.0))
    assert log == LogDistanceModel(p0_dbm=-30.0, d0_m=0.5, exponent=3.0, sigma_db=2.0)
    rules = channel_rules(RadioConfig(adjacent_leak=0.1, max_range_m=9.0, loss_probability=0.2, sir_threshold_db=3.0))
    assert (rules.adjacent_leak, rules.max_range_m, rules.loss_probability, rules.sir_threshold_db) == (0.1, 9.0, 0.2, 3.0)


def test_custom_layouts():
    data = demo(layouts={"tower": {"names": ["C", "F", "L", "T"], "positions": [[0, 0, 0], [0.2, 0, 0], [0, 0.2, 0], [0, 0, 0.1]]}})
    data["robots"][3]["layout"] = "tower"
    scenario = parse_scenario(data)
    layout = scenario.layout_of(scenario.robot("r1"))
    assert layout.names == ("C", "F", "L", "T") and not layout.coplanar


# --- each kind of bad config, with its key path ------------------------------------------------


@pytest.mark.parametrize(
    "data, path, word",
    [
        (demo(bogus=1), "", "'bogus'"),
        (demo(radio__bogus=1), "radio", "'bogus'"),
        (demo(agent__motion__bogus=1), "agent.motion", "'bogus'"),
        (demo(robots__3__bogus=1), "robots[3]", "'bogus'"),
        (demo(layouts={"x": {"names": ["C"], "positions": [[0, 0, 0]], "bogus": 1}}), "layouts.x", "'bogus'"),
        (demo(source="x"), "", "'source'"),  # an internal field is not a key
    ],
)
def test_unknown_keys(data, path, word):
    refused(data, path, word, "unknown key")


@pytest.mark.parametrize(
    "data, path, word",
    [
        (demo(seed="seven"), "seed", "integer"),
        (demo(seed=7.0), "seed", "integer"),
        (demo(seed=True), "seed", "integer"),
        (demo(radio__sigma="high"), "radio.sigma", "number"),
        (demo(radio__sigma=True), "radio.sigma", "number"),
        (demo(radio__sigma=float("nan")), "radio.sigma", "nan"),
        (demo(radio__model="matlab"), "radio.model", "'webots'"),
        (demo(radio="loud"), "radio", "table"),
        (demo(agent__fixes=2.5), "agent.fixes", "integer"),
        (demo(chatter__enabled=1), "chatter.enabled", "boolean"),
        (demo(channels="1,2,3"), "channels", "array"),
        (demo(channels__1="2"), "channels[1]", "integer"),
        (demo(robots__0__position=[1, 2]), "robots[0].position", "3 values"),
        (demo(robots__1__position=[1, 2, "z"]), "robots[1].position[2]", "number"),
        (demo(robots__3__id=4), "robots[3].id", "string"),
        (demo(robots__4__role="boss"), "robots[4].role", "'agent'"),
        (demo(robots={"A": {}}), "robots", "array"),
        (demo(robots__2=5), "robots[2]", "table"),
        (demo(layouts=[]), "layouts", "table"),
        (demo(radio__sigma=10**400), "radio.sigma", "out of range"),
    ],
)
def test_wrong_types(data, path, word):
    refused(data, path, word)


def test_missing_required_key():
    data = demo()
    del data["robots"][3]["position"]
    refused(data, "robots[3].position", "missing")


@pytest.mark.parametrize("radius", [-0.1, 0.0, float("inf")])
def test_bad_radius(radius):
    refused(demo(robots__3__radius=radius), "robots[3].radius")


@pytest.mark.parametrize(
    "key, value",
    [
        ("radio__sigma", -0.1),
        ("radio__sigma", float("inf")),
        ("radio__sigma_db", -1.0),
        ("radio__power", 0.0),
        ("radio__adjacent_leak", 1.5),
        ("radio__loss_probability", 1.0),
        ("dt_s", 0.0),
        ("dt_s", float("inf")),
        ("agent__packets_per_source", 0),
        ("agent__motion__speed_mps", -1.0),
        ("agent__motion__arena", [-1.0, -1.0, float("inf"), 5.0]),
        ("agent__motion__arena", [5.0, -1.0, 1.0, 5.0]),
        ("channels", []),
        ("channels", [1, 1, 2, 3]),
        ("channels", [1, 2, 3, 2**40]),
        ("chatter__channels", [7]),
    ],
)
def test_out_of_range_values_name_their_key(key, value):
    path = key.replace("__", ".")
    with pytest.raises(ScenarioError) as info:
        parse_scenario(demo(**{key: value}), "test.toml")
    assert info.value.path.startswith(path), str(info.value)


@pytest.mark.parametrize(
    "changes, knob",
    [
        ({"radio__power": 1e303}, "radio.power"),
        ({"radio__power": 1e290, "messages__tx_power": 1e20}, "radio.power"),  # the strongest sender counts
        ({"radio__model": "log-distance", "radio__exponent": 120.0}, "radio.exponent"),
        ({"radio__model": "log-distance", "radio__p0_dbm": 5000.0}, "radio.p0_dbm"),  # Python's 10.0 ** 500 raises
    ],
)
def test_a_received_power_beyond_a_float_is_refused(changes, knob):
    refused(demo(**changes), "radio", "overflows a float", knob)


def test_the_strongest_power_a_float_holds_is_accepted():
    # 1e300 / (1e-3 m)^2 = 1e306 per packet, 5 robots in one slot: 5e306 < 1.8e308.
    assert parse_scenario(demo(radio__power=1e300), "test.toml").radio.power == 1e300


def test_negative_sigma_message():
    err = refused(demo(radio__sigma=-0.1), "radio.sigma", ">= 0", "-0.1")
    assert str(err) == "test.toml: radio.sigma: must be >= 0, got -0.1"


def test_duplicate_robot_ids():
    refused(demo(robots__4__id="r1"), "robots[4].id", "duplicate", "'r1'", "robots[3]")


@pytest.mark.parametrize("bad", ["r 1", "r1\n", "", "x" * 65, "r/1", "r1*"])
def test_bad_robot_ids(bad):
    refused(demo(robots__3__id=bad), "robots[3].id")


@pytest.mark.parametrize("name", ["medium", "recorder", "router", "launcher", "router-core", "spawner-0"])
def test_robot_ids_that_name_a_process_of_the_run_are_reserved(name):
    # A robot called "medium" would replace the medium among the launcher's processes and, with
    # security on, be handed the medium's credentials.
    err = refused(demo(robots__3__id=name), "robots[3].id", repr(name), "reserved")
    for service in ("medium", "recorder", "router", "launcher", "spawner-*"):
        assert service in err.problem


@pytest.mark.parametrize("name", ["Medium", "mediums", "r-router", "spawner", "routers"])
def test_robot_ids_only_resembling_a_process_name_are_fine(name):
    assert parse_scenario(demo(robots__3__id=name), "test.toml").robots[3].id == name


def test_reserved_names_cover_every_process_of_the_run():
    assert all(reserved_name(name) for name in (*SERVICE_NAMES, *SERVICES, "router-lab-1", "spawner-12"))


def test_two_beacons_on_one_channel():
    refused(demo(robots__1__channel=1), "robots[1].channel", "already", "A")


def test_beacon_channel_must_be_in_use():
    refused(demo(robots__1__channel=9), "robots[1].channel", "not in channels")


def test_agents_have_no_channel_and_beacons_need_one():
    refused(demo(robots__3__channel=2), "robots[3].channel", "only beacons")
    data = demo()
    del data["robots"][0]["channel"]
    refused(data, "robots[0].channel", "needs a channel")


@pytest.mark.parametrize("missing", [0, 1, 2])
def test_missing_beacon_roles(missing):
    data = demo()
    role = data["robots"][missing]["role"]
    del data["robots"][missing]
    refused(data, "robots", f"no robot has role {role}")


def test_second_beacon_of_a_role():
    refused(demo(robots__1__role="beacon-A"), "robots[1].role", "second beacon-A")


def test_no_agent():
    data = demo()
    data["robots"] = data["robots"][:3]
    refused(data, "robots", "no robot has role agent")


@pytest.mark.parametrize(
    "position, word",
    [([2.0, 0.0, 0.0], "collinear"), ([8.0, 0.0, 0.0], "collinear"), ([4.0, 0.0, 0.0], "coincident"), ([0.0, 0.0, 0.0], "coincident")],
)
def test_degenerate_beacons(position, word):
    refused(demo(robots__2__position=position), "robots", word, "fix no frame")



@pytest.mark.parametrize("position", [[2.0, -3.4641016151377544, 0.0], [2.0, 0.0, 3.0]], ids=["clockwise", "vertical"])
def test_beacons_that_do_not_run_counter_clockwise_seen_from_above_are_refused(position):
    # Mirrored, the beacons' frame has z down: every turn an agent plans goes the wrong way.
    refused(demo(robots__2__position=position), "robots", "counter-clockwise", "C is on the left of A -> B")


def test_a_counter_clockwise_tilted_triangle_is_accepted():
    assert parse_scenario(demo(robots__2__position=[2.0, 3.0, 1.0])).robots[2].position == (2.0, 3.0, 1.0)

def test_unknown_layout():
    refused(demo(robots__3__layout="hexagon"), "robots[3].layout", "unknown layout 'hexagon'", "enhanced")


@pytest.mark.parametrize(
    "layout, word",
    [
        ({"names": ["C", "F"], "positions": [[0, 0, 0]]}, "differ in length"),
        ({"names": ["C", "C"], "positions": [[0, 0, 0], [1, 0, 0]]}, "repeat"),
        ({"names": ["C", "F"], "positions": [[0, 0, 0], [float("inf"), 0, 0]]}, "finite"),
    ],
)
def test_bad_custom_layouts(layout, word):
    refused(demo(layouts={"mine": layout}), "layouts.mine", word)


def test_builtin_layout_names_cannot_be_redefined():
    refused(demo(layouts={"basic": {"names": ["C"], "positions": [[0, 0, 0]]}}), "layouts.basic", "built-in")


def test_surveyed_localizer_needs_the_survey():
    refused(demo(agent__localizer="surveyed"), "agent.localizer", "survey")
    assert parse_scenario(demo(agent__localizer="surveyed", beacons__survey=True)).agent.localizer == "surveyed"


# --- overrides ---------------------------------------------------------------------------------


def test_overrides_by_robot_id_and_by_index():
    scenario = parse_scenario(DEMO, overrides=["robots.r1.position=[1.5, 2.5, 0]", "robots.4.heading_deg=12", "robots.B.channel=3", "robots.C.channel=2"])
    assert scenario.robot("r1").position == (1.5, 2.5, 0.0)
    assert scenario.robots[4].id == "r2" and scenario.robot("r2").heading_deg == 12.0
    assert scenario.beacon_channels == {"A": 1, "B": 3, "C": 2}


def test_override_values_parse_as_toml_or_a_bare_string():
    scenario = load_scenario(
        overrides=["radio.sigma=0.25", "agent.motion.mode=static", 'agent.localizer="paper"', "chatter.enabled=true", "chatter.channels=[1, 3]", "seed=11"]
    )
    assert scenario.radio.sigma == 0.25 and scenario.agent.motion.mode == "static" and scenario.agent.localizer == "paper"
    assert scenario.chatter.enabled is True and scenario.chatter.channels == (1, 3) and scenario.seed == 11


def test_overrides_create_missing_tables():
    scenario = parse_scenario(DEMO, overrides=["beacons.survey=true", "agent.motion.max_step_m=1.5"])
    assert scenario.beacons.survey and scenario.agent.motion.max_step_m == 1.5


def test_overrides_do_not_touch_the_input():
    data = demo()
    out = apply_overrides(data, ["radio.sigma=0.5", "robots.r1.heading_deg=3"])
    assert data == DEMO and out["radio"]["sigma"] == 0.5 and out["robots"][3]["heading_deg"] == 3


@pytest.mark.parametrize(
    "override, path, word",
    [
        ("robots.r9.heading_deg=1", "robots.r9", "no robot"),
        ("robots.17.heading_deg=1", "robots.17", "no robot"),
        ("seed.x=1", "seed.x", "not a table"),
        ("radio.sigma", "radio.sigma", "key.path=value"),
        ("=3", "=3", "key.path=value"),
    ],
)
def test_bad_overrides(override, path, word):
    with pytest.raises(ScenarioError) as info:
        parse_scenario(DEMO, "test.toml", [override])
    assert info.value.path == path and word in info.value.problem


def test_overridden_values_are_validated_like_file_values():
    refused(DEMO, "radio.sigma", "number", overrides=["radio.sigma=loud"])
    refused(DEMO, "radio", "'colour'", overrides=["radio.colour=red"])
    refused(DEMO, "robots[3].radius", overrides=["robots.r1.radius=-1"])


# --- files ------------------------------------------------------------------------------------


def test_missing_file_names_the_file(tmp_path):
    path = tmp_path / "nope.toml"
    with pytest.raises(ScenarioError, match="cannot read") as info:
        load_scenario(path)
    assert info.value.source == str(path) and str(path) in str(info.value)


def test_directory_is_not_a_scenario(tmp_path):
    with pytest.raises(ScenarioError, match="cannot read"):
        load_scenario(tmp_path)


def test_unknown_shipped_name():
    with pytest.raises(ScenarioError, match="no-such-scenario: <top>: no such file or shipped scenario"):
        load_scenario("no-such-scenario")


def test_invalid_toml_names_the_file(tmp_path):
    path = tmp_path / "broken.toml"
    path.write_text("seed = = 7\n")
    with pytest.raises(ScenarioError, match="not valid TOML") as info:
        load_scenario(path)
    assert str(info.value).startswith(f"{path}: ")


def test_errors_in_a_file_name_the_file_and_the_key(tmp_path):
    path = tmp_path / "bad.toml"
    path.write_text(scenario_text("demo").replace("sigma = 0.1", "sigma = -0.1"))
    with pytest.raises(ScenarioError) as info:
        load_scenario(path)
    assert str(info.value) == f"{path}: radio.sigma: must be >= 0, got -0.1"


# --- fuzzing: nothing but ScenarioError escapes ------------------------------------------------

scalars = st.one_of(
    st.none(),
    st.booleans(),
    st.integers(),
    st.integers(-(2**70), 2**70),
    st.floats(),
    st.text(max_size=6),
    st.sampled_from(["webots", "log-distance", "agent", "beacon-A", "enhanced", "static", "A", "r1", "C"]),
)
plain_data = st.recursive(
    scalars,
    lambda children: st.one_of(
        st.lists(children, max_size=4),
        st.dictionaries(st.one_of(st.text(max_size=8), st.integers(-3, 3)), children, max_size=4),
    ),
    max_leaves=16,
)


def key_paths(tp, prefix=()):
    """Every key path the scenario schema knows, robots addressed by index 0..5."""
    paths = []
    for f in fields(tp):
        if f.name == "source":
            continue
        path = (*prefix, f.name)
        paths.append(path)
        sub = {"radio": RadioConfig, "beacons": BeaconsConfig, "agent": AgentConfig, "motion": MotionConfig, "chatter": ChatterConfig,
               "messages": MessagesConfig}.get(f.name)
        if sub is not None and is_dataclass(sub):
            paths += key_paths(sub, path)
    return paths


PATHS = key_paths(Scenario) + [("robots", str(i), f.name) for i in range(6) for f in fields(RobotConfig)]
PATHS += [("robots", str(i)) for i in range(6)] + [("layouts", "x"), ("layouts", "x", "names"), ("layouts", "x", "positions")]


def mutate(data, path, value):
    node = data
    for part in path[:-1]:
        if isinstance(node, list):
            if not (part.isdigit() and int(part) < len(node)):
                return
            node = node[int(part)]
        elif isinstance(node, dict):
            node = node.setdefault(part, {})
        else:
            return
    last = path[-1]
    if isinstance(node, list):
        if last.isdigit() and int(last) < len(node):
            node[int(last)] = value
    elif isinstance(node, dict):
        if value is DELETE:
            node.pop(last, None)
        else:
            node[last] = value


DELETE = object()


def assert_usable(scenario: Scenario):
    """An accepted scenario must give the runtime everything it needs without exceptions."""
    for robot in scenario.robots:
        layout = scenario.layout_of(robot)
        assert np.all(np.isfinite(layout.positions))
        assert all(math.isfinite(v) for v in (*robot.position, robot.heading_deg, robot.radius))
    signal_model(scenario.radio)
    channel_rules(scenario.radio)
    roles = {r.role: r for r in scenario.robots}
    beacon_frame(*(np.array(roles[f"beacon-{x}"].position) for x in "ABC"))
    assert math.isfinite(scenario.dt_s) and scenario.dt_s > 0


@settings(max_examples=200)
@given(st.dictionaries(st.one_of(st.text(max_size=10), st.integers()), plain_data, max_size=5))
def test_arbitrary_data_raises_only_scenario_error(data):
    try:
        assert_usable(parse_scenario(data))
    except ScenarioError:
        pass


@settings(max_examples=300)
@given(st.lists(st.tuples(st.sampled_from(PATHS), st.one_of(plain_data, st.just(DELETE))), min_size=1, max_size=4))
def test_mutated_demo_raises_only_scenario_error(mutations):
    data = copy.deepcopy(DEMO)
    for path, value in mutations:
        mutate(data, path, value)
    try:
        scenario = parse_scenario(data, "fuzz.toml")
    except ScenarioError as exc:
        assert str(exc).startswith("fuzz.toml: ")
        return
    assert_usable(scenario)


@settings(max_examples=150)
@given(st.lists(st.tuples(st.sampled_from(PATHS), st.text(max_size=12)), min_size=1, max_size=3))
def test_arbitrary_override_text_raises_only_scenario_error(items):
    overrides = [".".join(path) + "=" + text for path, text in items]
    try:
        assert_usable(parse_scenario(DEMO, "fuzz.toml", overrides))
    except ScenarioError:
        pass


@pytest.mark.parametrize("target", ["r1", "A", "medium", "recorder"])
def test_only_the_router_can_be_restarted(target):
    # A restarted robot began its fixes at index 0 again and the scorer dropped them as repeats;
    # a restarted recorder truncated the .rrd; a restarted medium began at tick 0 and hung the run.
    refused(demo(), "faults[0].target", "only the router can be restarted", repr(target),
            overrides=[f'faults=[{{tick = 300, action = "restart", target = "{target}"}}]'])
    fault = parse_scenario(demo(), "test.toml", ['faults=[{tick = 300, action = "restart", target = "router"}]']).faults[0]
    assert (fault.action, fault.target) == ("restart", "router")
