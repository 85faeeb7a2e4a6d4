"""Visit heat maps like the paper's Figs. 3-5 (matplotlib, Agg backend, no display)."""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def row_rectangles(layout):
    """``(x0, x1, y0, y1)`` in the layout's unit (ft) of each flower row q = 1..Q: the row's x
    extent, and the y extent of the cells that belong to it."""
    rows = np.asarray(layout.row_of_cell)
    out = []
    for q in range(1, int(layout.num_rows) + 1):
        cells = np.flatnonzero(rows == q)
        if not cells.size:
            continue
        iy = cells // layout.nx
        out.append((float(layout.row_x_left[q - 1]), float(layout.row_x_right[q - 1]),
                    float(layout.origin[1] + iy.min() * layout.cell_size),
                    float(layout.origin[1] + (iy.max() + 1) * layout.cell_size)))
    return out


def plot_visit_maps(layout, maps, titles, path, *, vmax=None, columns=None, suptitle=""):
    """Draw each visit map (M,) as a heat map of the field and save a PNG at ``path``.

    The colour scale saturates at ``vmax`` (default: the largest target, as the paper
    saturates at N^d = 100). ``columns`` maps per figure row (default: all in one row
    when <= 3 maps, else 2 columns: e.g. macro | micro). Cells are square (equal aspect), the
    figure is sized to the field's shape (no empty bands), the flower rows are outlined in
    white and the hive in red.
    """
    plt = _pyplot()
    maps = [np.asarray(m, dtype=float) for m in maps]
    if vmax is None:
        vmax = float(np.max(layout.target_visits_per_cell)) or None
    n = len(maps)
    cols = columns or (n if n <= 3 else 2)
    rows = int(np.ceil(n / cols))
    extent = (layout.origin[0], layout.origin[0] + layout.width, layout.origin[1], layout.origin[1] + layout.height)
    panel_w = 3.4
    panel_h = panel_w * layout.height / layout.width + 0.45      # the map plus its title and tick labels
    fig, axes = plt.subplots(rows, cols, figsize=(panel_w * cols + 1.1, panel_h * rows + (0.3 if suptitle else 0.0)),
                             squeeze=False, layout="constrained")
    image = None
    outlines = row_rectangles(layout)
    for k, ax in enumerate(axes.ravel()):
        if k >= n:
            ax.axis("off")
            continue
        grid = maps[k].reshape(layout.ny, layout.nx)
        image = ax.imshow(grid, origin="lower", extent=extent, vmin=0, vmax=vmax, cmap="viridis",
                          interpolation="nearest", aspect="equal")
        ax.set_title(titles[k], fontsize=8)
        ax.tick_params(labelsize=6)
        for x0, x1, y0, y1 in outlines:
            ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="white", linewidth=0.9))
        hx, hy = layout.hive.x_min, layout.hive.y_min
        ax.add_patch(plt.Rectangle((hx, hy), layout.hive.x_max - hx, layout.hive.y_max - hy,
                                   fill=False, edgecolor="red", linewidth=0.8))
    if image is not None:
        fig.colorbar(image, ax=axes.ravel().tolist(), shrink=0.8, label="flower visits (saturated)")
    if suptitle:
        fig.suptitle(suptitle, fontsize=9)
    fig.savefig(path, dpi=110, bbox_inches="tight")
    plt.close(fig)
    return path
