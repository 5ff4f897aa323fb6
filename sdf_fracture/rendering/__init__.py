"""Rendering: a Taichi sphere tracer for shapes, fractures and simulation
frames (straight from the SDFs, no meshing), its GLSL twin, and the gallery."""

from .camera import Camera
from .scene import Scene, scene_of
from .tracer import Renderer, render

__all__ = ["Camera", "Renderer", "Scene", "render", "scene_of"]
