"""The result of an experiment, assembled and written (``pollinate optimize --out DIR`` and the hive node).

``DIR/params.yaml`` (loadable by ``pollinate evaluate --params``), ``DIR/result.json``,
``DIR/trace.png`` (objective per iteration, like the paper's Fig. 2) and ``DIR/visits.png``
(visit heat maps, macro vs micro per sortie, like Figs. 3-5); for a run over ROS 2 also the
run log ``DIR/ros_run.json`` and ``DIR/sorties.tsv``. ROS-free and simulator-free: both
transports of the experiment engine (the in-process loop and ``hive_supervisor_node``)
assemble their result with :func:`assemble_result` and write it through here. Every file
is written atomically (a temporary file in the same folder, then a rename), so a reader
never sees half a file.
"""

from __future__ import annotations

import contextlib
import json
import os
import tempfile

import numpy as np

from bee_agent.params import dump_params_file

from . import metrics


def plain(obj):
    """JSON-ready copy: arrays to lists, SortieParams to mappings, numpy scalars to floats."""
    from bee_agent.params import SortieParams

    if isinstance(obj, dict):
        return {str(k): plain(v) for k, v in obj.items() if not str(k).startswith("_")}
    if isinstance(obj, (list, tuple)):
        return [plain(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, (np.floating,)):
        return float(obj)
    if isinstance(obj, (np.integer,)):
        return int(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, SortieParams):
        return obj.to_mapping()
    return obj



def _file_mode() -> int:
    """The mode an ordinary ``open(path, "w")`` would give a new file (0666 less the umask):
    ``mkstemp`` creates its temporaries 0600, and a result file must not end up private."""
    umask = os.umask(0)
    os.umask(umask)
    return 0o666 & ~umask


def write_text_atomic(path: str, text: str) -> None:
    """Write ``text`` to ``path`` through a temporary file and a rename (fsync'd)."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + os.path.basename(path) + ".", dir=folder)
    os.fchmod(fd, _file_mode())
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


@contextlib.contextmanager
def atomic_path(path: str):
    """``with atomic_path(p) as tmp: write(tmp)``: a temporary path in ``p``'s folder (same
    extension, so writers that pick a format by the extension still do), fsync'd and
    renamed onto ``p`` when the block succeeds, removed when it fails."""
    folder = os.path.dirname(os.path.abspath(path))
    os.makedirs(folder, exist_ok=True)
    base = os.path.basename(path)
    fd, tmp = tempfile.mkstemp(prefix="." + base + ".", suffix=os.path.splitext(base)[1], dir=folder)
    os.fchmod(fd, _file_mode())
    os.close(fd)
    try:
        yield tmp
        with open(tmp, "rb") as fh:
            os.fsync(fh.fileno())
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


#: The files written into an output folder (their temporaries are ``.<name>.*``).
RESULT_FILES = ("params.yaml", "result.json", "trace.png", "visits.png", "ros_run.json", "sorties.tsv")


def remove_stale_temporaries(out: str) -> list:
    """Remove the temporary files (``.<name>.*`` of :data:`RESULT_FILES`) that a writer
    killed mid-write left in ``out``; they never were results. Returns their names."""
    if not os.path.isdir(out):
        return []
    gone = []
    for entry in os.listdir(out):
        if any(entry.startswith(f".{name}.") for name in RESULT_FILES):
            try:
                os.unlink(os.path.join(out, entry))
                gone.append(entry)
            except OSError:
                pass
    return gone


def write_json(path: str, obj) -> None:
    """``obj`` (made JSON-ready by :func:`plain`) as indented JSON, atomically."""
    write_text_atomic(path, json.dumps(plain(obj), indent=1, default=float) + "\n")


def closed_loop_section(closed, strategy) -> dict:
    """``result["closed_loop"]`` from a closed-loop run record (in process or over ROS 2)."""
    est = strategy.drift_estimator
    return {
        "true_wind": closed["true_wind"],
        "final_drift_estimate": closed["final_drift_estimate"],
        "final_micro_metrics": closed["final_metrics"],
        "shard_count": closed["shard_count"],
        "wall_time": closed["wall_time"],
        "estimator_evaluations": None if est is None else int(est.evaluations),
        "sorties": [{k: v for k, v in s.items() if k not in ("predicted_visits",)} for s in closed["sorties"]],
    }


def macro_section(macro, *, closed_loop: bool) -> dict:
    """``result["macro"]`` from :func:`hive_supervisor.evaluation.evaluate_macro`'s output."""
    out = {k: macro[k] for k in ("f1", "f2", "f3", "cultivar_mean_visits", "per_sortie_total_visits")}
    if "cultivar_ratio" in macro:
        out["cultivar_ratio"] = macro["cultivar_ratio"]
    if closed_loop:
        out["note"] = ("closed loop: macro metrics of the flown parameter sequence re-evaluated "
                       "open loop, without wind")
    return out


