"""The experiment journal: every decision of the hive, on disk before it acts (pure, no ROS).

The experiment engine (:class:`hive_supervisor.experiment.Experiment`) appends one JSON
object per line to ``<out>/journal.jsonl`` *before* it acts on a decision, and fsyncs
it, so a hive killed at any moment (``kill -9``, a power cut) leaves on disk everything
it decided. Started again with the same output folder, the engine reads the journal and
resumes (see the engine's docstring): a sortie already planned is never planned again,
the open sortie is broadcast again, uploads already journaled are kept.

Format (version :data:`VERSION`): JSON lines, each an object with ``"v"`` (the format
version it was written with) and ``"type"``:

* ``header`` (the first line): ``format`` (``"hive-journal"``), ``experiment_id``,
  ``fingerprint`` (what must match to resume: scenario, strategy settings, shard count,
  robots, seed, sorties), ``created`` (ISO time, informational);
* ``planned``: ``sortie`` j, ``params`` (the sortie's parameter mapping), ``drift``
  (the wind estimate the plan used, or null), ``predicted`` (the macro prediction of
  the sortie's visits, or null), ``extra`` (the planner's diagnostics), ``plan_s``,
  ``open_plan`` (open loop, sortie 1 only: every sortie's parameters),
  ``estimator_evaluations`` (the wind estimator's count after the plan, or null);
* ``broadcast``: ``sortie`` j (written before the broadcast goes out);
* ``upload``: one accepted shard upload, every field of
  :class:`bee_agent.upload.Upload` (``visits_per_cell`` as a list; ``flown_by`` only when
  another shard than ``shard`` flew the share, so a reader without it reads the rest);
* ``assignment`` (the ``reassign`` shard-loss policy): ``sortie`` j, ``share`` (the lost
  shard's index), ``assigned_to`` (the live shard that flies it), written before the
  assignment is acted on; a resumed engine restores and re-sends it, never choosing again;
* ``recorded``: ``sortie`` j complete, ``wait_s`` (informational).

Floats are written with Python's shortest round-trip repr, so a value read back is
bit-identical to the value written. A reader of a newer version reads every older
line; it ignores line types it does not know and keys it does not use, so a later
version may add both. A journal written by a *newer* major version than this code is
refused (:class:`JournalError`) rather than misread.

A crash while a line is being written leaves a torn last line (no newline, or not
JSON): the reader drops it (that decision was never acted on: the engine acts only
after the line is on disk) and :meth:`Journal.open` truncates it before appending. A
malformed line anywhere else is an error naming the file and the line.

:func:`move_aside` starts a folder over (``fresh``): every file and folder in it,
except earlier ``previous-*`` folders, is moved into ``<out>/previous-<timestamp>/``;
nothing is deleted.
"""

from __future__ import annotations

import datetime
import json
import math
import os
import threading

VERSION = 1
FORMAT = "hive-journal"
JOURNAL_NAME = "journal.jsonl"
PREVIOUS_PREFIX = "previous-"

#: The longest journal line read back (a sortie's upload of a million-cell field is ~25 MB).
MAX_LINE_BYTES = 64 * 1024 * 1024


#: How to start over, as the error messages say it.
FRESH_HINT = "fresh (pollinate optimize --fresh, hive_supervisor_node -p fresh:=true; old files are moved aside)"


class JournalError(ValueError):
    """A journal that cannot be read or does not belong to this experiment (names the file)."""


def _fsync_dir(folder: str) -> None:
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:  # pragma: no cover - a platform without directory fds
        return
    try:
        os.fsync(fd)
    except OSError:  # pragma: no cover
        pass
    finally:
        os.close(fd)


def _json_default(obj):
    import numpy as np

    if isinstance(obj, np.ndarray):
        return obj.tolist()
    if isinstance(obj, np.integer):
        return int(obj)
    if isinstance(obj, np.floating):
        return float(obj)
    if isinstance(obj, np.bool_):
        return bool(obj)
    if isinstance(obj, (set, frozenset)):
        return sorted(obj)
    if hasattr(obj, "to_mapping"):
        return obj.to_mapping()
    raise TypeError(f"cannot journal a {type(obj).__name__}")


