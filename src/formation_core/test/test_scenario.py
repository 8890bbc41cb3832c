"""Scenario files: the shipped ones load, bad ones are rejected with the key, the value and what is allowed."""

import copy

import pytest
import yaml

from formation_core import scenario as S
from formation_core.errors import ConfigError

pytestmark = pytest.mark.unit


@pytest.fixture(scope="module")
def paper_raw():
    return yaml.safe_load(S.resolve("paper").read_text())


def test_the_paper_scenario_is_table_1(paper_raw):
    sc = S.load("paper")
    assert sc.ids == (1, 2, 3, 4, 5, 6) and sc.duration_s == 220.0
    assert [(f.uav, f.time_s, f.kind) for f in sc.failures] == [(1, 85.0, "stop"), (5, 135.0, "stop")]
    assert [t.start_s for t in sc.turns] == [50.0, 110.0, 170.0]
    assert all(t.duration_s == pytest.approx(7.5) for t in sc.turns)
    assert sc.vehicle.v_c_max_m_s == 5.0 and sc.vehicle.omega_c_max_rad_s == 1.0
    assert sc.fdi.buffer_s == 5.0 and sc.fdi.detect_range_m == 20.0 and sc.fdi.method == "conformance"


def test_every_shipped_scenario_loads():
    names = [p.stem for p in S.scenarios_dir().glob("*.yaml") if not p.stem.endswith(".thresholds")]
    assert "paper" in names and len(names) >= 2
    for name in names:
        assert S.load(name).ids


def mutate(raw, path, value):
    out = copy.deepcopy(raw)
    node = out
    for k in path[:-1]:
        node = node[k]
    if value is KeyError:
        del node[path[-1]]
    else:
        node[path[-1]] = value
    return out


@pytest.mark.parametrize("path, value, words", [
    (("gains", "beta"), -1.0, ["gains.beta", "-1.0", "> 0"]),
    (("graph", "receive_from", 2), [1, 9], ["graph.receive_from.2", "9", "UAV ids"]),
    (("failures", 0, "time_s"), 500.0, ["failures[0].time_s", "500.0", "duration_s"]),
    (("failures", 0, "kind"), "explode", ["failures[0].kind", "explode", "stop"]),
    (("graph", "receive_from", 6), KeyError, ["graph.receive_from", "missing [6]"]),
    (("vehicle", "d_m"), "half", ["vehicle.d_m", "half", "finite number"]),
    (("fdi", "method"), "magic", ["fdi.method", "magic", "residual"]),
    (("timing", "physics_substeps"), 0, ["timing.physics_substeps", "0", "1 to 100"]),
    (("fdi", "bufer_s"), 5.0, ["fdi.bufer_s", "unknown key", "buffer_s"]),
    (("uavs", 0, "slot"), [1.0], ["uavs[0].slot", "[1.0]", "[x, y]"]),
    # two UAVs on one slot, and a formation faster than the UAVs may fly, were taken
    (("uavs", 3, "slot"), [7.0, 0.0], ["uavs[3].slot: got [7.0, 0.0]", "a slot of its own (UAV 3 has this one)"]),
    (("formation", "speed_m_s"), 6.0, ["formation.speed_m_s: got 6.0", "to the command limit "
                                       "vehicle.v_c_max_m_s = 5"]),
])
def test_a_bad_scenario_names_the_key_the_value_and_what_is_allowed(paper_raw, tmp_path, path, value, words):
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(mutate(paper_raw, path, value)))
    (tmp_path / "paper.thresholds.yaml").write_text(S.resolve("paper").with_name("paper.thresholds.yaml").read_text())
    with pytest.raises(ConfigError) as err:
        S.load(str(bad))
    for w in words:
        assert w in str(err.value)


def test_a_slot_count_that_does_not_match_the_graph_is_rejected(paper_raw, tmp_path):
    raw = copy.deepcopy(paper_raw)
    raw["uavs"] = raw["uavs"][:5]
    bad = tmp_path / "bad.yaml"
    bad.write_text(yaml.safe_dump(raw))
    with pytest.raises(ConfigError, match="receive_from"):
        S.load(str(bad), require_thresholds=False)


def test_a_missing_threshold_file_says_how_to_make_it(paper_raw, tmp_path):
    f = tmp_path / "mine.yaml"
    f.write_text(yaml.safe_dump(paper_raw))
    with pytest.raises(ConfigError, match="scripts/formation calibrate"):
        S.load(str(f))


