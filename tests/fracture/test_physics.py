"""pybullet animation: resting stability, momentum of the impulse, glue,
determinism, cache and animated glTF export."""

import numpy as np
import pygltflib
import pytest
import trimesh

import sdf_fracture as sf


@pytest.fixture(scope="module")
def slab():
    shape = sf.box((1.0, 1.0, 0.1))
    seeds = sf.uniform_seeds(32, (-0.5, -0.5, -0.05), (0.5, 0.5, 0.05), seed=7)
    return sf.fracture(shape, sf.voronoi(seeds), resolution=48, rtol=1e-3)


def test_resting_slab_stays_at_rest(slab):
    sim = sf.simulate(slab, 1.0, 60)
    speed = np.linalg.norm(np.diff(sim.positions, axis=0), axis=2) * sim.fps
    t = sim.times[1:, None]
    # v / (g t) > 1 would mean something pushed a fragment (docs/DESIGN.md)
    assert (speed / (9.81 * t)).max() < 1.0
    assert np.abs(sim.positions[-1]).max() < 0.01


def test_impulse_momentum_matches(slab):
    impact = sf.Impact((0.1, 0.1, 0.05), (0.3, 0, -1), 8.0, rotation=None)
    frac = sf.fracture(slab.shape, slab.pattern, impact, resolution=48, rtol=1e-3)
    sim = sf.simulate(frac, 0.05, 60, gravity_scale=0.0, ground=float("nan"), cone_deg=20.0)
    mass = np.array([f.mass for f in frac.fragments])
    com0 = np.array([f.center_of_mass for f in frac.fragments])
    # centre velocities over the first frame, no gravity, no ground
    c1 = np.einsum("nij,nj->ni", sim.transforms(1)[:, :3, :3], com0) + sim.positions[1]
    momentum = (mass[:, None] * (c1 - com0) * sim.fps).sum(axis=0)
    assert np.linalg.norm(momentum) == pytest.approx(sim.stats["impulse_ns"], rel=0.01)
    expected = np.sqrt(2 * mass.sum() * impact.energy)
    assert sim.stats["impulse_ns"] == pytest.approx(expected, rel=0.05)  # cone spread shortens the sum


def test_glued_cluster_moves_as_one_until_bonds_break():
    slab = sf.box((1.0, 1.0, 0.1))
    seeds = sf.uniform_seeds(16, (-0.5, -0.5, -0.05), (0.5, 0.5, 0.05), seed=3)
    impact = sf.Impact((-0.3, 0.0, 0.05), (0, 0, -1), 2.0, rotation=None)
    frac = sf.fracture(
        slab, sf.voronoi(seeds + np.array([0.3, 0.0, -0.05])), impact, partial_radius=0.25, resolution=32, rtol=1e-3
    )
    glued = [f.index for f in frac.fragments if not f.detached]
    assert len(glued) >= 2
    # raise the slab: no ground, gravity only; strong glue holds the cluster
    sim = sf.simulate(frac, 0.5, 60, ground=float("nan"), bond_strength=1e9, impulse_scale=0.0)
    assert sim.stats["bonds_broken"] == 0
    rel = [sim.transforms(f)[glued] for f in (0, len(sim.times) - 1)]
    # all glued fragments share one rigid motion (falling together)
    motion = rel[1][:, :3, 3] - rel[1][0, :3, 3]
    assert np.abs(motion - (rel[0][:, :3, 3] - rel[0][0, :3, 3])).max() < 2e-3
    # weak glue breaks under gravity against a ground that holds only part
    sim2 = sf.simulate(frac, 0.5, 60, bond_strength=1.0, impulse_scale=1.0)
    assert sim2.stats["bonds_broken"] > 0 and sim2.events[0]["force_n"] > 0


def test_same_inputs_same_trajectory(slab, tmp_path):
    impact = sf.Impact((0.0, 0.0, 0.05), (0, 0, -1), 3.0)
    frac = sf.fracture(slab.shape, slab.pattern, impact, resolution=32, rtol=1e-3)
    a = sf.simulate(frac, 0.3, 30)
    b = sf.simulate(frac, 0.3, 30)
    assert np.array_equal(a.positions, b.positions) and np.array_equal(a.quaternions, b.quaternions)
    a.save(tmp_path / "poses.npz")
    data = np.load(tmp_path / "poses.npz")
    assert data["positions"].shape == (10, len(frac.fragments), 3)
    path = sf.export_animation(frac, a, tmp_path / "anim.glb")
    gltf = pygltflib.GLTF2().load(str(path))
    (anim,) = gltf.animations
    targets = {c.target.node for c in anim.channels}
    assert len(targets) == len(frac.fragments)
    assert gltf.accessors[anim.samplers[0].input].count == a.n_frames
    scene = trimesh.load(path)
    assert len(scene.geometry) >= len(frac.fragments)


