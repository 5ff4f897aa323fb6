"""sdf_fracture: procedural fracture of solids built from signed distance functions.

Conventions: SDF < 0 inside, > 0 outside; metres; right-handed, z up.

>>> import sdf_fracture as sf
>>> f = sf.sphere(1) & sf.box(1.5)
>>> f = f - (sf.cylinder(0.5, axis="x") | sf.cylinder(0.5, axis="y") | sf.cylinder(0.5))
>>> round(float(f([[0.0, 0.0, 0.7]])[0]), 3)
0.05
"""

from __future__ import annotations

import importlib
import importlib.util
import sys
import types
from typing import Any

__version__ = "0.1.0"

# Public name -> the module that defines it.  Submodules load on first use,
# so ``import sdf_fracture`` is cheap and a script pays only for the stages
# it reaches (Taichi for evaluation, trimesh for meshes, pybullet for physics).
_EXPORTS: dict[str, str] = {
    "ArgumentTypeError": ".sdf",
    "Bond": ".fracture",
    "Camera": ".rendering",
    "DestructionEvent": ".destruction",
    "DestructionWorld": ".destruction",
    "Field": ".sdf",
    "Fracture": ".fracture",
    "FractureEvent": ".fracture",
    "FractureOptions": ".fracture",
    "FractureService": ".fracture",
    "Fragment": ".fracture",
    "FragmentMassProperties": ".sampling",
    "FragmentMesh": ".meshing",
    "Impact": ".fracture",
    "MassProperties": ".sampling",
    "Material": ".destruction",
    "MATERIALS": ".destruction",
    "MeshSDF": ".sdf",
    "MemoryBudgetError": "._memory",
    "NO_WALL": ".patterns",
    "Noise": ".sdf",
    "Pattern": ".patterns",
    "PhysicsWorld": ".fracture",
    "Renderer": ".rendering",
    "SDF": ".sdf",
    "Scene": ".rendering",
    "Simulation": ".fracture",
    "WorkerDiedError": ".fracture",
    "bend": ".sdf",
    "box": ".sdf",
    "box_cells": ".patterns",
    "bricks": ".patterns",
    "capped_cylinder": ".sdf",
    "capsule": ".sdf",
    "clustered_seeds": ".patterns",
    "complement": ".sdf",
    "cone": ".sdf",
    "cutout": ".patterns",
    "cylinder": ".sdf",
    "difference": ".sdf",
    "displace": ".sdf",
    "ellipsoid": ".sdf",
    "everything": ".sdf",
    "export_animation": ".fracture",
    "export_meshes": ".meshing",
    "fracture": ".fracture",
    "fracture_batch": ".scale",
    "fracture_split": ".scale",
    "Job": ".scale",
    "fragment_mass_properties": ".sampling",
    "from_mesh": ".sdf",
    "find_islands": ".sampling",
    "glsl_library": ".backends.glsl",
    "glsl_params": ".backends.glsl",
    "impact_seeds": ".patterns",
    "intersection": ".sdf",
    "load_mesh": ".sdf",
    "load_pattern": ".patterns",
    "mass_properties": ".sampling",
    "material": ".destruction",
    "mesh": ".meshing",
    "mesh_fragments": ".meshing",
    "noise": ".sdf",
    "orient": ".sdf",
    "plane": ".sdf",
    "radial": ".patterns",
    "render": ".rendering",
    "repeat": ".sdf",
    "rotate": ".sdf",
    "rotation_matrix": ".sdf",
    "round_": ".sdf",
    "rounded_box": ".sdf",
    "save_pattern": ".patterns",
    "scale": ".sdf",
    "seeds_in": ".patterns",
    "shell": ".sdf",
    "simulate": ".fracture",
    "slices": ".patterns",
    "sphere": ".sdf",
    "to_glsl": ".rendering.shader",
    "torus": ".sdf",
    "translate": ".sdf",
    "twist": ".sdf",
    "uniform_seeds": ".patterns",
    "union": ".sdf",
    "voronoi": ".patterns",
    "warp": ".sdf",
    # the runtime: Taichi's initialisation and what it compiled
    "init": ".runtime",
    "current_arch": ".runtime",
    "kernel_stats": ".backends.taichi_backend",
    # demo scenes (``sf.scenes`` holds their constants)
    "csg_scene": ".scenes",
}

__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> Any:
    module = _EXPORTS.get(name)
    if module is None:
        if importlib.util.find_spec(f"{__name__}.{name}") is not None:  # a submodule: sf.scenes, sf.testing
            return importlib.import_module(f".{name}", __name__)
        raise AttributeError(f"module 'sdf_fracture' has no attribute {name!r}")
    value = getattr(importlib.import_module(module, __name__), name)
    globals()[name] = value  # later lookups skip this function
    return value


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(__all__))


class _Package(types.ModuleType):
    """Keeps a public name from being shadowed by the submodule of the same
    name (``sdf_fracture.fracture`` the package, ``sf.fracture`` the
    function): importing a submodule sets it on its parent, which eager
    imports used to overwrite."""

    def __setattr__(self, name: str, value: Any) -> None:
        if name in _EXPORTS and isinstance(value, types.ModuleType):
            return
        super().__setattr__(name, value)


sys.modules[__name__].__class__ = _Package
