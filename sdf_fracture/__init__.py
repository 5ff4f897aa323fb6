"""sdf_fracture: procedural fracture of solids built from signed distance functions.

Conventions: SDF < 0 inside, > 0 outside; metres; right-handed, z up.

>>> import sdf_fracture as sf
>>> f = sf.sphere(1) & sf.box(1.5)
>>> f = f - (sf.cylinder(0.5, axis="x") | sf.cylinder(0.5, axis="y") | sf.cylinder(0.5))
>>> round(float(f([[0.0, 0.0, 0.7]])[0]), 3)
0.05
"""

from .backends.glsl import glsl_library, glsl_params, to_glsl
from .backends.taichi_backend import kernel_stats
from .meshing import FragmentMesh, mesh, mesh_fragments
from .patterns import (
    NO_WALL,
    Pattern,
    box_cells,
    bricks,
    clustered_seeds,
    cutout,
    impact_seeds,
    load_pattern,
    radial,
    save_pattern,
    seeds_in,
    slices,
    uniform_seeds,
    voronoi,
)
from .runtime import current_arch, init
from .sampling import FragmentMassProperties, MassProperties, fragment_mass_properties, mass_properties
from .scenes import csg_scene
from .sdf import (
    SDF,
    Field,
    Noise,
    bend,
    box,
    capped_cylinder,
    capsule,
    complement,
    cone,
    cylinder,
    difference,
    displace,
    ellipsoid,
    everything,
    intersection,
    noise,
    orient,
    plane,
    repeat,
    rotate,
    rotation_matrix,
    round_,
    rounded_box,
    scale,
    shell,
    sphere,
    torus,
    translate,
    twist,
    union,
    warp,
)

__version__ = "0.1.0"

__all__ = [
    "FragmentMesh",
    "mesh",
    "mesh_fragments",
    "FragmentMassProperties",
    "MassProperties",
    "fragment_mass_properties",
    "mass_properties",
    "NO_WALL",
    "Pattern",
    "box_cells",
    "bricks",
    "clustered_seeds",
    "complement",
    "cutout",
    "everything",
    "impact_seeds",
    "load_pattern",
    "save_pattern",
    "radial",
    "seeds_in",
    "slices",
    "uniform_seeds",
    "voronoi",
    "SDF",
    "Field",
    "Noise",
    "bend",
    "box",
    "capped_cylinder",
    "capsule",
    "cone",
    "csg_scene",
    "current_arch",
    "cylinder",
    "difference",
    "displace",
    "ellipsoid",
    "glsl_library",
    "glsl_params",
    "init",
    "intersection",
    "kernel_stats",
    "noise",
    "orient",
    "plane",
    "repeat",
    "rotate",
    "rotation_matrix",
    "round_",
    "rounded_box",
    "scale",
    "shell",
    "sphere",
    "to_glsl",
    "torus",
    "translate",
    "twist",
    "union",
    "warp",
]
