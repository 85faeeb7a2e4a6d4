"""``pollinate layout``: the field's map and counts."""

from __future__ import annotations

import json

from field_world.scenario import load_scenario

from .common import add_scenario_option, write_json


def add_parser(sub):
    p = sub.add_parser("layout", help="print the field map and counts (nx, ny, M, M_F, M_H, cells per row)",
                       description="Print the field of a scenario as an ASCII map (north up; H hive, "
                                   "1/2 cultivar, . no flowers) and its counts.")
    add_scenario_option(p, default="uniform")
    p.add_argument("--json", metavar="FILE", help="also write the counts and the layout arrays as JSON")
    p.set_defaults(run=run)
    return p


def run(args) -> int:
    scenario = load_scenario(args.scenario)
    layout = scenario.layout
    counts = layout.counts()
    print(f"scenario {scenario.name}: {scenario.description}")
    print(layout.ascii_map())
    print(json.dumps(counts))
    if args.json:
        write_json(args.json, {"counts": counts, "layout": layout.to_dict()})
        print(f"wrote {args.json}")
    return 0
