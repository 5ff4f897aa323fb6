"""Shared cases of the conformance suite: every node type and 220 seeded
random compositions, evaluated on one shared set of points."""

import numpy as np

from sdf_fracture.testing import node_zoo, random_shape

DOMAIN = 2.0  # points fill [-DOMAIN, DOMAIN]^3
SCENE_SIZE = 2 * DOMAIN
N_RANDOM = 220


def cases():
    zoo = node_zoo()
    rng = np.random.default_rng(2024)
    out = list(zoo.items())
    for i in range(N_RANDOM):
        out.append((f"random{i:03d}", random_shape(rng, depth=int(rng.integers(2, 7)))))
    return out


CASES = cases()
IDS = [name for name, _ in CASES]
SHAPES = dict(CASES)
POINTS = np.random.default_rng(7).uniform(-DOMAIN, DOMAIN, (20000, 3))