def write_result_files(out, scenario, strategy, result, params, macro, micro, closed, traces, *,
                       name, description, plots=True) -> None:
    """Write ``params.yaml``, ``result.json`` and (``plots``) ``trace.png``, ``visits.png``."""
    os.makedirs(out, exist_ok=True)
    summary = {f"macro_{k}": float(result["macro"][k]) for k in ("f1", "f2", "f3")}
    if micro is not None:
        summary.update({f"micro_{k}_mean": float(micro["per_run"][k]["mean"]) for k in ("f1", "f2", "f3")})
    if closed is not None:
        summary.update({f"closed_loop_{k}": float(closed["final_metrics"][k]) for k in ("f1", "f2", "f3")})
    with atomic_path(os.path.join(out, "params.yaml")) as tmp:
        dump_params_file(tmp, params, name=name, description=description, metrics=summary)
    write_json(os.path.join(out, "result.json"), result)
    if plots:
        figures(scenario, result, macro, micro, closed, traces, strategy, out)


def figures(scenario, result, macro, micro, closed, traces, strat, out):
    from .plots_trace import plot_trace

    metric = strat.planner.metric
    with atomic_path(os.path.join(out, "trace.png")) as tmp:
        if len(traces) == 1:
            plot_trace(traces[0], tmp, metric=metric,
                       title=f"{scenario.name}: {result['settings']['optimizer']} "
                             f"({result['settings']['strategy']} loop)")
        else:
            plot_trace(traces, tmp, metric=metric, labels=[f"sortie {j + 1}" for j in range(len(traces))],
                       title=f"{scenario.name}: {result['settings']['optimizer']} (closed loop, one plan per sortie)")
    from .plots import plot_visit_maps
    lay = scenario.layout
    maps, titles = [], []
    if closed is None:
        mac = macro["per_sortie_visits"]
        mic = micro["per_sortie_visits"] if micro is not None else None
        for j in range(mac.shape[0]):
            maps.append(mac[j]); titles.append(f"sortie {j + 1}: macro")
            if mic is not None:
                maps.append(mic[j]); titles.append(f"sortie {j + 1}: micro (mean of {micro['runs']})")
        maps.append(mac.sum(axis=0)); titles.append("all sorties: macro")
        if mic is not None:
            maps.append(mic.sum(axis=0)); titles.append("all sorties: micro")
    else:
        for s in closed["sorties"]:
            j = s["sortie"]
            if s["predicted_visits"] is not None:
                maps.append(s["predicted_visits"])
                d = s["drift_estimate"]
                titles.append(f"sortie {j}: macro" + (f" (drift {d[0]:.2f},{d[1]:.2f})" if d else ""))
            maps.append(s["uploaded_visits"]); titles.append(f"sortie {j}: micro upload")
        maps.append(np.sum([s["predicted_visits"] for s in closed["sorties"]], axis=0))
        titles.append("all sorties: macro predictions")
        maps.append(closed["visits"]); titles.append("all sorties: micro (recorded)")
    with atomic_path(os.path.join(out, "visits.png")) as tmp:
        plot_visit_maps(lay, maps, titles, tmp, columns=2,
                        suptitle=f"{scenario.name}: flower visits per sortie, macro vs micro")


# ------------------------------------------------------------------------------------
# the closed-loop run record, the same whether the uploads came in process or over ROS 2
# ------------------------------------------------------------------------------------
def plan_info(info: dict) -> dict:
    """Planner diagnostics without the (long) trace."""
    return {k: v for k, v in (info or {}).items() if k != "trace"}


