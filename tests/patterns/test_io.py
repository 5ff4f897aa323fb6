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


def _file(tmp_path, root_nodes):
    data = {"format": "sdf_fracture.pattern", "version": 1, "nodes": root_nodes, "root": len(root_nodes) - 1}
    path = tmp_path / "crafted.json"
    path.write_text(json.dumps(data))
    return path


def _sphere(r=0.3, x=0.0):
    return {"type": "Sphere", "params": [x, 0, 0, r], "static": [], "children": []}


@pytest.mark.parametrize(
    "nodes, words",
    [
        # a repeated child that does not fit its cell would claim exactness falsely
        (
            [
                _sphere(0.3, 0.9),
                {"type": "Repeat", "params": [1, 1, 1, -1e9, 0, 0, 1e9, 0, 0], "static": [1], "children": [0]},
                {"type": "Voronoi", "params": [0, 0, 0], "static": [], "children": []},
                {"type": "Within", "params": [1.0, 1.0], "static": [], "children": [2, 1]},
            ],
            "does not fit in a cell",
        ),
        # a tampered twist Jacobian bound would break the Lipschitz claim
        (
            [
                {"type": "Box", "params": [0, 0, 0, 0.5, 0.5, 0.5, 0], "static": [], "children": []},
                {"type": "Twist", "params": [10.0, 0.7071067811865476, 1e-3], "static": [], "children": [0]},
            ],
            "Twist",
        ),
        (
            [
                {
                    "type": "BoxCells",
                    "params": [-1e30, -1e30, -1e30, 1, 1e30, 1e30, 0, -1e30, -1e30, 1e30, 1e30, 1e30],
                    "static": [],
                    "children": [],
                }
            ],
            "overlaps",
        ),
        (
            [
                {
                    "type": "BoxCells",
                    "params": [-1e30, -1e30, -1e30, 0, 1e30, 1e30, 1, -1e30, -1e30, 1e30, 1e30, 1e30],
                    "static": [],
                    "children": [],
                }
            ],
            "gaps",
        ),
        (
            [{"type": "Cutout", "params": [-1e30, -1e30, -1e30, 1e30, 1e30, 1e30, 2], "static": [], "children": []}],
            "labels must be the integers 0..k-1",
        ),
        ([{"type": "Sectors", "params": [0, 1e30, 0, 3.0], "static": [], "children": []}], "cover the circle"),
        ([{"type": "Voronoi", "params": [10**400, 0, 0], "static": [], "children": []}], "finite"),
    ],
)
def test_crafted_files_are_rejected(tmp_path, nodes, words):
    with pytest.raises(ValueError) as err:
        sf.load_pattern(_file(tmp_path, nodes))
    assert words in str(err.value)


def test_nested_repeats_cannot_explode(tmp_path):
    nodes = [_sphere(0.01)]
    for i in range(12):
        period = 0.05 * 3**i
        nodes.append({"type": "Repeat", "params": [period] * 3 + [-1] * 3 + [1] * 3, "static": [7], "children": [i]})
    nodes += [
        {"type": "Voronoi", "params": [0, 0, 0], "static": [], "children": []},
        {"type": "Within", "params": [1.0, 1.0], "static": [], "children": [len(nodes), len(nodes) - 1]},
    ]
    with pytest.raises(ValueError, match="more than"):
        sf.load_pattern(_file(tmp_path, nodes))


def test_deeply_nested_json_is_a_value_error(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text("[" * 200_000)
    with pytest.raises(ValueError, match="malformed JSON"):
        sf.load_pattern(path)
