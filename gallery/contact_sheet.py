"""Contact sheet of every pattern script: slices in the xy and xz planes
coloured by cell, walls darkened by the exact boundary distance.

Run:  python gallery/contact_sheet.py [--out gallery/patterns.png] [--size 320]
"""

from __future__ import annotations

import argparse
from pathlib import Path

import numpy as np

import sdf_fracture as sf

ROOT = Path(__file__).resolve().parents[1]


def cell_colours(n: int) -> np.ndarray:
    """Distinct, stable colours per cell id (golden-ratio hues)."""
    import matplotlib.colors as mc

    h = np.mod(np.arange(n) * 0.618033988749895, 1.0)
    s = 0.45 + 0.35 * np.mod(np.arange(n) * 0.371, 1.0)
    v = 0.75 + 0.25 * np.mod(np.arange(n) * 0.529, 1.0)
    return mc.hsv_to_rgb(np.stack([h, s, v], axis=1))


def render_slice(pattern: sf.Pattern, axis: int, size: int, extent: float, offset: float = 0.07) -> np.ndarray:
    """RGB image (size, size, 3) of the plane ``p[axis] = offset``.  Exact
    patterns darken walls by their boundary distance; warped ones (whose
    distance is only a bound) by where the cell id changes."""
    t = np.linspace(-extent, extent, size)
    u, v = np.meshgrid(t, t[::-1], indexing="xy")
    pts = np.full((size * size, 3), offset)
    free = [a for a in range(3) if a != axis]
    pts[:, free[0]] = u.reshape(-1)
    pts[:, free[1]] = v.reshape(-1)
    ids, bd = pattern.evaluate(pts, backend="taichi")
    rgb = cell_colours(pattern.n_cells)[ids]
    pixel = 2 * extent / size
    if pattern.exact:
        shade = np.clip(bd / (1.5 * pixel), 0, 1) ** 0.5
    else:
        grid = ids.reshape(size, size)
        edge = np.zeros_like(grid, dtype=bool)
        edge[:, 1:] |= grid[:, 1:] != grid[:, :-1]
        edge[1:, :] |= grid[1:, :] != grid[:-1, :]
        shade = np.where(edge.reshape(-1), 0.0, 1.0)
    return (rgb * (0.15 + 0.85 * shade[:, None])).reshape(size, size, 3)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--out", type=Path, default=ROOT / "gallery" / "patterns.png")
    ap.add_argument("--size", type=int, default=320)
    args = ap.parse_args()
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    sf.init("cpu")
    scripts = sorted((ROOT / "patterns").glob("*.py"))
    fig, axes = plt.subplots(2, len(scripts), figsize=(2.6 * len(scripts), 5.6))
    for col, path in enumerate(scripts):
        pattern = sf.load_pattern(path)
        for row, axis in enumerate((2, 1)):
            ax = axes[row, col]
            ax.imshow(render_slice(pattern, axis, args.size, 1.3), extent=(-1.3, 1.3, -1.3, 1.3))
            ax.set_xticks([])
            ax.set_yticks([])
            if row == 0:
                ax.set_title(f"{path.stem}\n{pattern.n_cells} cells", fontsize=9)
            if col == 0:
                ax.set_ylabel(["z = 0.07 (xy plane)", "y = 0.07 (xz plane)"][row], fontsize=9)
        print(f"  {path.stem}: {pattern.n_cells} cells")
    fig.suptitle(
        "sdf_fracture pattern scripts (patterns/*.py), coloured by cell, walls from the exact boundary distance",
        fontsize=10,
    )
    fig.tight_layout()
    args.out.parent.mkdir(parents=True, exist_ok=True)
    tmp = args.out.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=110)
    tmp.replace(args.out)
    print(f"wrote {args.out}")


if __name__ == "__main__":
    main()