def sortie_entry(strategy, j: int, *, plan_wall_time: float, micro_wall_time: float) -> dict:
    """What the hive knows of flown sortie ``j`` (1-based) once its upload is recorded."""
    rec = strategy.records[j - 1]
    layout = strategy.layout
    visits = np.asarray(rec.uploaded_visits)
    after = np.sum([r.uploaded_visits for r in strategy.records[:j]], axis=0)
    predicted = None if rec.predicted_visits is None else np.asarray(rec.predicted_visits)
    entry = {
        "sortie": j,
        "params": rec.params.to_mapping(),
        "drift_estimate": None if rec.drift_estimate is None else [float(x) for x in rec.drift_estimate],
        "predicted_visits": predicted,
        "uploaded_visits": visits,
        "uploaded_total": float(np.sum(visits)),
        "predicted_total": None if predicted is None else float(np.sum(predicted)),
        "metrics_after": metrics.summary(after, layout),
        "plan": plan_info(rec.extra),
        "plan_wall_time": plan_wall_time,
        "micro_wall_time": micro_wall_time,
    }
    if predicted is not None:
        entry["predicted_metrics_after"] = metrics.all_metrics(after - visits + predicted,
                                                               layout.target_visits_per_cell)
    if rec.robots_flown is not None:
        entry["robots_flown"] = int(rec.robots_flown)
        entry["robots_returned"] = int(rec.robots_returned)
    if "failure_estimate" in rec.extra:
        entry["failure_estimate"] = dict(rec.extra["failure_estimate"])
    return entry


def closed_loop_record(strategy, sorties, *, seed, shard_count, robots, true_wind, wall_time) -> dict:
    """The whole run: per-sortie entries, uploads, final metrics and the final drift estimate."""
    final_drift = None
    est = strategy.drift_estimator
    if est is not None and strategy.records:
        final_drift = [float(x) for x in est.estimate([r.params for r in strategy.records],
                                                      [r.uploaded_visits for r in strategy.records])]
    total = strategy.recorded_visits
    record = {
        "mode": strategy.mode,
        "horizon": strategy.horizon,
        "seed": int(seed),
        "shard_count": int(shard_count),
        "robots": int(robots),
        "true_wind": None if true_wind is None else [float(true_wind[0]), float(true_wind[1])],
        "sorties": sorties,
        "params": [r.params for r in strategy.records],
        "uploads": np.stack([r.uploaded_visits for r in strategy.records]),
        "visits": total,
        "final_metrics": metrics.summary(total, strategy.layout),
        "final_drift_estimate": final_drift,
        "wall_time": wall_time,
    }
    fest = getattr(strategy, "failure_estimator", None)
    if fest is not None and strategy.records:
        record["final_failure_estimate"] = fest.estimate(strategy.records).as_dict()
    return record


# ------------------------------------------------------------------------------------
# the result of a plan or a closed loop, the same for both transports
# ------------------------------------------------------------------------------------
def assemble_result(scenario, strategy, *, params, robots, optimization_wall_time, closed=None,
                    validation_runs=0, extra=None) -> dict:
    """``result.json`` of an experiment, without the micro validation (which only the
    offline tools can run): scenario, the strategy's settings, the parameters flown or
    planned, the planner's evaluations and trace(s), the macro re-evaluation of the
    parameters and, for a closed loop (``closed``: :func:`closed_loop_record`), the
    closed-loop section. ``extra`` (e.g. ``transport``, ``experiment_id``) is merged in.
    Returns ``(result, macro, traces)``: the dict, the macro evaluation and the traces
    (what :func:`write_result_files` also needs)."""
    from .evaluation import evaluate_macro

    settings = dict(strategy.settings)
    n = int(robots)
    result = {"scenario": scenario.name, "scenario_source": scenario.source, "settings": settings,
              "robots": n, "sorties": scenario.objective.sorties, "validation_runs": int(validation_runs)}
    result.update(extra or {})
    if closed is None:
        info = strategy.records[0].extra if strategy.records else {}
        traces = [info.get("trace", [])]
        result["evaluations"] = int(info.get("evaluations", 0))
        result["optimizer_info"] = plan_info(info)
    else:
        traces = [r.extra.get("trace", []) for r in strategy.records]
        result["evaluations"] = int(sum(int(r.extra.get("evaluations", 0)) for r in strategy.records))
        result["closed_loop"] = closed_loop_section(closed, strategy)
    result["wall_time_optimization"] = float(optimization_wall_time)
    result["params"] = [p.to_mapping() for p in params]
    macro = evaluate_macro(scenario, params, scheme=settings.get("scheme", "paper"),
                           accounting=settings.get("accounting", "cumulative"), robots=n)
    result["macro"] = macro_section(macro, closed_loop=closed is not None)
    result["trace"] = traces[0] if closed is None else traces
    return result, macro, traces


