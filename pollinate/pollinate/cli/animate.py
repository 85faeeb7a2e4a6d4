"""``pollinate animate``: an animation of one micro sortie (GIF; MP4 too where ffmpeg exists)."""

from __future__ import annotations

import os
import shutil

from .common import add_scenario_option, load_checked


def add_parser(sub):
    p = sub.add_parser("animate", help="animate one micro sortie over the field (GIF, and MP4 with ffmpeg)",
                       description="Fly one sortie of a parameter file with the micro model (the scenario's "
                                   "wind) and write an animation of it: robots, beacon, hive, flower rows and "
                                   "the visits accumulating.")
    add_scenario_option(p, default="uniform")
    p.add_argument("--params", default="paper-table-2", metavar="NAME|PATH",
                   help="parameter file, built-in name or optimize output folder (default: paper-table-2)")
    p.add_argument("--sortie", type=int, default=1, help="which sortie of the file (1-based, default 1)")
    p.add_argument("--seed", type=int, default=0, help="micro-model seed (default 0)")
    p.add_argument("--robots", type=int, default=None, help="override N (default: the scenario's)")
    p.add_argument("--frames", type=int, default=40, help="frames over the sortie (2..500, default 40)")
    p.add_argument("--fps", type=int, default=8, help="frames per second (1..60, default 8)")
    p.add_argument("--out", default="sortie.gif", metavar="FILE.gif",
                   help="the GIF to write (default sortie.gif); an MP4 beside it when ffmpeg exists")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    from swarm_sim.micro import MicroModel

    from ..animation import sortie_frames, write_animation

    if not 2 <= args.frames <= 500:
        raise ValueError(f"--frames: expected 2..500, got {args.frames}")
    if not 1 <= args.fps <= 60:
        raise ValueError(f"--fps: expected 1..60, got {args.fps}")
    if args.seed < 0:
        raise ValueError(f"--seed: must be >= 0, got {args.seed}")
    if args.robots is not None and not 1 <= args.robots <= 1_000_000:
        raise ValueError(f"--robots: expected 1..1000000, got {args.robots}")
    if not args.out.lower().endswith(".gif") or os.path.isdir(args.out):
        raise ValueError(f"--out: expected a .gif file name, got {args.out!r}")
    scenario, params = load_checked(args.scenario, args.params, robots=args.robots)
    if not 1 <= args.sortie <= len(params):
        raise ValueError(f"--sortie: expected 1..{len(params)}, got {args.sortie}")
    p = params[args.sortie - 1]
    model = MicroModel.from_scenario(scenario)
    frames = sortie_frames(model, p, scenario.swarm.robots, seed=args.seed, sortie_index=args.sortie,
                           frames=args.frames)
    os.makedirs(os.path.dirname(os.path.abspath(args.out)), exist_ok=True)
    title = f"{scenario.name}, sortie {args.sortie}, N={scenario.swarm.robots}"
    write_animation(scenario.layout, frames, p, args.out, dt=model.dt, fps=args.fps, title=title)
    print(f"wrote {args.out} ({len(frames)} frames, {frames[-1][4].sum():.0f} visits)")
    if shutil.which("ffmpeg"):
        mp4 = args.out[:-4] + ".mp4"
        write_animation(scenario.layout, frames, p, mp4, dt=model.dt, fps=args.fps, title=title)
        print(f"wrote {mp4}")
    return 0
