"""Breaking during the simulation, each a small scene run deterministically:
an anchored wall stands, a hit takes out only its region, a pillar shot at
its base falls, a vase breaks when dropped from 1 m and not from 0.1 m,
damage adds up, nothing gains energy, the body budget holds."""

import numpy as np
import pytest

import sdf_fracture as sf
from sdf_fracture.destruction import DestructionWorld
from sdf_fracture.destruction.structures import structure


@pytest.fixture(scope="module")
def wall():
    return structure("wall")


@pytest.fixture(scope="module")
def pillar():
    return structure("pillar")


@pytest.fixture(scope="module")
def vase():
    return structure("vase")


def _world(s, **kw):
    kw.setdefault("anchors", s.anchors)
    return DestructionWorld(s.fracture, s.material, **kw)


def _centres(world: DestructionWorld) -> np.ndarray:
    t = world.transforms()
    c = np.array([ch.com for ch in world._chunks])
    return np.einsum("kij,kj->ki", t[:, :3, :3], c) + t[:, :3, 3]


def test_structures_hold_together(wall, vase):
    # every chunk is bonded to the rest, thin cells meshed apart included
    tower = structure("tower")
    assert tower.fracture.fragments and tower.fracture.remeshed["cells"]  # it has such cells
    for s in (wall, vase, tower):
        g = sf.destruction.SupportGraph.from_fracture(s.fracture)
        assert len(g.components(np.arange(g.n_nodes), np.ones(g.n_bonds, bool))) == 1
    with _world(tower) as w:
        for _ in range(120):
            w.step()
        assert w.stats["bodies"] == 1 and not w.events  # masonry stands under its own weight
        w.hit((-0.4, -0.125, 0.3), (0, 1, 0), 400.0)  # shot at a post's foot, the lintel breaks off
        for _ in range(150):
            w.step()
        assert any(e.cause == "stress" for e in w.events)


def test_anchored_wall_stands_for_5_s(wall):
    with _world(wall) as w:
        before = _centres(w)
        for _ in range(300):
            w.step()
        assert np.abs(_centres(w) - before).max() < 1e-9
        assert not w.events and w.stats["static"] == 1
    # unanchored, the same wall is one free body that stays put on the ground
    with _world(wall, anchors=None) as w:
        for _ in range(120):
            w.step()
        assert w.stats["bodies"] == 1 and not w.events


def test_hit_takes_out_only_the_hit_region(wall):
    point = np.array([0.0, -0.1, 0.4])
    with _world(wall) as w:
        before = _centres(w)
        out = w.hit(point, (0, 1, 0), 300.0)
        for _ in range(120):
            w.step()
        moved = np.linalg.norm(_centres(w) - before, axis=1)
        dist = np.linalg.norm(before - point, axis=1)
        assert out["bodies_freed"] >= 1 and out["bonds_broken"] >= 1
        assert moved.max() > 0.05
        assert dist[moved > 0.01].max() < 0.3  # what moved was near the hit
        assert moved[dist > 0.3].max() < 1e-6  # the rest of the wall did not move
        kinds = [e.kind for e in w.events]
        assert kinds[0] == "impact" and "break" in kinds and "split" in kinds


def test_pillar_shot_at_its_base_falls(pillar):
    frs = pillar.fracture.fragments
    top = int(np.argmax([f.center_of_mass[2] for f in frs]))
    z0 = frs[top].center_of_mass[2]
    with _world(pillar) as w:
        for _ in range(60):
            w.step()
        assert _centres(w)[top, 2] == pytest.approx(z0, abs=1e-9)  # unshot, it stands
        w.hit((-0.15, 0.0, 0.2), (1, 0, 0), 200.0)
        for _ in range(180):
            w.step()
        assert _centres(w)[top, 2] < z0 - 1.0  # the top came down


