"""Incremental closed-loop planning: what the sorties share, kept across plans, and bounded.

A sortie's macro visit map ``mu_V(p, t_s)`` (eq. 19) depends on its parameters, the
field, the swarm settings, the scheme and the drift in ``k^v`` -- not on the earlier
sorties (the model is linear and every sortie starts at the hive). Only the objective
(the visits recorded so far) changes from sortie to sortie. So the single-sortie library
of the adjoint search can be computed once per

    (scenario fingerprint, scheme, integrator, backend, robots, seed, drift estimate)

and every plan of the closed loop is then a combination search over it against the
current objective plus a short adjoint refinement (see
:meth:`hive_supervisor.optimize.Planner.plan` with ``incremental=True``).

This module holds the pieces:

* :func:`scenario_fingerprint` -- a hash of what the maps depend on in a scenario (field,
  swarm, bounds, shared ``k_hov``; not the targets, the wind or the sortie count);
* :func:`quantise_drift` -- the drift estimate rounded to a grid step (the key's drift);
* :class:`LibraryCache` -- libraries of visit maps by key, least recently used dropped
  first, bounded in entries **and** bytes (every map counted), with a nearest-drift
  look-up within a tolerance.
"""

from __future__ import annotations

import hashlib
import json
import math
from collections import OrderedDict

import numpy as np

LIBRARY_BYTES = 2 ** 30
"""Default memory bound of the visit maps a planner keeps across plans (1 GiB: about 150,000
maps of the paper's 875-cell field; 1,500 at the 100x field)."""

DRIFT_STEP = 0.1
"""Default grid step of the drift key (length/s): an estimate is rounded to it."""

DRIFT_TOLERANCE = 0.25
"""Default distance (length/s, Euclidean, between rounded drifts) within which an incremental
plan reuses the library of another drift instead of building one."""


def scenario_fingerprint(scenario) -> str:
    """SHA-256 (hex) of the parts of ``scenario`` a single-sortie visit map depends on: its
    ``field`` and ``swarm`` mappings, its ``bounds`` and ``objective.shared_k_hov`` (the
    library's parameter box). The targets, the metric, the sortie count, the strategy and
    the wind (felt by the micro model only) are left out."""
    raw = dict(getattr(scenario, "raw", None) or {})
    obj = raw.get("objective") or {}
    part = {"field": raw.get("field"), "swarm": raw.get("swarm"),
            "bounds": {k: np.ravel(v).tolist() for k, v in sorted(scenario.bounds.items())},
            "shared_k_hov": bool(obj.get("shared_k_hov", scenario.objective.shared_k_hov)),
            "cells": int(scenario.layout.num_cells)}
    text = json.dumps(part, sort_keys=True, default=_plain)
    return hashlib.sha256(text.encode()).hexdigest()


def _plain(x):
    if isinstance(x, np.ndarray):
        return x.tolist()
    if isinstance(x, (np.integer, np.floating)):
        return x.item()
    return str(x)


def quantise_drift(drift, step: float = DRIFT_STEP) -> tuple:
    """``drift`` (None = no drift) rounded to multiples of ``step`` (length/s), as a tuple of
    two floats; ``-0.0`` becomes ``0.0`` so that equal keys compare equal."""
    if not (isinstance(step, (int, float)) and math.isfinite(step) and step > 0):
        raise ValueError(f"drift_step: expected a positive number of length/s, got {step!r}")
    if drift is None:
        return (0.0, 0.0)
    out = []
    for x in (float(drift[0]), float(drift[1])):
        q = round(round(x / step) * step, 10)
        out.append(q + 0.0)
    return tuple(out)


def entry_bytes(entry: dict) -> int:
    """Bytes of the visit maps held by a library entry (its library and its warm entries)."""
    n = 0
    for part in ("library", "warm"):
        if part in entry and entry[part] is not None:
            n += int(np.asarray(entry[part][1]).nbytes)
    return n


