"""`pollinate animate` (issue 11 item 6): frame k is the true state of the sortie after s_k steps
(its last frame's visits are exactly the full sortie's), and the CLI writes a GIF of them."""

import subprocess
import sys

import numpy as np
import pytest



def test_frames_are_the_sortie_itself(ros_small):
    from bee_agent.params import SortieParams
    from pollinate.animation import frame_steps, sortie_frames
    from swarm_sim.micro import MicroModel

    model = MicroModel.from_scenario(ros_small)
    p = SortieParams(5.0, 3.0, [0.5] * 3, -10.0, 20.0, 2)
    frames = sortie_frames(model, p, 200, seed=3, sortie_index=2, frames=6)
    steps = [f[0] for f in frames]
    assert steps == frame_steps(model.steps, 6) and steps[0] == 0 and steps[-1] == model.steps
    totals = [f[4].sum() for f in frames]
    assert totals[0] == 0 and all(a <= b for a, b in zip(totals, totals[1:]))     # visits accumulate
    np.testing.assert_array_equal(frames[-1][4], model.run_sortie(p, 200, seed=3, sortie_index=2))


def test_cli_writes_a_gif(tmp_path):
    from PIL import Image

    out = tmp_path / "a.gif"
    proc = subprocess.run([sys.executable, "-m", "pollinate.cli", "animate", "--scenario", "uniform", "--params",
                           "paper-table-2", "--frames", "5", "--robots", "100", "--out", str(out)],
                          capture_output=True, text=True, timeout=120, cwd=str(tmp_path))
    if proc.returncode == 2 and "--params" in proc.stderr:
        pytest.fail(proc.stderr)
    assert proc.returncode == 0, proc.stderr
    assert Image.open(out).n_frames == 5


@pytest.mark.parametrize("args,option", [(["--frames", "1"], "--frames"), (["--out", "x.png"], "--out"),
                                         (["--sortie", "9"], "--sortie")])
def test_cli_bad_options_exit_2(tmp_path, args, option):
    proc = subprocess.run([sys.executable, "-m", "pollinate.cli", "animate", *args], capture_output=True, text=True,
                          timeout=60, cwd=str(tmp_path))
    assert proc.returncode == 2 and option in proc.stderr and len(proc.stderr.strip().splitlines()) == 1, proc.stderr