@pytest.mark.parametrize("height, breaks", [(0.1, False), (1.0, True)])
def test_vase_breaks_when_dropped_from_1_m(vase, height, breaks):
    with _world(vase, ground=-height) as w:
        for _ in range(75):
            w.step()
        kinds = {e.kind for e in w.events}
        if breaks:
            assert "contact" in kinds and "break" in kinds and "split" in kinds
            assert w.stats["bodies"] >= 3
        else:
            assert not w.events and w.stats["bodies"] == 1


def test_damage_accumulates(wall):
    point, d = (0.0, -0.1, 0.4), (0, 1, 0)
    with _world(wall) as one, _world(wall) as two, _world(wall) as half:
        one.hit(point, d, 160.0)
        two.hit(point, d, 80.0)
        two.hit(point, d, 80.0)
        half.hit(point, d, 80.0)
        broken = ~one.intact
        assert broken.sum() >= 2
        assert np.array_equal(~two.intact, broken)  # two half hits break what one full hit breaks
        assert (~half.intact).sum() < broken.sum()  # one half hit alone breaks less
        np.testing.assert_allclose(two.damage, one.damage, rtol=1e-12)


def test_no_energy_gain_without_an_impulse(vase):
    with _world(vase, ground=-1.0) as w:
        e0 = w.energy()["total_j"]
        worst = -np.inf
        for _ in range(90):
            w.step()
            worst = max(worst, w.energy()["total_j"] - e0)
        assert w.stats["bodies"] >= 3  # it broke, and still
        assert worst <= 1e-6 * abs(e0)


def test_live_bodies_stay_within_budget(vase):
    with _world(vase, ground=-1.0, max_bodies=4) as w:
        for _ in range(75):
            w.step()
            assert w.stats["moving"] <= 4
        assert any(e.kind == "removed" for e in w.events)
        assert (~w.alive).sum() >= 1


def test_debris_freezes_and_small_pieces_go(vase):
    with _world(vase, ground=-1.0, freeze_after=0.25) as w:
        for _ in range(150):
            w.step()
        assert any(e.kind == "frozen" for e in w.events)
        assert w.stats["static"] >= 1
    # every lone chunk is smaller than 1e-3 m^3: all of them go, clusters stay
    with _world(vase, ground=-1.0, min_volume=1e-3) as w:
        for _ in range(75):
            w.step()
        gone = [e.chunks for e in w.events if e.kind == "removed"]
        assert gone and all(len(c) == 1 for c in gone)
        assert all(len(a["chunks"]) > 1 for a in w.actors())
        assert sum(len(a["chunks"]) for a in w.actors()) + len(gone) == w.n_chunks


def test_events_reach_callbacks_in_order(wall):
    seen = []
    with _world(wall) as w:
        w.on("*", lambda e: seen.append(e.kind))
        hits = []
        w.on("impact", hits.append)
        w.hit((0.0, -0.1, 0.4), (0, 1, 0), 300.0)
        assert seen[0] == "impact" and "break" in seen
        assert len(hits) == 1 and hits[0].energy == 300.0 and hits[0].material == "concrete"
        np.testing.assert_allclose(hits[0].point, (0.0, -0.1, 0.4))
        with pytest.raises(ValueError, match="unknown event kind"):
            w.on("explosion", print)


def test_radius_override_breaks_everything_within(wall):
    with _world(wall) as w:
        out = w.hit((0.0, -0.1, 0.4), (0, 1, 0), 1.0, radius=0.2)
        g = w.graph
        near = np.linalg.norm(g.bond_center - [0.0, -0.1, 0.4], axis=1) <= 0.2
        assert np.array_equal(~w.intact, near) and out["bonds_broken"] == near.sum()


