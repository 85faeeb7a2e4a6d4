"""Regenerate tests/data/golden_table2.npz: Table II visits of today's models (features off).

Run once, before a change that must not alter results; tests/test_golden.py compares against it.
The 9-point stencil of the accurate scheme (issue 12 item 1) changed "macro_accurate" on purpose;
the file was then rewritten with every other array copied from the previous one unchanged and
the previous "macro_accurate" kept as "macro_accurate_5point" (the 5-point option, bit for bit).
    .venv/bin/python tests/data/make_golden_table2.py
"""
import os

import numpy as np

from bee_agent.params import load_params_file
from field_world.scenario import load_scenario
from hive_supervisor.macro import MacroModel
from hive_supervisor.macro.accurate import AccurateOptions
from swarm_sim.micro import MicroModel

HERE = os.path.dirname(os.path.abspath(__file__))
PARAMS = os.path.join(HERE, "..", "..", "hive_supervisor", "hive_supervisor", "data", "params", "paper-table-2.yaml")
SEED, N_MICRO = 20261215, 3000


def compute():
    sc = load_scenario("uniform")
    table = load_params_file(PARAMS)
    n = sc.swarm.robots
    out = {}
    for scheme in ("paper", "accurate"):
        m = MacroModel.from_scenario(sc, scheme=scheme)
        out[f"macro_{scheme}"] = np.stack([m.simulate(p, n).visits for p in table])
    # the accurate scheme's first (5-point) stencil: its golden is the former "macro_accurate",
    # written before the 9-point stencil became the default
    m = MacroModel.from_scenario(sc, scheme="accurate", accurate_options=AccurateOptions(stencil="5-point"))
    out["macro_accurate_5point"] = np.stack([m.simulate(p, n).visits for p in table])
    mi = MicroModel.from_scenario(sc)
    out["micro"] = np.stack([mi.run_sortie(p, N_MICRO, seed=SEED, sortie_index=j + 1) for j, p in enumerate(table)])
    return out


if __name__ == "__main__":
    np.savez_compressed(os.path.join(HERE, "golden_table2.npz"), **compute())
