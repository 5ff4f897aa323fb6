"""Generated marching-cubes tables: every crossing edge on exactly one loop,
loops closed and oriented outward, fans within the classic 5 triangles."""

import numpy as np

from sdf_fracture.meshing import tables


def _inside(config):
    return [(config >> c) & 1 == 1 for c in range(8)]


def test_every_crossing_edge_lies_on_one_loop():
    for config in range(256):
        ins = _inside(config)
        for k, (a, b) in enumerate(tables.EDGES):
            assert (tables.EDGE_LOOP[config, k] >= 0) == (ins[a] != ins[b]), (config, k)
        on_loops = tables.EDGE_LOOP[config][tables.EDGE_LOOP[config] >= 0]
        assert set(on_loops.tolist()) == set(range(tables.LOOP_COUNT[config]))


def test_fans_face_away_from_the_inside_corners():
    corner = [np.array([c & 1, (c >> 1) & 1, (c >> 2) & 1], float) for c in range(8)]

    def mid(k):
        a, b = tables.EDGES[k]
        return (corner[a] + corner[b]) / 2

    for c in range(8):
        for config, sign in ((1 << c, 1.0), (255 ^ (1 << c), -1.0)):
            # one inside corner: facing away from it; one outside: towards it
            for j in range(tables.TRI_COUNT[config]):
                p0, p1, p2 = (mid(k) for k in tables.TRIS[config, 3 * j : 3 * j + 3])
                n = np.cross(p1 - p0, p2 - p0)
                assert sign * (n @ ((p0 + p1 + p2) / 3 - corner[c])) > 0, config
    assert tables.MAX_TRIS == 5 and tables.TRI_COUNT[0] == tables.TRI_COUNT[255] == 0


def test_ambiguous_faces_separate_the_inside_corners():
    # two diagonal inside corners on one face, nothing else: two loops
    assert tables.LOOP_COUNT[0b00001001] == 2
    # their complement joins the inside corners through the face: one loop
    assert tables.LOOP_COUNT[0b11110110] == 1


def test_fan_diagonals_never_join_two_points_of_one_face():
    for config in range(256):
        loops = tables._loops(config)
        segments = {frozenset((lp[i], lp[(i + 1) % len(lp)])) for lp in loops for i in range(len(lp))}
        tri = tables.TRIS[config][: 3 * tables.TRI_COUNT[config]].reshape(-1, 3)
        for t in tri.tolist():
            for a, b in ((t[0], t[1]), (t[1], t[2]), (t[2], t[0])):
                if tables._faces_of_edge(a) & tables._faces_of_edge(b):
                    assert frozenset((a, b)) in segments, config


def test_dual_tables_join_faces_only_where_ambiguous():
    for config in range(256):
        for join in range(64):
            if join & ~int(tables.AMBIGUOUS[config]):
                assert tables.DUAL_LOOP_COUNT[64 * config + join] == 0
    # joining an ambiguous face merges the two corner loops of case 0b1001
    assert tables.DUAL_LOOP_COUNT[64 * 0b00001001 + 0] == 2
    amb = int(tables.AMBIGUOUS[0b00001001])
    assert tables.DUAL_LOOP_COUNT[64 * 0b00001001 + amb] == 1


def test_the_shipped_tables_are_a_fresh_build():
    fresh = tables.build_tables()
    assert tables.SHIPPED.is_file()
    with np.load(tables.SHIPPED) as shipped:
        assert sorted(shipped.files) == sorted(tables.NAMES)
        for name in tables.NAMES:
            assert shipped[name].dtype == fresh[name].dtype, name
            np.testing.assert_array_equal(shipped[name], fresh[name], err_msg=name)
            np.testing.assert_array_equal(getattr(tables, name), fresh[name], err_msg=name)
    assert tables.MAX_TRIS == fresh["TRIS"].shape[1] // 3
