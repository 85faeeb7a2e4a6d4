"""Options and loaders shared by the ``pollinate`` subcommands."""

from __future__ import annotations

import json
import os
from importlib import resources

from bee_agent.params import ParamsError, load_params_file
from field_world.scenario import load_scenario

from hive_supervisor.metrics import ACCOUNTINGS

DEFAULT_SCHEME = "paper"


def add_scenario_option(parser, required=False, default=None):
    parser.add_argument("--scenario", required=required, default=default, metavar="NAME|PATH",
                        help="built-in scenario (uniform, nonuniform, wind, failures, battery, ...) or a scenario YAML file"
                             + (f" (default: {default})" if default else ""))


def add_model_options(parser):
    from hive_supervisor.macro import SCHEMES

    parser.add_argument("--scheme", choices=SCHEMES, default=DEFAULT_SCHEME,
                        help="macro-model rate scheme (default: paper, the paper's k^d + k^v1 - k^v2)")
    parser.add_argument("--accounting", choices=ACCOUNTINGS, default="cumulative",
                        help="multi-sortie accounting: cumulative visits after the last sortie (default), "
                             "or eq. (17) read literally (paper-eq17)")


def check_runs(runs: int) -> None:
    """``--runs`` must be at least 1 (a mean of no runs is not a result)."""
    if runs < 1:
        raise ValueError(f"--runs: must be >= 1, got {runs}")


def builtin_params() -> list:
    folder = resources.files("hive_supervisor") / "data" / "params"
    return sorted(p.name[:-5] for p in folder.iterdir() if p.name.endswith(".yaml"))


def resolve_params(name_or_path: str) -> list:
    """Load a parameter file by path or built-in name (paper-table-2, -3, -4)."""
    if os.path.isfile(name_or_path):
        path = name_or_path
    else:
        if os.path.isdir(name_or_path) and os.path.isfile(os.path.join(name_or_path, "params.yaml")):
            path = os.path.join(name_or_path, "params.yaml")
        else:
            cand = resources.files("hive_supervisor") / "data" / "params" / f"{name_or_path}.yaml"
            if not cand.is_file():
                raise ParamsError(f"--params {name_or_path!r}: no such file, and not a built-in parameter set "
                                  f"(built-in: {', '.join(builtin_params())})")
            path = str(cand)
    return load_params_file(path)


def load_checked(scenario_name: str, params_name: str | None, robots: int | None = None, wind="keep"):
    """Scenario (with overrides) and its parameter list, checked against each other."""
    scenario = load_scenario(scenario_name)
    if robots is not None or wind != "keep":
        scenario = scenario.with_overrides(robots=robots, wind=wind)
    params = None
    if params_name is not None:
        q = scenario.layout.num_rows
        params = [p.for_rows(q) for p in resolve_params(params_name)]
        for j, p in enumerate(params, start=1):
            try:
                p.check(num_rows=q, dt=scenario.swarm.dt)
            except ParamsError as exc:
                raise ParamsError(f"--params sortie {j}: {exc}") from None
    return scenario, params


def write_json(path: str, obj) -> None:
    directory = os.path.dirname(os.path.abspath(path))
    os.makedirs(directory, exist_ok=True)
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(obj, fh, indent=1)
        fh.write("\n")