class LibraryCache:
    """Libraries of single-sortie visit maps by key, bounded in entries and in bytes.

    An entry is a dict ``{"library": (params, maps), "warm": (params, maps), ...}``: the
    quasi-random library and the maps earlier plans refined with the same key. The cache
    never holds more than ``max_entries`` entries nor more than ``max_bytes`` bytes of
    maps (:func:`entry_bytes`, summed): :meth:`put` drops the least recently used entries
    first, and an entry that alone exceeds ``max_bytes`` is cut (its warm entries from the
    oldest, then its library to its first maps -- a Sobol prefix). :meth:`get` and
    :meth:`nearest` mark an entry as recently used.
    """

    def __init__(self, max_entries: int = 4, max_bytes: int = LIBRARY_BYTES):
        if int(max_entries) < 1:
            raise ValueError(f"library_cache_size: expected at least 1 library, got {max_entries!r}")
        if int(max_bytes) < 1:
            raise ValueError(f"library_bytes: expected a positive number of bytes, got {max_bytes!r}")
        self.max_entries = int(max_entries)
        self.max_bytes = int(max_bytes)
        self._d = OrderedDict()
        self.evicted = 0
        """Entries dropped so far to keep within the bounds."""

    # mapping-like read access (the tests and diagnostics iterate over it)
    def __len__(self):
        return len(self._d)

    def __iter__(self):
        return iter(self._d)

    def __contains__(self, key):
        return key in self._d

    def items(self):
        return self._d.items()

    def values(self):
        return self._d.values()

    def keys(self):
        return self._d.keys()

    @property
    def nbytes(self) -> int:
        """Bytes of visit maps held now (never more than :attr:`max_bytes`)."""
        return sum(entry_bytes(e) for e in self._d.values())

    def get(self, key):
        """The entry of ``key`` (marked recently used), or None."""
        e = self._d.get(key)
        if e is not None:
            self._d.move_to_end(key)
        return e

    def nearest(self, match, drift, tolerance: float):
        """The key and entry whose ``key[0]`` equals ``match`` and whose drift ``key[1]`` is
        nearest to ``drift`` (Euclidean; ties: the most recently used), if within
        ``tolerance``; else ``(None, None)``."""
        best, best_d = None, math.inf
        for key in reversed(self._d):
            if key[0] != match:
                continue
            d = math.hypot(key[1][0] - drift[0], key[1][1] - drift[1])
            if d < best_d - 1e-12:
                best, best_d = key, d
        if best is None or best_d > tolerance + 1e-12:
            return None, None
        return best, self.get(best)

    def has_prefix(self, match) -> bool:
        """Whether any entry's ``key[0]`` equals ``match`` (a library of another drift exists)."""
        return any(k[0] == match for k in self._d)

    def put(self, key, entry) -> None:
        """Store (or replace) ``entry`` under ``key`` as the most recently used, then drop the
        least recently used others and, if needed, cut ``entry`` itself until the bounds hold."""
        self._d[key] = entry
        self._d.move_to_end(key)
        while len(self._d) > self.max_entries or (len(self._d) > 1 and self.nbytes > self.max_bytes):
            self._d.popitem(last=False)
            self.evicted += 1
        if entry_bytes(entry) > self.max_bytes:
            self._cut(entry)

    def _cut(self, entry):
        over = entry_bytes(entry) - self.max_bytes
        wp, wm = entry.get("warm", ([], None))
        if wm is not None and len(wp) and over > 0:
            per = max(1, wm.nbytes // max(1, len(wp)))
            drop = min(len(wp), -(-over // per))
            entry["warm"] = (list(wp)[drop:], _frozen(wm[drop:]))
            over = entry_bytes(entry) - self.max_bytes
        if over > 0 and "library" in entry:
            lp, lm = entry["library"]
            per = max(1, lm.nbytes // max(1, len(lp)))
            keep = max(0, len(lp) - int(-(-over // per)))
            entry["library"] = (list(lp)[:keep], _frozen(lm[:keep]))


def _frozen(a):
    a = np.array(a)
    a.setflags(write=False)
    return a
