"""An animation of one micro sortie over the field (``pollinate animate``): robots, beacon,
hive, flower rows and the visits accumulating.

Frame ``k`` shows the sortie after ``s_k`` of its ``S`` steps: the micro model (eq. 2,
:class:`swarm_sim.micro.MicroModel`) flies the same random stream ``(seed, j, run 0, shard 0)``
for ``s_k`` steps (:meth:`MicroModel.simulate` with ``steps=s_k``); every step draws the same
numbers whatever the total, so frame ``k`` is the true state of the full sortie at ``s_k * dt``
and the last frame's visits are exactly :meth:`MicroModel.run_sortie`'s.
"""

from __future__ import annotations

import numpy as np


def frame_steps(total_steps: int, frames: int) -> list:
    """``frames`` step counts from 0 to ``total_steps`` (inclusive, increasing, distinct)."""
    frames = max(2, min(int(frames), int(total_steps) + 1))
    return sorted(set(int(round(s)) for s in np.linspace(0, total_steps, frames)))


def sortie_frames(model, params, n_robots: int, *, seed: int, sortie_index: int = 1, frames: int = 40):
    """``[(step, x, y, state, visits), ...]`` of one sortie at :func:`frame_steps` (positions ft)."""
    out = []
    for s in frame_steps(model.steps, frames):
        r = model.simulate(params, n_robots, seed=seed, sortie_index=sortie_index, return_positions=True, steps=s)
        out.append((s, r.x, r.y, r.state, r.visits))
    return out


def write_animation(layout, frames, params, path: str, *, dt: float, fps: int = 8, max_robots: int = 600,
                    vmax=None, title: str = "") -> str:
    """Draw ``frames`` (:func:`sortie_frames`) and save a GIF (``.gif``, Pillow) or an MP4
    (``.mp4``, needs ffmpeg); returns ``path``."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib import animation

    from hive_supervisor.plots import row_rectangles

    if vmax is None:
        vmax = float(np.max(layout.target_visits_per_cell)) or 1.0
    extent = (layout.origin[0], layout.origin[0] + layout.width, layout.origin[1], layout.origin[1] + layout.height)
    fig, ax = plt.subplots(figsize=(6.4, 6.4 * layout.height / layout.width + 0.6), layout="constrained")
    image = ax.imshow(np.zeros((layout.ny, layout.nx)), origin="lower", extent=extent, vmin=0, vmax=vmax,
                      cmap="viridis", interpolation="nearest", aspect="equal")
    fig.colorbar(image, ax=ax, shrink=0.8, label="flower visits so far (saturated)")
    for x0, x1, y0, y1 in row_rectangles(layout):
        ax.add_patch(plt.Rectangle((x0, y0), x1 - x0, y1 - y0, fill=False, edgecolor="white", linewidth=0.8))
    h = layout.hive
    ax.add_patch(plt.Rectangle((h.x_min, h.y_min), h.x_max - h.x_min, h.y_max - h.y_min, fill=False,
                               edgecolor="red", linewidth=1.0))
    ax.plot([params.beacon_x], [params.beacon_y], marker="*", color="orange", markersize=12, clip_on=False)
    n = frames[0][1].size
    pick = np.linspace(0, n - 1, min(n, max_robots)).astype(int) if n else np.array([], dtype=int)
    robots = ax.scatter([], [], s=4, c="white", edgecolors="black", linewidths=0.2)
    ax.set_xlim(extent[0], extent[1])
    ax.set_ylim(extent[2], extent[3])
    ax.set_xlabel("x [ft]")
    ax.set_ylabel("y [ft]")
    label = ax.set_title(title, fontsize=9)

    def draw(k):
        s, x, y, _state, visits = frames[k]
        image.set_data(np.asarray(visits, dtype=float).reshape(layout.ny, layout.nx))
        robots.set_offsets(np.column_stack([x[pick], y[pick]]) if pick.size else np.empty((0, 2)))
        label.set_text(f"{title}  t = {s * dt:.1f} s" if title else f"t = {s * dt:.1f} s")
        return image, robots, label

    anim = animation.FuncAnimation(fig, draw, frames=len(frames), blit=False)
    if str(path).lower().endswith(".mp4"):
        anim.save(path, writer=animation.FFMpegWriter(fps=fps))
    else:
        anim.save(path, writer=animation.PillowWriter(fps=fps))
    plt.close(fig)
    return path
