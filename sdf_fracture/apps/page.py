"""A static gallery page: sections of figures (PNG/GIF images, MP4 videos) and
an optional live WebGL2 canvas that runs a Shadertoy-form fragment shader.

The page reports on itself through ``<body>`` data attributes so that a
headless browser (``sdf_fracture.apps.browser.check_page``) can tell whether
it worked: ``data-images="<loaded>/<total>"`` once every image has finished
loading, and ``data-canvas`` (``"rendered"`` with ``data-canvas-std``, the
standard deviation of the canvas luminance in [0, 1], or ``"error"`` with
``data-canvas-error``). Errors also go to ``console.error``.
"""

from __future__ import annotations

import html
import json
import os
from collections.abc import Mapping, Sequence
from pathlib import Path, PurePosixPath
from typing import Any

from .._files import atomic_write

__all__ = ["write_index"]

IMAGE_SUFFIXES = (".png", ".gif")
VIDEO_SUFFIXES = (".mp4",)
CANVAS_SIZE = (480, 360)

# Prepended to Shadertoy-form source; the page's JS appends SHADER_FOOTER.
SHADER_HEADER = (
    "#version 300 es\n"
    "precision highp float;\n"
    "precision highp int;\n"
    "uniform vec3 iResolution;\n"
    "uniform float iTime;\n"
    "out vec4 sf_fragColor;\n"
    "#line 1\n"  # compile errors then give line numbers in the caller's source
)
SHADER_FOOTER = "\nvoid main(){ mainImage(sf_fragColor, gl_FragCoord.xy); }\n"

CSS = """\
:root { color-scheme: dark; }
body { margin: 0; padding: 1.5rem 2rem 3rem; background: #1e1f22; color: #d8d8d8;
       font: 15px/1.45 "DejaVu Sans", system-ui, sans-serif; }
h1 { font-weight: 600; font-size: 1.6rem; margin: 0 0 1rem; }
h2 { font-weight: 600; font-size: 1.15rem; margin: 2rem 0 .75rem; border-bottom: 1px solid #3a3b3f;
     padding-bottom: .25rem; }
.grid { display: grid; grid-template-columns: repeat(auto-fill, minmax(280px, 1fr)); gap: 1rem; }
figure { margin: 0; background: #27282c; border: 1px solid #34353a; border-radius: 6px; padding: .5rem; }
figure img, figure video, figure canvas { display: block; width: 100%; height: auto; border-radius: 3px;
                                          background: #111; }
figcaption { margin-top: .4rem; font-size: .88rem; color: #a9abb0; }
#live-figure { max-width: 480px; }
#live-status { font-family: "DejaVu Sans Mono", monospace; font-size: .8rem; color: #8b8d93; }
button { margin-top: .4rem; background: #34353a; color: #d8d8d8; border: 1px solid #4a4b50;
         border-radius: 4px; padding: .2rem .7rem; cursor: pointer; }
"""

