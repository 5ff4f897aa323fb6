"""Rasterising textured fragment meshes (OpenGL 3.3 through moderngl,
headless EGL) for the gallery: fragments cut from a user's mesh, their outer
faces with the source's texture, cut faces with the interior material.

The SDF renderers (``rendering/``) trace the SDF and know nothing of UVs;
this draws the exported meshes instead, with the same sun and sky
(``rendering/look.py``).  Flat shading, 4x supersampled.
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..rendering import look

_VERTEX = """
#version 330
uniform mat4 u_mvp;
in vec3 in_pos;
in vec3 in_normal;
in vec2 in_uv;
in vec4 in_color;
out vec3 v_normal;
out vec2 v_uv;
out vec4 v_color;
void main() {
    gl_Position = u_mvp * vec4(in_pos, 1.0);
    v_normal = in_normal;
    v_uv = in_uv;
    v_color = in_color;
}
"""

_FRAGMENT = """
#version 330
uniform sampler2D u_tex;
uniform int u_textured;
uniform vec3 u_sun;
uniform vec3 u_sun_color;
uniform vec3 u_ambient;
in vec3 v_normal;
in vec2 v_uv;
in vec4 v_color;
out vec4 f_color;
void main() {
    vec3 base = v_color.rgb;
    if (u_textured == 1) base *= texture(u_tex, vec2(v_uv.x, v_uv.y)).rgb;
    vec3 n = normalize(v_normal);
    vec3 lit = base * (u_ambient + u_sun_color * max(dot(n, u_sun), 0.0));
    f_color = vec4(pow(clamp(lit, 0.0, 1.0), vec3(0.4545)), 1.0);
}
"""


def _look_at(eye: np.ndarray, target: np.ndarray, up: np.ndarray) -> np.ndarray:
    f = target - eye
    f = f / np.linalg.norm(f)
    s = np.cross(f, up)
    s = s / np.linalg.norm(s)
    u = np.cross(s, f)
    m = np.eye(4)
    m[0, :3], m[1, :3], m[2, :3] = s, u, -f
    m[:3, 3] = -m[:3, :3] @ eye
    return m


def _perspective(fov_deg: float, aspect: float, near: float, far: float) -> np.ndarray:
    t = 1.0 / np.tan(np.radians(fov_deg) / 2.0)
    m = np.zeros((4, 4))
    m[0, 0], m[1, 1] = t / aspect, t
    m[2, 2], m[2, 3] = (far + near) / (near - far), 2 * far * near / (near - far)
    m[3, 2] = -1.0
    return m


def render_parts(
    parts: list[dict[str, Any]],
    size: tuple[int, int] = (640, 480),
    *,
    eye: Any,
    target: Any,
    up: Any = (0.0, 0.0, 1.0),
    fov: float = 35.0,
    background: tuple[float, float, float] = look.SKY_HORIZON,
) -> np.ndarray:
    """Draw ``parts`` and return the (H, W, 3) uint8 image.

    Each part is a dict with ``vertices`` (N, 3) and ``faces`` (M, 3), and
    either ``uv`` (N, 2) with ``texture`` ((H, W, 3|4) uint8; v up) or a
    ``color`` (RGB(A) 0-255); ``colors`` (N, 4) uint8 vertex colours
    multiply either.  ``eye``, ``target``, ``up``: the camera (m), ``fov``:
    vertical field of view (degrees)."""
    from ..backends.gl import gl_context

    ctx = gl_context()
    w, h = int(size[0]), int(size[1])
    ss = 2
    fbo = ctx.framebuffer(
        color_attachments=[ctx.texture((w * ss, h * ss), 4)], depth_attachment=ctx.depth_renderbuffer((w * ss, h * ss))
    )
    fbo.use()
    ctx.enable(ctx.DEPTH_TEST)
    fbo.clear(*background, 1.0, depth=1.0)
    prog = ctx.program(vertex_shader=_VERTEX, fragment_shader=_FRAGMENT)
    eye, target, up = (np.asarray(v, np.float64) for v in (eye, target, up))
    span = float(np.linalg.norm(target - eye))
    mvp = _perspective(fov, w / h, span * 0.01, span * 10.0) @ _look_at(eye, target, up)
    prog["u_mvp"].write(mvp.T.astype("f4").tobytes())
    sun = np.asarray(look.SUN)
    prog["u_sun"].value = tuple(sun / np.linalg.norm(sun))
    prog["u_sun_color"].value = tuple(look.SUN_COLOR)
    prog["u_ambient"].value = tuple(look.SKY_AMBIENT)
    for part in parts:
        v = np.asarray(part["vertices"], np.float64)
        f = np.asarray(part["faces"], np.int64)
        if len(f) == 0:
            continue
        tri = v[f]
        normal = np.cross(tri[:, 1] - tri[:, 0], tri[:, 2] - tri[:, 0])
        normal /= np.maximum(np.linalg.norm(normal, axis=1, keepdims=True), 1e-30)
        pos = tri.reshape(-1, 3)
        nrm = np.repeat(normal, 3, axis=0)
        uv = (
            np.asarray(part["uv"], np.float64)[f].reshape(-1, 2)
            if part.get("uv") is not None
            else np.zeros((len(pos), 2))
        )
        base = np.asarray(part.get("color", (255, 255, 255, 255)), np.float64)[:3] / 255.0
        col = np.tile(np.append(base, 1.0), (len(pos), 1))
        if part.get("colors") is not None:
            col[:, :3] *= np.asarray(part["colors"], np.float64)[f].reshape(-1, 4)[:, :3] / 255.0
        data = np.concatenate([pos, nrm, uv, col], axis=1).astype("f4")
        vbo = ctx.buffer(data.tobytes())
        vao = ctx.vertex_array(prog, [(vbo, "3f 3f 2f 4f", "in_pos", "in_normal", "in_uv", "in_color")])
        tex = None
        if part.get("texture") is not None:
            img = np.asarray(part["texture"], np.uint8)
            if img.shape[2] == 3:
                img = np.concatenate([img, np.full(img.shape[:2] + (1,), 255, np.uint8)], axis=2)
            tex = ctx.texture((img.shape[1], img.shape[0]), 4, np.ascontiguousarray(img[::-1]).tobytes())
            tex.build_mipmaps()
            tex.repeat_x = tex.repeat_y = True
            tex.use(0)
            prog["u_tex"].value = 0
        prog["u_textured"].value = 1 if tex is not None else 0
        vao.render()
        vao.release()
        vbo.release()
        if tex is not None:
            tex.release()
    raw = np.frombuffer(fbo.read(components=3), np.uint8).reshape(h * ss, w * ss, 3)[::-1]
    fbo.release()
    prog.release()
    img = raw.reshape(h, ss, w, ss, 3).astype(np.float64).mean(axis=(1, 3))
    return np.clip(np.rint(img), 0, 255).astype(np.uint8)


def fracture_parts(frac: Any, explode: float = 0.15) -> list[dict[str, Any]]:
    """The parts of a fracture's fragments for :func:`render_parts`: outer
    faces with the source's texture (or colours), cut faces with the
    interior colour (or texture), each fragment pushed ``explode`` times the
    object's size away from the object's centre."""
    import trimesh

    from ..meshing.appearance import texture_image
    from ..meshing.export import materials, styled_parts

    mats = materials(*frac.look)
    lo, hi = frac.shape.bounds
    centre, size = (lo + hi) / 2.0, float(np.max(hi - lo))
    out = []
    for fr in frac.fragments:
        shift = fr.center_of_mass - centre
        shift = shift / max(float(np.linalg.norm(shift)), 1e-12) * explode * size
        for _, part in styled_parts(fr.mesh, fr.material, fr.uv, fr.colors, mats, fr.on_source):
            mat = getattr(part.visual, "material", None)
            entry: dict[str, Any] = dict(vertices=np.asarray(part.vertices) + shift, faces=np.asarray(part.faces))
            image = texture_image(mat)
            if image is not None and getattr(part.visual, "uv", None) is not None:
                entry.update(uv=np.asarray(part.visual.uv), texture=image)
                factor = getattr(mat, "baseColorFactor", None)
                if factor is not None:
                    entry["color"] = np.asarray(factor)[:4]
            elif isinstance(part.visual, trimesh.visual.ColorVisuals) and part.visual.kind == "vertex":
                entry["colors"] = np.asarray(part.visual.vertex_colors)
            else:
                factor = getattr(mat, "baseColorFactor", None)
                entry["color"] = np.asarray(factor if factor is not None else (200, 200, 200, 255))[:4]
            out.append(entry)
    return out
