"""Pattern scripts and the safe JSON format."""

import json

import numpy as np
import pytest
from cases import SCRIPTS, all_patterns

import sdf_fracture as sf


def test_there_are_at_least_six_documented_scripts():
    assert len(SCRIPTS) >= 6
    for path in SCRIPTS:
        text = path.read_text()
        assert text.startswith('"""') and "def pattern(" in text


@pytest.mark.parametrize("name", list(all_patterns()))
def test_json_round_trip_is_the_same_pattern(name, tmp_path):
    pattern = all_patterns()[name]
    path = sf.save_pattern(pattern, tmp_path / f"{name}.json")
    loaded = sf.load_pattern(path)
    assert loaded is pattern  # hash-consing: the same structure and numbers
    p = np.random.default_rng(0).uniform(-1, 1, (500, 3))
    np.testing.assert_array_equal(loaded.cell_of(p), pattern.cell_of(p))


def test_script_parameters_are_keywords():
    a = sf.load_pattern("patterns/rock.py", cells=20, seed=1)
    assert a.n_cells == 20
    with pytest.raises(ValueError, match="unknown parameter"):
        sf.load_pattern("patterns/rock.py", colour="red")


def _good():
    return sf.patterns.to_json(sf.voronoi(sf.uniform_seeds(5, (-1, -1, -1), (1, 1, 1), seed=0)).placed(at=(1, 0, 0)))


@pytest.mark.parametrize(
    "mutate, words",
    [
        (lambda d: d.update(format="other"), "not an sdf_fracture pattern file"),
        (lambda d: d.update(version=99), "unsupported pattern file version"),
        (lambda d: d.update(nodes=[]), "non-empty list"),
        (lambda d: d["nodes"][0].update(type="os.system"), "unknown node type"),
        (lambda d: d["nodes"][0].update(params=[0.0, 1.0]), "wrong number of params"),
        (lambda d: d["nodes"][0]["params"].__setitem__(0, "1; rm -rf"), "params must be a list of numbers"),
        (lambda d: d["nodes"][1].update(children=[5]), "children must be indices of earlier nodes"),
        (lambda d: d["nodes"][1]["params"].__setitem__(12, -1.0), "must be > 0"),
        (lambda d: d["nodes"][1]["params"].__setitem__(3, 7.0), "not a proper rotation"),
        (lambda d: d.update(root=7), "'root' must be the index"),
    ],
)
def test_malformed_files_raise_value_error(mutate, words, tmp_path):
    data = _good()
    mutate(data)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(data))
    with pytest.raises(ValueError) as err:
        sf.load_pattern(path)
    assert words in str(err.value)


def test_non_finite_and_broken_json(tmp_path):
    path = tmp_path / "nan.json"
    path.write_text(json.dumps(_good()).replace("1.0", "NaN", 1))
    with pytest.raises(ValueError, match="finite"):
        sf.load_pattern(path)
    path.write_text("{not json")
    with pytest.raises(ValueError, match="malformed JSON"):
        sf.load_pattern(path)
    with pytest.raises(ValueError, match="does not exist"):
        sf.load_pattern(tmp_path / "missing.json")


def test_save_is_atomic(tmp_path, monkeypatch):
    target = tmp_path / "p.json"
    sf.save_pattern(sf.slices(3, 0.2), target)
    before = target.read_text()

    def boom(*args, **kwargs):
        raise OSError("disk full")

    monkeypatch.setattr("os.replace", boom)
    with pytest.raises(OSError):
        sf.save_pattern(sf.slices(4, 0.2), target)
    assert target.read_text() == before
    assert not list(tmp_path.glob(".*.tmp"))