def test_bad_input(slab):
    with pytest.raises(ValueError, match="seconds"):
        sf.simulate(slab, 0)
    with pytest.raises(ValueError, match="fps"):
        sf.simulate(slab, 1, fps=-1)
    with pytest.raises(ValueError, match="bond_strength"):
        sf.simulate(slab, 1, bond_strength=0)
    with pytest.raises(ValueError, match="cone_deg"):
        sf.simulate(slab, 1, cone_deg=float("nan"))
    with pytest.raises(ValueError, match="falloff"):
        sf.simulate(slab, 1, falloff=0)
    with pytest.raises(ValueError, match="friction"):
        sf.simulate(slab, 1, friction=-1)


def test_preconnected_worlds_move_as_fresh_ones(slab):
    from sdf_fracture.fracture import physics

    impact = sf.Impact((0.1, 0.1, 0.05), (0.3, 0, -1), 8.0, rotation=None)
    frac = sf.fracture(slab.shape, slab.pattern, impact, resolution=48, rtol=1e-3)
    runs = []
    for spare in (False, True):
        if spare:
            physics.preconnect(2)
            assert len(physics._SPARE) == 2
        with physics.PhysicsWorld(frac, 60, seed=1) as world:
            for _ in range(20):
                world.step()
            runs.append(world.poses())
        if spare:
            assert len(physics._SPARE) == 1  # the world took one spare client
    assert np.array_equal(runs[0][0], runs[1][0]) and np.array_equal(runs[0][1], runs[1][1])
    with pytest.raises(ValueError, match="count"):
        physics.preconnect(-1)


def test_principal_frame_diagonalises_the_inertia(slab):
    mp = slab.fragments[0].mass_properties
    com, axes, moments = mp.principal_frame()
    assert np.allclose(axes.T @ axes, np.eye(3)) and np.linalg.det(axes) > 0
    assert np.allclose(axes.T @ mp.inertia @ axes, np.diag(moments), atol=1e-12 * np.abs(moments).max())
    assert np.array_equal(com, mp.center_of_mass)


@pytest.fixture(scope="module")
def cutout_pieces():
    """Real-time pieces of non-convex cells: their hulls cover some of their neighbours'."""
    img = np.zeros((12, 10), int)
    img[3:9, 2:7] = 1
    img[5:7, 0:10] = 2
    img[:, 8:] = 3
    return sf.fracture(sf.box((1.2, 1.2, 0.3)), sf.cutout(img, 1.4), None, meshes=False, rtol=3e-2)


def test_pieces_whose_hulls_start_interpenetrated_do_not_push_each_other(cutout_pieces):
    with sf.PhysicsWorld(cutout_pieces, 30, gravity_scale=0.0, impulse_scale=0.0) as world:
        start = world.poses()[0]
        for _ in range(15):
            world.step()
        assert world.stats["overlapping_pairs"] > 0
        assert np.abs(world.poses()[0] - start).max() < 1e-9


def test_pairs_that_started_interpenetrated_collide_again_once_apart(cutout_pieces):
    import pybullet as pb

    with sf.PhysicsWorld(cutout_pieces, 30, gravity_scale=0.0, impulse_scale=0.0) as world:
        before = world.stats["overlapping_left"]
        a = world._ghosts[0][0]
        pb.resetBasePositionAndOrientation(a, [10.0, 10.0, 10.0], [0, 0, 0, 1], physicsClientId=world._client)
        world.step()
        after = world.stats["overlapping_left"]
    assert after < before


def test_pose_conversions_are_scipys_bit_for_bit():
    from scipy.spatial.transform import Rotation

    from sdf_fracture.fracture.physics import matrix_quaternions, quaternion_matrices

    q = np.random.default_rng(4).normal(size=(3000, 4))
    assert np.array_equal(quaternion_matrices(q), Rotation.from_quat(q).as_matrix())
    # products of rotations: each branch of the largest of trace and diagonal
    m = Rotation.random(3000, random_state=5).as_matrix() @ Rotation.random(3000, random_state=6).as_matrix()
    assert np.array_equal(matrix_quaternions(m), Rotation.from_matrix(m).as_quat())
    assert quaternion_matrices(np.zeros((0, 4))).shape == (0, 3, 3)
    with pytest.raises(ValueError, match="nonzero"):
        quaternion_matrices(np.zeros((2, 4)))