# Inline script. It never throws past its own handlers: every failure ends in
# console.error plus a body data attribute, which is what a checker reads.
SCRIPT = r"""
window.onerror = function (message, source, line, column, error) {
  console.error("uncaught: " + message + " (" + source + ":" + line + ":" + column + ")");
};

function countImages() {
  // decode() settles once the image has loaded and decoded, or failed to
  const images = Array.from(document.images);
  const decoded = images.map(function (img) {
    return img.decode().then(function () { return img.naturalWidth > 0; }, function () { return false; });
  });
  Promise.all(decoded).then(function (ok) {
    images.forEach(function (img, i) {
      if (!ok[i]) { console.error("image failed to load: " + img.getAttribute("src")); }
    });
    document.body.dataset.images = ok.filter(Boolean).length + "/" + images.length;
  });
}

const VERTEX_SOURCE = "#version 300 es\n" +
  "void main() {\n" +
  "  vec2 p = vec2(float((gl_VertexID << 1) & 2), float(gl_VertexID & 2));\n" +
  "  gl_Position = vec4(p * 2.0 - 1.0, 0.0, 1.0);\n" +
  "}\n";

function compile(gl, type, source, label) {
  const shader = gl.createShader(type);
  gl.shaderSource(shader, source);
  gl.compileShader(shader);
  if (!gl.getShaderParameter(shader, gl.COMPILE_STATUS)) {
    const log = gl.getShaderInfoLog(shader) || "(no info log)";
    gl.deleteShader(shader);
    throw new Error(label + " shader failed to compile: " + log);
  }
  return shader;
}

function drawShader(startTime) {
  const canvas = document.getElementById("live");
  const status = document.getElementById("live-status");
  const source = document.getElementById("scene-shader");
  if (!canvas || !source) { document.body.dataset.canvas = "absent"; return; }
  try {
    const gl = canvas.getContext("webgl2", { preserveDrawingBuffer: true, antialias: false });
    if (!gl) { throw new Error("WebGL2 is not available"); }
    const fragment = SHADER_HEADER + source.textContent.replace(/^\n/, "") + SHADER_FOOTER;
    const program = gl.createProgram();
    gl.attachShader(program, compile(gl, gl.VERTEX_SHADER, VERTEX_SOURCE, "vertex"));
    gl.attachShader(program, compile(gl, gl.FRAGMENT_SHADER, fragment, "fragment"));
    gl.linkProgram(program);
    if (!gl.getProgramParameter(program, gl.LINK_STATUS)) {
      throw new Error("shader program failed to link: " + (gl.getProgramInfoLog(program) || "(no info log)"));
    }
    const w = canvas.width, h = canvas.height;
    gl.viewport(0, 0, w, h);
    gl.useProgram(program);
    gl.uniform3f(gl.getUniformLocation(program, "iResolution"), w, h, 1.0);
    gl.uniform1f(gl.getUniformLocation(program, "iTime"), (performance.now() - startTime) / 1000.0);
    gl.bindVertexArray(gl.createVertexArray());
    gl.drawArrays(gl.TRIANGLES, 0, 3);
    const pixels = new Uint8Array(w * h * 4);
    gl.readPixels(0, 0, w, h, gl.RGBA, gl.UNSIGNED_BYTE, pixels);
    const glError = gl.getError();
    if (glError !== gl.NO_ERROR) { throw new Error("WebGL error 0x" + glError.toString(16)); }
    let sum = 0, sumSq = 0;
    const n = w * h;
    for (let i = 0; i < pixels.length; i += 4) {
      const y = (0.2126 * pixels[i] + 0.7152 * pixels[i + 1] + 0.0722 * pixels[i + 2]) / 255.0;
      sum += y; sumSq += y * y;
    }
    const mean = sum / n;
    const std = Math.sqrt(Math.max(sumSq / n - mean * mean, 0));
    document.body.dataset.canvasStd = std.toFixed(6);
    document.body.dataset.canvas = "rendered";
    delete document.body.dataset.canvasError;
    status.textContent = "rendered " + w + "\u00d7" + h + ", luminance std " + std.toFixed(4);
  } catch (err) {
    const message = String(err && err.message ? err.message : err);
    console.error(message);
    document.body.dataset.canvas = "error";
    document.body.dataset.canvasError = message;
    status.textContent = message;
  }
}

window.addEventListener("load", function () {
  countImages();
  const start = performance.now();
  drawShader(start);
  const again = document.getElementById("render-again");
  if (again) { again.addEventListener("click", function () { drawShader(start); }); }
});
"""


def _resolve_item(out_dir: Path, section: str, item: Mapping[str, Any]) -> tuple[str, str]:
    """Check one item's ``src`` (relative, inside ``out_dir``, existing, a known
    kind) and return it as a POSIX path plus its kind, ``"img"`` or ``"video"``."""
    src = item.get("src")
    label = f"item {src!r} in section {section!r}"
    if not isinstance(src, str) or not src:
        raise ValueError(f"{label}: 'src' must be a non-empty relative path")
    rel = PurePosixPath(src.replace(os.sep, "/"))
    if rel.is_absolute() or ".." in rel.parts or Path(src).is_absolute():
        raise ValueError(f"{label}: 'src' must be relative to the output folder, without '..'")
    suffix = rel.suffix.lower()
    if suffix in IMAGE_SUFFIXES:
        kind = "img"
    elif suffix in VIDEO_SUFFIXES:
        kind = "video"
    else:
        raise ValueError(f"{label}: unsupported file type {suffix!r} (png, gif or mp4)")
    if not (out_dir / rel).is_file():
        raise ValueError(f"{label}: file {out_dir / rel} does not exist")
    return rel.as_posix(), kind