def test_fail_option_parses_and_rejects():
    f = S.parse_fail_option("3@62.5:stop", (1, 2, 3))
    assert (f.uav, f.time_s, f.kind) == (3, 62.5, "stop")
    assert S.parse_fail_option("2@10", (1, 2)).kind == "stop"
    with pytest.raises(ConfigError, match="UAV@TIME"):
        S.parse_fail_option("three@now", (1, 2, 3))
    with pytest.raises(ConfigError, match="one of the scenario's UAV ids"):
        S.parse_fail_option("7@1", (1, 2, 3))


def test_overrides_are_validated_again():
    sc = S.load("paper")
    short = sc.with_overrides(duration_s=100.0)  # UAV 5 fails at 135 s: left out, not an error
    assert [f.uav for f in short.failures] == [1] and [f.uav for f in short.left_out] == [5]
    with pytest.raises(ConfigError, match="duration_s"):  # an explicit failure must be in the flight
        sc.with_overrides(duration_s=100.0, failures=[S.Failure(5, 135.0, "stop")])
    with pytest.raises(ConfigError, match=r"--duration \(duration_s\): got nan"):
        sc.with_overrides(duration_s=float("nan"))
    assert not sc.with_overrides(fdi=False).fdi.enabled
    assert sc.with_overrides(method="paper").fdi.method == "paper"


def _paper_text_with(tmp_path, old: str, new: str):
    text = S.resolve("paper").read_text()
    assert old in text
    path = tmp_path / "edited.yaml"
    path.write_text(text.replace(old, new, 1))
    (tmp_path / "paper.thresholds.yaml").write_text((S.scenarios_dir() / "paper.thresholds.yaml").read_text())
    return path


def test_a_key_given_twice_is_refused_naming_it_and_both_lines(tmp_path):
    """PyYAML keeps the last of two equal keys without a word: a hand-edited scenario flew the other value."""
    text = S.resolve("paper").read_text()
    line = next(i for i, s in enumerate(text.splitlines(), 1) if s.startswith("  position_sigma_m:"))
    path = _paper_text_with(tmp_path, "  position_sigma_m: 0.0", "  position_sigma_m: 0.0\n  position_sigma_m: 0.2")
    with pytest.raises(ConfigError, match=rf"not valid YAML: the key 'position_sigma_m' is given twice in one "
                                          rf"mapping \(lines {line} and {line + 1}\); give it once"):
        S.load(str(path))
    assert S.parse_yaml("a: {x: 1}\nb: {x: 1}\n") == {"a": {"x": 1}, "b": {"x": 1}}  # equal keys of two mappings
    with pytest.raises(yaml.YAMLError, match="'x' is given twice"):
        S.parse_yaml("a: {x: 1, x: 2}")  # on one line too
    # a merge key's keys may be given again beside it: what `<<: *defaults` is for (it broke the loader once)
    assert S.parse_yaml("d: &d {a: 1, b: 2}\ne:\n  <<: *d\n  b: 3\n") == {"d": {"a": 1, "b": 2}, "e": {"a": 1, "b": 3}}
    with pytest.raises(yaml.YAMLError, match="'a' is given twice in one mapping \\(lines 2 and 4\\)"):
        S.parse_yaml("e:\n  a: 1\n  <<: {a: 2}\n  a: 3\n")


# the last three are controls, read as numbers before the loader too; ``._e1`` stays text (float() refuses it)
@pytest.mark.parametrize("written, value", [("1e-3", 1e-3), ("1.0e300", 1e300), ("2E+1", 20.0), (".5e1", 5.0),
                                            ("._e1", "._e1"), ("-1.5e-2", -1.5e-2), ("0.25", 0.25), ("3", 3)])
def test_a_number_with_an_exponent_is_a_number_as_yaml_1_2_reads_it(written, value):
    """YAML 1.1 (PyYAML) reads ``1e-3`` and ``1.0e300`` as strings, so ``sigma_m: 1e-3`` was refused as "got
    '1e-3'"."""
    got = S.parse_yaml(f"v: {written}")["v"]
    assert got == value and type(got) is type(value)


def test_a_scenario_takes_an_exponent_as_a_number_and_a_quoted_one_as_text(tmp_path):
    assert S.load(str(_paper_text_with(tmp_path, "  sigma_m: 0.1 ", "  sigma_m: 5e-2 "))).ranging.sigma_m == 0.05
    with pytest.raises(ConfigError, match=r"ranging.sigma_m: got 1e\+300; allowed: a noise in \[0, 10\]"):
        S.load(str(_paper_text_with(tmp_path, "  sigma_m: 0.1 ", "  sigma_m: 1.0e300 ")))
    with pytest.raises(ConfigError, match="ranging.sigma_m: got '5e-2'"):  # quoted: a string, as ever
        S.load(str(_paper_text_with(tmp_path, "  sigma_m: 0.1 ", "  sigma_m: '5e-2' ")))
