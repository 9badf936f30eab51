"""Sweep specs: parsing, expansion (grid sizes, seeded draws), coupled fields, bad input."""

from __future__ import annotations

import math
from typing import Any

import pytest

from qpfinger.exceptions import ConfigError, UnknownNameError
from qpfinger.scenario.sweep import (
    APPROACH_PRESETS,
    NOMINAL_SIZE,
    VALID_AXES,
    load_sweep,
    parse_sweep,
)

BASE: dict[str, Any] = {
    "finger": "index",
    "duration": 1.0,
    "object": {"shape": "box", "size": [0.02, 0.02, 0.01], "friction": 0.8},
    "approach": {"q_contact": [0.0, 0.6, 0.6, 0.5]},
    "target": {"frame": "normal", "angle": 0.3},
}


def spec(axes: dict[str, Any], **top: Any) -> Any:
    return parse_sweep({"name": "t", "base": BASE, "axes": axes, **top})


def test_grid_is_the_product_of_its_axes_in_file_order() -> None:
    s = spec({"target.angle": [0.1, 0.2, 0.3], "object.friction": {"linspace": [0.4, 1.0, 4]}})
    assert (s.grid_size, s.n, s.size) == (12, 1, 12)
    pts = s.expand()
    assert len(pts) == 12
    assert [p.scenario.target.angle for p in pts[:5]] == [0.1, 0.1, 0.1, 0.1, 0.2]
    assert [round(p.scenario.object.friction, 6) for p in pts[:4]] == [0.4, 0.6, 0.8, 1.0]
    assert len({p.scenario.name for p in pts}) == 12
    assert all(p.scenario.seed == 0 for p in pts)  # the base's: only the axes change


def test_random_draws_are_reproducible_and_seeded() -> None:
    axes = {
        "object.friction": {"uniform": [0.3, 1.2]},
        "sensor.rate_hz": {"loguniform": [100.0, 1000.0]},
        "seed": {"randint": [0, 9]},
        "finger": {"choice": ["index", "thumb"]},
    }
    a = [p.scenario for p in spec(axes, n=50, seed=3).expand()]
    b = [p.scenario for p in spec(axes, n=50, seed=3).expand()]
    c = [p.scenario for p in spec(axes, n=50, seed=4).expand()]
    assert a == b
    assert [x.object.friction for x in a] != [x.object.friction for x in c]
    assert all(0.3 <= x.object.friction <= 1.2 for x in a)
    assert all(100.0 <= x.sensor.rate_hz <= 1000.0 for x in a)
    assert {x.seed for x in a} <= set(range(10)) and len({x.seed for x in a}) > 3
    assert {x.finger for x in a} == {"index", "thumb"}
    # another axis does not change the draws of the others (one generator per axis)
    more = spec({**axes, "target.angle": {"uniform": [0.0, 0.5]}}, n=50, seed=3).expand()
    assert [p.scenario.object.friction for p in more] == [x.object.friction for x in a]
    # --seed: other draws, and every scenario seed offset
    d = spec(axes, n=50, seed=3).expand(seed=7)
    assert [p.scenario.object.friction for p in d] != [x.object.friction for x in a]


def test_grid_points_share_the_random_draws() -> None:
    s = spec({"finger": ["index", "thumb"], "object.friction": {"uniform": [0.3, 1.2]}}, n=5)
    pts = s.expand()
    assert s.size == 10 and len(pts) == 10
    first = [p.scenario.object.friction for p in pts if p.grid_point == 0]
    second = [p.scenario.object.friction for p in pts if p.grid_point == 1]
    assert first == second  # common random numbers
    assert [p.sample for p in pts[:5]] == [0, 1, 2, 3, 4]


def test_coupled_fields_follow_their_axes() -> None:
    s = spec(
        {
            "finger": ["index", "thumb"],
            "approach.contact_location": ["pad_centre", "side"],
            "object.shape": ["sphere", "capsule"],
            "object.size_scale": [0.5],
            "control.friction_estimate_scale": [0.9],
        }
    )
    for p in s.expand():
        sc = p.scenario
        preset = APPROACH_PRESETS[(sc.finger, str(sc.approach.contact_location))]
        assert sc.approach.q_contact == preset["q_contact"]
        assert sc.approach.q_target == preset.get("q_target")
        nominal = NOMINAL_SIZE[sc.object.shape]
        assert sc.object.size == pytest.approx([0.5 * x for x in nominal])
        assert sc.control.friction_estimate == pytest.approx(0.9 * 0.8)


def test_a_paired_axis_sets_its_fields_together() -> None:
    contact = [
        {"finger": "index", "approach.q_contact": [0.0, 0.5, 0.6, 0.6]},
        {"finger": "thumb", "approach": {"q_contact": [1.0, 0.3, 0.4, 0.4]}},
    ]
    s = spec({"contact": contact, "target.angle": [0.1, 0.2]})
    pts = s.expand()
    assert s.size == 4
    assert set(s.swept_fields) == {"finger", "approach.q_contact", "target.angle"}
    assert [(p.scenario.finger, p.scenario.approach.q_contact[0]) for p in pts] == [
        ("index", 0.0),
        ("index", 0.0),
        ("thumb", 1.0),
        ("thumb", 1.0),
    ]
    r = spec({"contact": {"choice": contact}}, n=20).expand()
    assert {p.scenario.finger for p in r} == {"index", "thumb"}