def _figure(src: str, kind: str, caption: str) -> str:
    url = html.escape(src, quote=True)
    alt = html.escape(caption or src, quote=True)
    if kind == "img":
        media = f'<img src="{url}" alt="{alt}" loading="eager">'
    else:
        media = f'<video src="{url}" autoplay loop muted playsinline></video>'
    cap = f"\n      <figcaption>{html.escape(caption)}</figcaption>" if caption else ""
    return f"    <figure>\n      {media}{cap}\n    </figure>"


def _shader_block(shader: str, caption: str) -> str:
    if "</script" in shader.lower():
        raise ValueError("shader source must not contain '</script'")
    w, h = CANVAS_SIZE
    cap = html.escape(caption) if caption else "Live shader (WebGL2)"
    return (
        "  <h2>Live shader</h2>\n"
        '  <figure id="live-figure">\n'
        f'    <canvas id="live" width="{w}" height="{h}"></canvas>\n'
        f'    <figcaption>{cap}<br><span id="live-status">not rendered yet</span></figcaption>\n'
        '    <button id="render-again" type="button">render again</button>\n'
        "  </figure>\n"
        f'  <script type="x-shader/x-fragment" id="scene-shader">\n{shader}\n  </script>\n'
    )


def write_index(
    out_dir: str | os.PathLike,
    sections: Sequence[Mapping[str, Any]],
    *,
    title: str = "sdf_fracture gallery",
    shader: str | None = None,
    shader_caption: str = "",
) -> Path:
    """Write ``out_dir/index.html``, a gallery of the given sections, and return its path.

    ``sections`` is a list of ``{"title": str, "items": [{"src": str, "caption": str}, ...]}``;
    each ``src`` is a path relative to ``out_dir`` (no ``..``) of an existing PNG or GIF
    (shown as ``<img>``) or MP4 (a muted, looping, autoplaying ``<video>``). ``shader`` is
    optional GLSL ES 3.00 source in Shadertoy form: it defines
    ``void mainImage(out vec4 fragColor, in vec2 fragCoord)`` and may use the uniforms
    ``iResolution`` (vec3, pixels) and ``iTime`` (float, seconds since load); it has no
    ``#version`` line or precision statements, which the page adds. It is drawn once on
    load into a 480x360 canvas.

    Every item is checked before anything is written, so a bad item raises ``ValueError``
    (naming it) and leaves any existing ``index.html`` as it was.
    """
    out = Path(out_dir)
    parts: list[str] = []
    for s_index, section in enumerate(sections):
        s_title = str(section.get("title", f"section {s_index + 1}"))
        figures = []
        for item in section.get("items", []):
            src, kind = _resolve_item(out, s_title, item)
            figures.append(_figure(src, kind, str(item.get("caption", ""))))
        grid = "\n".join(figures)
        parts.append(f'  <h2>{html.escape(s_title)}</h2>\n  <div class="grid">\n{grid}\n  </div>\n')
    if shader is not None:
        parts.append(_shader_block(shader, shader_caption))

    # JSON-encoded, so the header text is always a valid JS string
    script = (
        f'"use strict";\nconst SHADER_HEADER = {json.dumps(SHADER_HEADER)};\n'
        f"const SHADER_FOOTER = {json.dumps(SHADER_FOOTER)};" + SCRIPT
    )
    page = (
        "<!DOCTYPE html>\n"
        '<html lang="en">\n'
        "<head>\n"
        '  <meta charset="utf-8">\n'
        '  <meta name="viewport" content="width=device-width, initial-scale=1">\n'
        f"  <title>{html.escape(title)}</title>\n"
        f"  <style>\n{CSS}  </style>\n"
        "</head>\n"
        "<body>\n"
        f"  <h1>{html.escape(title)}</h1>\n" + "".join(parts) + f"  <script>\n{script}  </script>\n"
        "</body>\n"
        "</html>\n"
    )
    return atomic_write(out / "index.html", page.encode("utf-8"))
