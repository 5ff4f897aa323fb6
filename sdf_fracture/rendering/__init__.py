"""Rendering: a Taichi sphere tracer for shapes, fractures and simulation
frames (straight from the SDFs, no meshing) and its GLSL twin.  The gallery
and the real-time demo built on it are apps (``sdf_fracture/apps``)."""

from .camera import Camera
from .scene import Scene, scene_of
from .tracer import Renderer, render

__all__ = ["Camera", "Renderer", "Scene", "render", "scene_of"]