def test_base_from_a_suite_scenario_with_overrides() -> None:
    s = parse_sweep(
        {
            "base": {"suite": "default", "scenario": "thumb_flat_pad", "duration": 2.0},
            "axes": {"target.angle": [0.1]},
        }
    )
    sc = s.expand()[0].scenario
    assert sc.finger == "thumb" and sc.duration == 2.0 and sc.seed == 11


@pytest.mark.parametrize("name", ["random", "angle_friction", "contact_shape"])
def test_shipped_sweeps_expand(name: str) -> None:
    s = load_sweep(name)
    pts = s.expand()
    assert len(pts) == s.size > 0
    if name == "random":
        assert s.size == 200
        sc = [p.scenario for p in pts]
        assert {x.finger for x in sc} == {"index", "middle", "ring", "thumb"}
        assert {x.object.shape for x in sc} == {"box", "cylinder", "sphere", "capsule"}
        fn = [x.target.normal_force for x in sc]
        assert 0.2 <= min(fn) < 0.4 and 2.8 < max(fn) <= 3.0
        rate = [x.sensor.rate_hz for x in sc]
        assert min(rate) >= 100 and max(rate) <= 1000
        assert max(x.sensor.latency_s for x in sc) <= 0.02
        assert {x.sensor.calibration for x in sc} == {"none", "ideal", "reference", "in_situ"}


# -- bad input ---------------------------------------------------------------------------
def test_an_unknown_axis_lists_the_valid_ones() -> None:
    with pytest.raises(ConfigError, match=r"unknown axis 'target\.angel'") as exc:
        spec({"target.angel": [0.1]})
    assert "target.angle" in str(exc.value) and "object.size_scale" in str(exc.value)
    with pytest.raises(ConfigError, match=r"unknown axis 'object\.colour'"):
        spec({"pair": [{"object.colour": 1}]})
    assert "name" not in VALID_AXES


@pytest.mark.parametrize(
    ("axes", "what"),
    [
        ({"target.normal_force": {"uniform": [0.2, 5.0]}}, "normal_force"),
        ({"target.normal_force": [0.5, -1.0]}, "normal_force"),
        ({"sensor.rate_hz": {"choice": [150.0, 5000.0]}}, "rate_hz"),
        ({"finger": ["index", "pinky"]}, "finger"),
        ({"object.size_scale": [0.0]}, "size_scale"),
        ({"object.shape": ["sphere"], "object.size": [[0.02, 0.02]]}, "box takes 3"),
    ],
)
def test_values_outside_the_schema_are_refused_before_anything_runs(
    axes: dict[str, Any], what: str
) -> None:
    with pytest.raises(ConfigError, match=what):
        spec(axes)


@pytest.mark.parametrize(
    ("doc", "what"),
    [
        ({"axes": {"target.angle": []}}, "empty grid"),
        ({"axes": {"finger": {"choice": []}}}, "empty choice"),
        ({"axes": {}}, "at least one axis"),
        ({"axes": {"target.angle": {"uniform": [0.1, 0.2]}}}, "need n"),
        ({"axes": {"target.angle": [0.1]}, "n": 3}, "no axis is random"),
        ({"axes": {"target.angle": 0.1}}, "fixed value"),
        ({"axes": {"target.angle": {"uniform": [0.3, 0.1]}}, "n": 2}, "lo <= hi"),
        ({"axes": {"target.angle": {"normal": [0.0, 1.0]}}}, "one of linspace"),
        ({"axes": {"target.angle": [0.1]}, "sweep": 1}, "unknown top-level"),
        (
            {"axes": {"finger": ["index"], "pair": [{"finger": "thumb"}]}},
            "set by two axes",
        ),
    ],
)
def test_malformed_specs_say_why(doc: dict[str, Any], what: str) -> None:
    with pytest.raises(ConfigError, match=what):
        parse_sweep({"name": "t", "base": BASE, **doc})


def test_a_bad_base_is_refused() -> None:
    with pytest.raises(ConfigError, match="needs a \\[base\\]"):
        parse_sweep({"axes": {"target.angle": [0.1]}})
    with pytest.raises(UnknownNameError, match="index_flat_pad"):
        parse_sweep(
            {"base": {"suite": "default", "scenario": "nope"}, "axes": {"target.angle": [0.1]}}
        )
    with pytest.raises(ConfigError, match="duration"):
        parse_sweep({"base": {**BASE, "duration": -1.0}, "axes": {"target.angle": [0.1]}})


def test_the_expanded_scenarios_round_trip_as_a_suite(tmp_path: Any) -> None:
    from qpfinger.scenario import load_suite
    from qpfinger.scenario.sweep import suite_toml

    s = load_sweep("random")
    pts = s.expand()[:20]
    path = tmp_path / "scenarios.toml"
    path.write_text(suite_toml(s.name, pts, s.description))
    suite = load_suite(path)
    assert list(suite.scenarios) == [p.scenario for p in pts]


def test_nominal_sizes_fit_their_shapes() -> None:
    from qpfinger.scenario.schema import SIZE_COUNT

    assert {k: len(v) for k, v in NOMINAL_SIZE.items()} == SIZE_COUNT
    assert all(math.isfinite(x) and x > 0 for v in NOMINAL_SIZE.values() for x in v)