def write_closed_loop_files(out, scenario, strategy, closed, *, plots=True, source="pollinate optimize",
                            extra=None, micro_validation=None, micro=None, validation_runs=0,
                            optimization_wall_time=None) -> dict:
    """Assemble (:func:`assemble_result`) and write (:func:`write_result_files`) the result of
    a closed-loop run record ``closed`` into ``out``; returns the result dict.
    ``micro_validation``/``micro``: the section and the micro evaluation of the offline
    validation, where there is one; ``optimization_wall_time`` defaults to the planning
    time summed over the sorties."""
    if optimization_wall_time is None:
        optimization_wall_time = sum(s["plan_wall_time"] for s in closed["sorties"])
    params = list(closed["params"])
    result, macro, traces = assemble_result(scenario, strategy, params=params, robots=closed["robots"],
                                            closed=closed, optimization_wall_time=optimization_wall_time,
                                            validation_runs=validation_runs, extra=extra)
    if micro_validation is not None:
        result["micro_validation"] = micro_validation
    result["wall_time"] = closed["wall_time"]
    st = strategy.settings
    write_result_files(out, scenario, strategy, result, params, macro, micro, closed, traces, plots=plots,
                       name=f"{scenario.name}-{strategy.mode}-{st.get('optimizer', '')}",
                       description=f"{source} --scenario {scenario.name} --strategy {strategy.mode} --optimizer "
                                   f"{st.get('optimizer', '')} --seed {closed['seed']} (N={closed['robots']}, "
                                   f"{closed['shard_count']} shard(s), {st.get('scheme', 'paper')}, "
                                   f"{st.get('accounting', 'cumulative')})")
    return result


def write_experiment_files(out, engine, record, *, plots=True, source="", extra=None, run_log_extra=None) -> None:
    """The files of an ended experiment (:class:`hive_supervisor.experiment.Experiment`):
    the result files of :func:`write_closed_loop_files` when it is done (``record``: its
    :meth:`~hive_supervisor.experiment.Experiment.record`), and the run log
    (:func:`write_run_log`) either way, its ``status`` ``done``, ``failed`` or
    ``interrupted`` (:attr:`~hive_supervisor.experiment.Experiment.outcome`)."""
    status = engine.outcome or "failed"
    remove_stale_temporaries(out)
    if status == "done":
        write_closed_loop_files(out, engine.scenario, engine.strategy, record, plots=plots, source=source,
                                extra=extra)
    write_run_log(out, engine.run_log(status=status, extra=run_log_extra))


SORTIE_COLUMNS = ("sortie", "v", "D", "k_hov", "x_B", "y_B", "r_v", "visits", "f1", "f2", "f3", "plan_s", "wait_s")


def sorties_tsv(rows) -> str:
    """The run log's rows (``Experiment.run_log()["sorties"]``) as a TSV table."""
    lines = ["\t".join(SORTIE_COLUMNS)]
    for row in rows:
        vals = []
        for c in SORTIE_COLUMNS:
            v = row[c]
            if isinstance(v, list):
                v = "[" + ",".join(f"{x:.4g}" for x in v) + "]"
            elif isinstance(v, float):
                v = f"{v:.4f}" if c in ("f1", "f2") else f"{v:.4g}"
            vals.append(str(v))
        lines.append("\t".join(vals))
    return "\n".join(lines) + "\n"


def write_run_log(out: str, info: dict) -> None:
    """``out/ros_run.json`` (``info``: :meth:`hive_supervisor.experiment.Experiment.run_log`)
    and ``out/sorties.tsv``."""
    write_json(os.path.join(out, "ros_run.json"), info)
    write_text_atomic(os.path.join(out, "sorties.tsv"), sorties_tsv(info["sorties"]))
