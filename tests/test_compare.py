"""slopebal compare: two result files or output folders, value by value."""

import json
import math

import pytest

from slopebal_drake import cli
from slopebal_drake.compare import CompareError, compare_paths, flatten, values_agree

METRICS = {
    "fell": False,
    "fall_time_s": None,
    "realtime_factor": 1.47,
    "metadata": {"git_commit": "a" * 40, "drake": "1.51.1", "python": "3.11.7"},
    "cop_x_range_m": [-0.0243, 0.0206],
    "variants": {"logic": {"recovery_time_s": 2.48, "fell": False, "faults": {}}},
    "scenario": {"name": "experiment_I_slow", "faults": []},
}


def _write(folder, data, name="metrics.json"):
    folder.mkdir(parents=True, exist_ok=True)
    (folder / name).write_text(json.dumps(data))
    return folder


def _changed(**changes):
    data = json.loads(json.dumps(METRICS))
    for path, value in changes.items():
        obj, keys = data, path.split("__")
        for key in keys[:-1]:
            obj = obj[key]
        obj[keys[-1]] = value
    return data


def test_flatten_names_every_leaf_by_its_dotted_path():
    flat = flatten(METRICS)
    assert flat["variants.logic.recovery_time_s"] == 2.48
    assert flat["cop_x_range_m[1]"] == 0.0206
    assert flat["fall_time_s"] is None and flat["variants.logic.faults"] == {}
    assert flat["scenario.faults"] == []
    # 3 top-level leaves + 3 metadata + 2 list items + 3 under variants + 2 under scenario
    assert len(flat) == 3 + 3 + 2 + 3 + 2


@pytest.mark.parametrize(("a", "b", "rtol", "atol", "agree"), [
    (1.0, 1.0 + 0.9e-6, 1e-6, 0.0, True),
    (1.0, 1.0 + 1.1e-6, 1e-6, 0.0, False),
    (0.0, 1e-13, 1e-6, 1e-12, True),  # absolute tolerance near zero
    (0.0, 1e-11, 1e-6, 1e-12, False),
    (math.nan, math.nan, 1e-6, 0.0, True),
    (math.nan, 1.0, 1e-6, 0.0, False),
    (math.inf, math.inf, 1e-6, 0.0, True),
    (3, 3.0, 0.0, 0.0, True),
    (True, 1, 1e-6, 0.0, False),  # a flag is not a number
    ("falls", "falls", 0.0, 0.0, True),
    (None, 0.0, 1e-6, 1.0, False),
])
def test_values_agree_by_the_stated_tolerance(a, b, rtol, atol, agree):
    assert values_agree(a, b, rtol, atol) is agree


def test_identical_runs_agree_but_for_the_machine(tmp_path):
    a = _write(tmp_path / "a", METRICS)
    b = _write(tmp_path / "b", _changed(realtime_factor=0.7, metadata__drake="1.58.0"))
    c = compare_paths(a, b)
    assert c.agree and c.compared == len(flatten(METRICS)) - 4  # realtime_factor, metadata
    assert c.skipped == 4
    assert c.provenance["b"]["drake"] == "1.58.0"


def test_a_value_beyond_the_tolerance_is_listed_with_both_sides(tmp_path):
    a = _write(tmp_path / "a", METRICS)
    b = _write(tmp_path / "b", _changed(variants__logic__recovery_time_s=2.4801,
                                        fell=True, cop_x_range_m=[-0.0243, 0.0206 + 1e-12]))
    c = compare_paths(a, b, rtol=1e-6)
    assert [d.path for d in c.differences] == ["fell", "variants.logic.recovery_time_s"]
    d = c.differences[1]
    assert (d.a, d.b) == (2.48, 2.4801)
    assert d.relative == pytest.approx(1e-4 / 2.4801)
    relaxed = compare_paths(a, b, rtol=1e-3, ignore=("fell",))
    assert relaxed.agree and relaxed.ignored == 1 and relaxed.skipped == 4


def test_paths_on_one_side_only_are_named(tmp_path):
    extra = _changed()
    extra["variants"]["always_update"] = {"fell": True}
    c = compare_paths(_write(tmp_path / "a", METRICS), _write(tmp_path / "b", extra))
    assert not c.agree and not c.differences
    assert c.only_b == ["variants.always_update.fell"] and c.only_a == []


def test_reproduce_folders_are_matched_by_experiment(tmp_path):
    for side in ("a", "b"):
        _write(tmp_path / side / "experiment_II", METRICS)
    _write(tmp_path / "a" / "experiment_III", METRICS)
    _write(tmp_path / "b" / "experiment_II", _changed(fell=True))
    c = compare_paths(tmp_path / "a", tmp_path / "b")
    assert c.only_a == ["experiment_III/metrics.json"]
    assert [d.path for d in c.differences] == ["experiment_II/metrics.json: fell"]


def _bad_json(t):
    (t / "bad.json").write_text("{not json")
    return t / "bad.json"


def _empty(t):
    (t / "empty").mkdir()
    return t / "empty"


@pytest.mark.parametrize(("make", "match"), [
    (lambda t: t / "missing", "does not exist"),
    (_empty, "holds no result file"),
    (_bad_json, "is not JSON"),
    (lambda t: _write(t / "m", {"full": {}}, "margins.json"), "holds no metrics.json"),
])
def test_what_cannot_be_compared_is_one_line(tmp_path, make, match):
    good = _write(tmp_path / "good", METRICS) / "metrics.json"
    with pytest.raises(CompareError, match=match) as info:
        compare_paths(good, make(tmp_path))
    assert "\n" not in str(info.value)


def test_a_file_is_compared_with_the_folder_file_of_its_name(tmp_path):
    a = _write(tmp_path / "a", METRICS)
    b = _write(tmp_path / "b", _changed(fell=True))
    c = compare_paths(a / "metrics.json", b)
    assert [d.path for d in c.differences] == ["fell"]


@pytest.mark.parametrize("rtol", [-1e-6, math.nan, math.inf])
def test_a_bad_tolerance_is_refused_naming_it(tmp_path, rtol):
    a = _write(tmp_path / "a", METRICS)
    with pytest.raises(CompareError, match=r"rtol must be a finite number >= 0"):
        compare_paths(a, a, rtol=rtol)


def test_the_command_exits_0_when_they_agree_and_1_when_they_differ(tmp_path, capsys):
    a = _write(tmp_path / "a", METRICS)
    b = _write(tmp_path / "b", _changed(realtime_factor=0.5))
    assert cli.main(["compare", str(a), str(b)]) == 0
    out = capsys.readouterr().out
    assert "all 9 values agree within rtol 1e-06" in out and "drake 1.51.1" in out
    c = _write(tmp_path / "c", _changed(variants__logic__recovery_time_s=2.6))
    assert cli.main(["compare", str(a / "metrics.json"), str(c / "metrics.json")]) == 1
    out = capsys.readouterr().out
    assert "variants.logic.recovery_time_s" in out and "2.48" in out and "2.6" in out
    assert "1 of 9 values differ" in out
    assert cli.main(["compare", str(a), str(c), "--rtol", "0.1"]) == 0


@pytest.mark.parametrize(("args", "message"), [
    (["compare", "{a}", "{missing}"], "does not exist"),
    (["compare", "{a}", "{a}", "--rtol", "-1"], "argument --rtol"),
])
def test_the_command_reports_bad_input_in_one_line(tmp_path, capsys, args, message):
    a = _write(tmp_path / "a", METRICS)
    argv = [x.format(a=a, missing=tmp_path / "nope") for x in args]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and message in err[0]
