"""Material presets: named, checked, tunable, each with its pattern family."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.destruction import MATERIALS, Material, material


def test_presets():
    assert {"glass", "ceramic", "stone", "concrete", "wood"} <= set(MATERIALS)
    for m in MATERIALS.values():
        assert m.compressive_strength >= m.tensile_strength > 0
        assert m.toughness > 0 and m.density > 0
    assert material("glass") is MATERIALS["glass"]
    assert sf.material("wood").pattern == "slices"


def test_unknown_preset_names_the_presets():
    with pytest.raises(ValueError, match="unknown material 'rubber'.*concrete"):
        material("rubber")


@pytest.mark.parametrize(
    "field", ["density", "toughness", "tensile_strength", "compressive_strength", "shear_strength"]
)
def test_non_positive_strengths_refused(field):
    with pytest.raises(ValueError, match=field):
        MATERIALS["stone"].replace(**{field: -1.0})
    with pytest.raises(ValueError, match=field):
        MATERIALS["stone"].replace(**{field: float("nan")})


def test_replace_checks_fields():
    soft = MATERIALS["concrete"].replace(tensile_strength=1e3)
    assert soft.tensile_strength == 1e3 and soft.density == MATERIALS["concrete"].density
    with pytest.raises(ValueError, match="no field colour"):
        MATERIALS["concrete"].replace(colour=1)
    with pytest.raises(ValueError, match="pattern must be one of"):
        Material("x", 1, 1, 1, 1, 1, 1, pattern="hexagons")


@pytest.mark.parametrize("name", sorted(MATERIALS))
def test_pattern_for_cuts_the_box(name):
    lo, hi = np.array([-0.2, -0.1, -0.3]), np.array([0.2, 0.1, 0.3])
    p = MATERIALS[name].pattern_for(lo, hi, 8, seed=1)
    assert isinstance(p, sf.Pattern)
    pts = np.random.default_rng(0).uniform(lo, hi, size=(4000, 3))
    cells = np.unique(p.cell_of(pts))
    assert len(cells) >= 3
