"""Shared pattern cases: every kind, composites and the shipped scripts."""

from pathlib import Path

import numpy as np

import sdf_fracture as sf

ROOT = Path(__file__).resolve().parents[2]
SCRIPTS = sorted((ROOT / "patterns").glob("*.py"))


def base_kinds():
    img = np.zeros((12, 10), int)
    img[3:9, 2:7] = 1
    img[5:7, 0:10] = 2
    img[:, 8:] = 3
    return {
        "voronoi": sf.voronoi(sf.uniform_seeds(60, (-1, -1, -1), (1, 1, 1), seed=1)),
        "voronoi_impact": sf.voronoi(sf.impact_seeds(80, 1.0, falloff=2.0, inner_radius=0.1, seed=2)),
        "voronoi_clustered": sf.voronoi(sf.clustered_seeds(6, 5, (-1, -1, -1), (1, 1, 1), 0.1, seed=3)),
        "voronoi_in_region": sf.voronoi(sf.seeds_in(sf.torus(0.7, 0.25), 30, seed=4)),
        "voronoi_coplanar": sf.voronoi(np.c_[np.random.default_rng(5).uniform(-1, 1, (70, 2)), np.zeros(70)]),
        "voronoi_collinear": sf.voronoi(np.c_[np.linspace(-1, 1, 9), np.zeros(9), np.zeros(9)]),
        "slices": sf.slices(6, 0.3, axis="x", jitter=0.5, tilt=0.2, seed=1),
        "bricks": sf.bricks(5, 6, (0.4, 0.2), jitter=0.3, seed=2),
        "radial": sf.radial(4, [6, 8, 10, 12], radius=1.2, seed=3),
        "radial_one_wedge": sf.radial(2, [1, 3], radius=1.0, seed=4),
        "cutout": sf.cutout(img, 1.4),
    }


def composites():
    vor = sf.voronoi(sf.uniform_seeds(30, (-1, -1, -1), (1, 1, 1), seed=8))
    return {
        "placed": vor.placed(at=(0.3, 0.1, 0.0), normal=(1, 1, 0), rotation="random", scale=0.7, seed=4),
        "within": vor.within(sf.sphere(0.8)),
        "refined": vor.refine([0, 3], sf.slices(3, 0.2)),
        "refined_twice": vor.refine([1], sf.radial(2, 4)).refine([2, 31], sf.bricks(2, 2)),
    }


def scripts():
    return {p.stem: sf.load_pattern(p) for p in SCRIPTS}


def all_patterns():
    out = dict(base_kinds())
    out.update(composites())
    out.update({f"script_{k}": v for k, v in scripts().items()})
    return out
