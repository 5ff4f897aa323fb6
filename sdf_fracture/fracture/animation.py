"""Animated glTF export of a simulation: one node per fragment, each with
its mesh (exterior and interior materials) and a TRS animation.

The static scene (meshes, materials, one node per fragment at its rest pose)
is written by trimesh; pygltflib then adds one animation whose channels
drive every fragment node's translation and rotation at the simulation's
frame times (linear interpolation).  Blender, three.js and trimesh load it.
"""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import trimesh

from .._files import atomic_write
from ..meshing.export import materials, styled_parts
from .physics import Simulation
from .pipeline import Fracture


def _fragment_scene(fracture: Fracture) -> tuple[trimesh.Scene, list[str]]:
    mats = materials(*fracture.look)
    scene = trimesh.Scene()
    names = []
    for fr in fracture.fragments:
        name = f"fragment_{fr.index:04d}"
        names.append(name)
        parts = [part for _, part in styled_parts(fr.mesh, fr.material, fr.uv, fr.colors, mats, fr.on_source)]
        # one node per fragment; its parts are geometry of that node
        scene.add_geometry(parts[0], node_name=name, geom_name=name)
        for k, extra in enumerate(parts[1:]):
            scene.add_geometry(
                extra, node_name=f"{name}_part{k + 1}", geom_name=f"{name}_part{k + 1}", parent_node_name=name
            )
    return scene, names


def export_animation(fracture: Fracture, sim: Simulation, path: str | os.PathLike) -> Path:
    """Write ``sim`` as an animated .glb at ``path`` (atomically)."""
    path = Path(path)
    if path.suffix.lower() != ".glb":
        raise ValueError(f"export_animation: expected a .glb path, got {path.name!r}")
    if sim.positions.shape[1] != len(fracture.fragments):
        raise ValueError("export_animation: the simulation does not belong to this fracture")
    scene, names = _fragment_scene(fracture)
    import pygltflib  # only here: 70 ms of imports a process that exports no animation skips

    gltf = pygltflib.GLTF2.load_from_bytes(scene.export(file_type="glb"))
    blob = bytearray(gltf.binary_blob() or b"")
    node_of = {n.name: i for i, n in enumerate(gltf.nodes)}

    def add(data: np.ndarray, kind: str, minmax: bool = False) -> int:
        while len(blob) % 4:
            blob.append(0)
        raw = np.ascontiguousarray(data, np.float32).tobytes()
        gltf.bufferViews.append(pygltflib.BufferView(buffer=0, byteOffset=len(blob), byteLength=len(raw)))
        blob.extend(raw)
        acc = pygltflib.Accessor(
            bufferView=len(gltf.bufferViews) - 1, componentType=pygltflib.FLOAT, count=len(data), type=kind
        )
        if minmax:
            acc.min = [float(np.min(data))]
            acc.max = [float(np.max(data))]
        gltf.accessors.append(acc)
        return len(gltf.accessors) - 1

    times = add(sim.times.astype(np.float32), pygltflib.SCALAR, minmax=True)
    anim = pygltflib.Animation(name="simulation", samplers=[], channels=[])
    for i, name in enumerate(names):
        node = node_of[name]
        for prop, values, kind in (
            ("translation", sim.positions[:, i], pygltflib.VEC3),
            ("rotation", sim.quaternions[:, i], pygltflib.VEC4),
        ):
            anim.samplers.append(
                pygltflib.AnimationSampler(input=times, output=add(values, kind), interpolation="LINEAR")
            )
            anim.channels.append(
                pygltflib.AnimationChannel(
                    sampler=len(anim.samplers) - 1, target=pygltflib.AnimationChannelTarget(node=node, path=prop)
                )
            )
        gltf.nodes[node].matrix = None
    gltf.animations.append(anim)
    gltf.buffers[0].byteLength = len(blob)
    gltf.set_binary_blob(bytes(blob))
    return atomic_write(path, b"".join(gltf.save_to_bytes()))
