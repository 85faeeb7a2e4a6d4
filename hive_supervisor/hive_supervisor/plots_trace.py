"""Optimisation traces like the paper's Fig. 2: the objective and ``y_B`` per iteration."""

from __future__ import annotations

import numpy as np


def _pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def plot_trace(traces, path, *, metric="f", labels=None, title=""):
    """Save a two-panel PNG: the objective (current and best) and ``y_B`` of each sortie
    against the macro evaluations used.

    ``traces`` is one trace (a list of dicts with ``evaluations``, ``f``, ``best``,
    ``y_B``) or a list of them (closed loop: one per planned sortie, drawn one after
    the other on a common evaluation axis, labelled by ``labels``).
    """
    plt = _pyplot()
    if traces and isinstance(traces[0], dict):
        traces = [traces]
    labels = labels or [None] * len(traces)
    fig, (ax_y, ax_f) = plt.subplots(2, 1, figsize=(6.4, 5.6), sharex=True)
    offset = 0
    styles = ["-", "--", ":", "-."]
    for t_idx, (trace, lab) in enumerate(zip(traces, labels)):
        if not trace:
            continue
        ev = np.array([e.get("evaluations", k) for k, e in enumerate(trace)], dtype=float) + offset
        f = np.array([e.get("f", np.nan) for e in trace], dtype=float)
        best = np.array([e.get("best", np.nan) for e in trace], dtype=float)
        yb = [e.get("y_B") or [] for e in trace]
        n_s = max((len(y) for y in yb), default=0)
        for j in range(n_s):
            y = np.array([row[j] if j < len(row) else np.nan for row in yb], dtype=float)
            name = f"sortie {j + 1}" if len(traces) == 1 else (lab or f"plan {t_idx + 1}")
            ax_y.plot(ev, y, styles[j % len(styles)], linewidth=0.9, label=name if (j == 0 or len(traces) == 1) else None,
                      color=None if len(traces) == 1 else f"C{t_idx % 10}")
        ax_f.plot(ev, f, linewidth=0.6, alpha=0.6, color=f"C{t_idx % 10}")
        ax_f.plot(ev, best, linewidth=1.4, color=f"C{t_idx % 10}",
                  label=("best" if len(traces) == 1 else (lab or f"plan {t_idx + 1}")))
        if len(traces) > 1:
            ax_f.axvline(offset, color="0.8", linewidth=0.5)
            offset = ev[-1]
    ax_y.set_ylabel("y_B (ft)")
    ax_y.legend(fontsize=7, loc="best")
    ax_f.set_ylabel(f"{metric}(P) (macro)")
    ax_f.set_xlabel("macro evaluations")
    ax_f.legend(fontsize=7, loc="best")
    if title:
        fig.suptitle(title, fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