def test_stress_breaks_a_weak_cantilever():
    shape = sf.translate(sf.box((1.0, 0.1, 0.1)), (0.5, 0, 0.5))
    pattern = sf.slices(5, 0.2, axis="z").placed(at=(0.5, 0, 0.5), normal=(1, 0, 0))
    frac = sf.fracture(shape, pattern, None, resolution=40, rtol=3e-3)
    plane = dict(point=(0, 0, 0.5), normal=(1, 0, 0))
    # root bending stress under gravity: about 0.2 MPa (test_stress.py)
    for strength, falls in ((1e5, True), (1e6, False)):
        weak = sf.material("concrete").replace(tensile_strength=strength)
        with DestructionWorld(frac, weak, anchors=plane, ground=0.0) as w:
            for _ in range(30):
                w.step()
            stress_breaks = [e for e in w.events if e.cause == "stress"]
            assert bool(stress_breaks) == falls


def test_lone_chunk_refractures(vase):
    with _world(vase, ground=-1.0, refracture_depth=1, refracture_pieces=6) as w:
        w.hit((0.0925, 0.0, 0.2), (0, 0, -1), 5000.0)  # everything comes apart (a point in the wall)
        lone = [a for a in w.actors() if len(a["chunks"]) == 1 and not a["static"]]
        i = lone[0]["chunks"][0]
        mass = sum(ch.mass for ch, ok in zip(w._chunks, w.alive, strict=True) if ok)
        p = _centres(w)[i]
        out = w.hit(p, (0, 0, -1), 100.0)
        assert out["refractured"] >= 2 and not w.alive[i]
        assert w.n_chunks == len(w.alive) > len(vase.fracture.fragments)
        after = sum(ch.mass for ch, ok in zip(w._chunks, w.alive, strict=True) if ok)
        assert after == pytest.approx(mass, rel=1e-9)
        assert any(e.kind == "refracture" for e in w.events)
        for _ in range(10):
            w.step()


def test_same_inputs_same_run(wall):
    runs = []
    for _ in range(2):
        with _world(wall) as w:
            w.hit((0.0, -0.1, 0.4), (0, 1, 0), 300.0)
            sim = w.record(0.5)
            runs.append(sim.positions.tobytes() + sim.quaternions.tobytes())
    assert runs[0] == runs[1]


def test_bad_input(wall):
    frac = wall.fracture
    with pytest.raises(ValueError, match="touches no chunk"):
        DestructionWorld(frac, anchors=dict(point=(0, 0, 10.0), normal=(0, 0, 1)))
    with pytest.raises(ValueError, match="outside the object"):
        DestructionWorld(frac, anchors=np.array([[5.0, 0.0, 0.0]]))
    with pytest.raises(ValueError, match="anchor chunk indices"):
        DestructionWorld(frac, anchors=[0, 999])
    with pytest.raises(ValueError, match="no chunk reaches the ground"):
        DestructionWorld(frac, anchors="ground", ground=-1.0)
    with pytest.raises(ValueError, match="unknown material 'jelly'"):
        DestructionWorld(frac, "jelly")
    with pytest.raises(ValueError, match="tensile_strength"):
        DestructionWorld(frac, sf.material("stone").replace(tensile_strength=-5.0))
    for budget in ("max_bodies", "max_fragments"):
        with pytest.raises(ValueError, match=budget):
            DestructionWorld(frac, **{budget: 0})
    with pytest.raises(ValueError, match="meshes=True"):
        DestructionWorld(sf.fracture(frac.shape, frac.pattern, None, resolution=16, meshes=False))
    with _world(wall) as w:
        with pytest.raises(ValueError, match="not on a piece"):
            w.hit((10.0, 0.0, 0.0), (0, 1, 0), 10.0)
        with pytest.raises(ValueError, match="energy"):
            w.hit((0.0, -0.1, 0.4), (0, 1, 0), -1.0)
    w.close()
    with pytest.raises(RuntimeError, match="closed"):
        w.step()


