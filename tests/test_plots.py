"""Heat maps (issue 11 item 6): the figure is sized to the field (square cells, no empty
bands between or above the panels), and the flower rows are outlined."""

import numpy as np
import pytest

from conftest import SMALL


def _blank_rows(path):
    """(fraction of all-white pixel rows, longest all-white band as a fraction of the height)."""
    import matplotlib.image as mpimg

    img = mpimg.imread(path)[..., :3]
    blank = np.all(img > 0.99, axis=(1, 2))
    best = cur = 0
    for b in blank:
        cur = cur + 1 if b else 0
        best = max(best, cur)
    return blank.mean(), best / blank.size


@pytest.mark.parametrize("scenario", ["uniform", SMALL])
def test_heat_map_has_no_empty_bands(tmp_path, scenario):
    from field_world.scenario import load_scenario
    from hive_supervisor.plots import plot_visit_maps

    layout = load_scenario(scenario).layout
    maps = [np.random.default_rng(k).uniform(0, 30, layout.num_cells) for k in range(6)]
    path = plot_visit_maps(layout, maps, [f"map {k}" for k in range(6)], str(tmp_path / "v.png"), columns=2,
                           suptitle="visits")
    total, longest = _blank_rows(path)
    assert total < 0.10 and longest < 0.06, (total, longest)     # before the fix: 0.148 and 0.113


def test_row_rectangles_outline_each_flower_row(uniform):
    from hive_supervisor.plots import row_rectangles

    rects = row_rectangles(uniform.layout)
    assert len(rects) == uniform.layout.num_rows == 10
    x0, x1, y0, y1 = rects[0]
    assert (x0, x1) == (24.0, 32.0) and x1 - x0 == 8.0 and 0 <= y0 < y1 <= 100
    assert all(b[0] - a[0] == 12.0 for a, b in zip(rects, rects[1:]))          # the 12 ft pitch