def _constant(name):
    # NaN/inf are valid Python floats that a planner diagnostic may hold; keep them readable
    return {"NaN": math.nan, "Infinity": math.inf, "-Infinity": -math.inf}[name]


def encode(record: dict) -> bytes:
    """One journal line (``\\n``-terminated UTF-8 JSON) for ``record``."""
    return (json.dumps(record, default=_json_default, separators=(",", ":"), allow_nan=True) + "\n").encode("utf-8")


def read_journal(path: str) -> tuple[list, int]:
    """``(records, good_bytes)``: the records of the journal at ``path`` and the length of
    its intact prefix (a torn last line is dropped and not counted). Raises
    :class:`JournalError` naming the file for a malformed line before the last, or a
    journal of a newer format version."""
    records = []
    good = 0
    with open(path, "rb") as fh:
        data = fh.read()
    lines = data.split(b"\n")
    # the piece after the last newline is empty for an intact file, else a torn line
    complete, tail = lines[:-1], lines[-1]
    for n, raw in enumerate(complete, start=1):
        last = n == len(complete) and not tail
        try:
            rec = json.loads(raw.decode("utf-8"), parse_constant=_constant)
            if not isinstance(rec, dict) or "type" not in rec:
                raise ValueError("not a journal record (an object with a 'type')")
        except (UnicodeDecodeError, ValueError) as exc:
            if last:              # a torn final line that happened to end in a newline byte
                break
            raise JournalError(f"{path}: line {n}: malformed journal line ({exc}); start over with "
                               f"{FRESH_HINT}") from None
        v = rec.get("v", 1)
        if not isinstance(v, int) or v > VERSION:
            raise JournalError(f"{path}: line {n}: journal format version {v!r} is newer than this hive's "
                               f"({VERSION}); use a newer hive_supervisor or start over with {FRESH_HINT}")
        records.append(rec)
        good += len(raw) + 1
    return records, good


def _flat(d: dict, prefix: str = "") -> dict:
    """``{"a": {"b": 1}}`` -> ``{"a.b": 1}`` (to name the one setting that differs)."""
    out = {}
    for k, v in d.items():
        if isinstance(v, dict) and v:
            out.update(_flat(v, f"{prefix}{k}."))
        else:
            out[f"{prefix}{k}"] = v
    return out


def move_aside(out_dir: str, *, now=None) -> str | None:
    """Move every entry of ``out_dir`` (except earlier ``previous-*`` folders) into a new
    ``out_dir/previous-<UTC timestamp>/``; returns that folder, or None when there was
    nothing to move. Never deletes anything."""
    if not os.path.isdir(out_dir):
        return None
    entries = [e for e in sorted(os.listdir(out_dir)) if not e.startswith(PREVIOUS_PREFIX)]
    if not entries:
        return None
    stamp = (now or datetime.datetime.now(datetime.timezone.utc)).strftime("%Y%m%dT%H%M%S.%fZ")
    dest = os.path.join(out_dir, PREVIOUS_PREFIX + stamp)
    k = 1
    while os.path.exists(dest):
        dest = os.path.join(out_dir, f"{PREVIOUS_PREFIX}{stamp}-{k}")
        k += 1
    os.makedirs(dest)
    for e in entries:
        os.replace(os.path.join(out_dir, e), os.path.join(dest, e))
    _fsync_dir(dest)
    _fsync_dir(out_dir)
    return dest