def test_pick_and_impact_objects(wall):
    with _world(wall) as w:
        got = w.pick((0.0, -2.0, 0.4), (0, 1, 0))
        assert got is not None
        point, chunk = got
        np.testing.assert_allclose(point, (0.0, -0.1, 0.4), atol=1e-3)  # the wall's front face
        assert w.chunk_mesh(chunk).contains([[0.0, -0.09, 0.4]])[0]
        assert w.pick((0.0, -2.0, 3.0), (0, 1, 0)) is None  # over the wall
        out = w.hit(sf.Impact(tuple(point), (0, 1, 0), 300.0))
        assert out["bonds_broken"] >= 1


def test_frozen_debris_moves_again_when_hit(vase):
    with _world(vase, ground=-1.0, freeze_after=0.25) as w:
        for _ in range(150):
            w.step()
        frozen = [a for a in w.actors() if a["frozen"]]
        assert frozen
        i = frozen[0]["chunks"][0]
        w.hit(_centres(w)[i], (1, 0, 0), 5.0)
        assert not w.actors()[[a["chunks"][0] for a in w.actors()].index(i)]["static"]


def test_hit_energy_bounds_the_damage():
    # a wall of 80 bricks: the kernel summed over its bonds exceeds 1, and is scaled down
    shape = sf.translate(sf.box((2.0, 0.2, 1.0)), (0, 0, 0.5))
    pattern = sf.bricks(8, 10, size=(0.2, 0.125)).placed(at=(0, 0, 0.5), normal=(0, 0, 1))
    frac = sf.fracture(shape, pattern, None, resolution=48, rtol=3e-3)
    for name, energy in (("wood", 50.0), ("wood", 500.0), ("concrete", 50.0)):
        with DestructionWorld(frac, name, anchors="ground") as w:
            out = w.hit((0.0, -0.1, 0.55), (0, 1, 0), energy)
            assert out["energy_spent_j"] <= energy * (1 + 1e-9)
            taken = float((w.damage * w.graph.area).sum())
            assert taken <= energy * (1 + 1e-9)


def test_small_glass_chunks_refracture():
    one = sf.fracture(sf.translate(sf.sphere(0.05), (0, 0, 0.5)), sf.voronoi([[0.0, 0.0, 0.5]]), resolution=16)
    with DestructionWorld(one, "glass", ground=0.0, refracture_depth=1) as w:
        assert w.prefracture() == 1
        out = w.hit((0.0, 0.0, 0.55), (0, 0, -1), 100.0)
        assert out["refractured"] >= 2


def test_reviewed_inputs(wall):
    with pytest.raises(ValueError, match="restitution must be within"):
        sf.material("wood").replace(restitution=1.5)
    with pytest.raises(ValueError, match="indices repeat"):
        DestructionWorld(wall.fracture, anchors=(0, 0, 0))
    with _world(wall, anchors=np.array([0.0, -0.05, 0.05])) as w:  # one point, as floats
        assert w.graph.anchored.sum() == 1
    with _world(wall) as w:
        with pytest.raises(ValueError, match="from the nearest piece's surface"):
            w.hit((0.0, -0.45, 0.4), (0, 1, 0), 10.0)  # 0.35 m in front of the wall
        assert w.energy()["potential_j"] > 0  # the anchored wall's weight counts too
    for read in (w.energy, w.transforms, lambda: w.pick((0, -2, 0.4), (0, 1, 0)), lambda: w.record(0.1)):
        with pytest.raises(RuntimeError, match="closed"):
            read()


def test_freed_parts_add_no_energy():
    tower = structure("tower")
    with _world(tower) as w:
        e0 = w.energy()["total_j"]
        out = w.hit((-0.4, -0.125, 0.3), (0, 1, 0), 400.0)
        e1 = w.energy()["total_j"]
        assert e1 - e0 == pytest.approx(out["energy_pushed_j"], rel=1e-6, abs=1e-6)
        worst = -np.inf
        for _ in range(60):  # stress frees the rest: its potential energy was counted already
            w.step()
            worst = max(worst, w.energy()["total_j"] - e1)
        assert worst <= 1e-3 * abs(e1)
