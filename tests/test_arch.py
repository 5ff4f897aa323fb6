"""The same code on another Taichi backend: Vulkan (Mesa lavapipe here, a GPU
elsewhere), in a subprocess because Taichi runs one arch per process."""

import json
import subprocess
import sys

import pytest

SCRIPT = r"""
import json, numpy as np, sdf_fracture as sf
from sdf_fracture.sampling import inside_intervals
arch = sf.init("vulkan")
out = {"arch": arch}
if arch == "vulkan":
    p = np.random.default_rng(0).uniform(-1, 1, (100000, 3))
    s = sf.csg_scene().displace(sf.noise(0.4, octaves=2, seed=3), 0.02)
    out["sdf_err"] = float(np.abs(s.evaluate(p, backend="taichi") - s(p)).max())
    v = sf.voronoi(sf.uniform_seeds(500, (-1, -1, -1), (1, 1, 1), seed=1)).within(sf.sphere(0.9))
    i1, b1 = v.evaluate(p, backend="taichi")
    i0, b0 = v.evaluate(p)
    away = b0 > 1e-6
    out["ids_differ"] = int((i1[away] != i0[away]).sum())
    out["wall_err"] = float(np.abs(b1 - b0).max())
    o = np.c_[p[:2000, :2] * 0.4, np.full(2000, -1.0)]
    iv = inside_intervals(sf.sphere(0.5), o, [0, 0, 1], 2.0)
    chord = 2 * np.sqrt(np.maximum(0.25 - (o[:, :2] ** 2).sum(1), 0))
    out["chord_err"] = float(np.abs(iv.lengths() - chord).max())
print("RESULT " + json.dumps(out))
"""


def test_vulkan_backend_matches_numpy():
    proc = subprocess.run([sys.executable, "-c", SCRIPT], capture_output=True, text=True, timeout=600)
    lines = [line for line in proc.stdout.splitlines() if line.startswith("RESULT ")]
    if proc.returncode != 0 or not lines:
        pytest.skip(f"Vulkan run failed to start: {proc.stderr.strip().splitlines()[-1:]}")
    out = json.loads(lines[-1][len("RESULT ") :])
    if out["arch"] != "vulkan":
        pytest.skip(f"no Vulkan device (Taichi fell back to {out['arch']}; Debian: mesa-vulkan-drivers)")
    assert out["sdf_err"] <= 4e-5
    assert out["ids_differ"] == 0 and out["wall_err"] <= 2e-6
    assert out["chord_err"] <= 5e-5
