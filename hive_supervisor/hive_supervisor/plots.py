"""Visit heat maps like the paper's Figs. 3-5 (matplotlib, Agg backend, no display)."""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_visit_maps(layout, maps, titles, path, *, vmax=None, columns=None, suptitle=""):
    """Draw each visit map (M,) as a heat map of the field and save a PNG at ``path``.

    The colour scale saturates at ``vmax`` (default: the largest target, as the paper
    saturates at N^d = 100). ``columns`` maps per figure row (default: all in one row
    when <= 3 maps, else 2 columns: e.g. macro | micro).
    """
    plt = _pyplot()
    maps = [np.asarray(m, dtype=float) for m in maps]
    if vmax is None:
        vmax = float(np.max(layout.target_visits_per_cell)) or None
    n = len(maps)
    cols = columns or (n if n <= 3 else 2)
    rows = int(np.ceil(n / cols))
    extent = (layout.origin[0], layout.origin[0] + layout.width, layout.origin[1], layout.origin[1] + layout.height)
    fig, axes = plt.subplots(rows, cols, figsize=(3.6 * cols, 2.9 * rows), squeeze=False)
    image = None
    for k, ax in enumerate(axes.ravel()):
        if k >= n:
            ax.axis("off")
            continue
        grid = maps[k].reshape(layout.ny, layout.nx)
        image = ax.imshow(grid, origin="lower", extent=extent, vmin=0, vmax=vmax, cmap="viridis",
                          interpolation="nearest")
        ax.set_title(titles[k], fontsize=8)
        ax.tick_params(labelsize=6)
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