def open_journal(out_dir: str, *, fresh: bool = False, experiment_id: str = "") -> "Journal | None":
    """The journal of an output folder as the hive node opens it: None without ``out_dir``
    (``fresh`` is then an error); ``experiment_id`` given must match the journal's."""
    if not out_dir:
        if fresh:
            raise JournalError("fresh: needs an out_dir (there is nothing to start over)")
        return None
    journal = Journal.open(out_dir, fresh=fresh)
    if experiment_id and journal.experiment_id not in (None, experiment_id):
        journal.close()
        raise JournalError(f"experiment_id: {out_dir} holds the journal of experiment {journal.experiment_id!r}, "
                           f"not {experiment_id!r}; resume with that id, another folder, or start over with "
                           f"{FRESH_HINT}")
    return journal


class Journal:
    """An append-only journal file (see the module docstring).

    Use :meth:`open`: it reads what is there (``records``), truncates a torn last line and
    opens the file for appending. :meth:`append` writes one record and fsyncs it."""

    def __init__(self, path: str, records: list, fh):
        self.path = path
        self.records = records
        self._fh = fh
        self._lock = threading.Lock()      # the engine's driver thread and the upload callbacks both append

    @classmethod
    def open(cls, out_dir: str, *, fresh: bool = False) -> "Journal":
        """The journal of ``out_dir`` (created if missing). ``fresh``: first move the
        folder's files aside (:func:`move_aside`) and start an empty journal."""
        if os.path.exists(out_dir) and not os.path.isdir(out_dir):
            raise JournalError(f"out_dir: {out_dir} exists and is not a folder")
        if fresh:
            move_aside(out_dir)
        os.makedirs(out_dir, exist_ok=True)
        path = os.path.join(out_dir, JOURNAL_NAME)
        records, good = ([], 0)
        if os.path.exists(path):
            records, good = read_journal(path)
        fh = open(path, "ab")
        if fh.tell() != good:                 # a torn last line: it was never acted on
            fh.truncate(good)
            fh.seek(good)
            os.fsync(fh.fileno())
        if good == 0:
            _fsync_dir(out_dir)
        journal = cls(path, records, fh)
        if records and records[0].get("type") != "header":
            journal.close()
            raise JournalError(f"{path}: line 1: expected the journal header, got a {records[0].get('type')!r} line")
        return journal

    @property
    def header(self) -> dict | None:
        return self.records[0] if self.records else None

    @property
    def experiment_id(self) -> str | None:
        """The journaled experiment id (None for a new journal)."""
        h = self.header
        return None if h is None else str(h.get("experiment_id"))

    def of_type(self, kind: str) -> list:
        return [r for r in self.records if r.get("type") == kind]

    def append(self, record: dict) -> None:
        """Write ``record`` (``type`` and its fields) as one line, flushed and fsync'd."""
        rec = {"v": VERSION, **record}
        line = encode(rec)
        with self._lock:
            self._fh.write(line)
            self._fh.flush()
            os.fsync(self._fh.fileno())
            self.records.append(rec)

    def write_header(self, experiment_id: str, fingerprint: dict) -> None:
        if self.records:
            raise JournalError(f"{self.path}: the journal already has a header")
        self.append({"type": "header", "format": FORMAT, "experiment_id": str(experiment_id),
                     "fingerprint": fingerprint,
                     "created": datetime.datetime.now(datetime.timezone.utc).isoformat()})

    def check_fingerprint(self, fingerprint: dict) -> None:
        """:class:`JournalError` naming the first setting that differs from the journal's."""
        h = self.header
        if h is None:
            return
        if h.get("format") != FORMAT:
            raise JournalError(f"{self.path}: not a hive journal (format {h.get('format')!r})")
        old = _flat(h.get("fingerprint") or {})
        new = _flat(json.loads(json.dumps(fingerprint, default=_json_default)))
        for key in sorted(set(old) | set(new)):
            a, b = old.get(key), new.get(key)
            if a != b:
                raise JournalError(f"{os.path.dirname(self.path)} holds the journal of a different experiment "
                                   f"({key}: journaled {a!r}, now {b!r}); give another output folder, or start "
                                   f"over with {FRESH_HINT}")

    def close(self) -> None:
        if self._fh is not None and not self._fh.closed:
            self._fh.close()
