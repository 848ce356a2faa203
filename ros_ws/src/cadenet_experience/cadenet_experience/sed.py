"""
The Scene Embedding Database (paper, module 6): every experienced scene, durably, in SQLite.

One file, one table ``scenes``; one row per scene:

    id                 INTEGER PRIMARY KEY AUTOINCREMENT  (never reused, so id order = age order)
    stamp              REAL   the frame's stamp (s, ROS time), NULL if none
    condition          TEXT   e.g. "fog"
    condition_source   INTEGER  WeatherState.SOURCE_* that labelled it (3 = ground truth)
    severity           REAL   in [0, 1], NULL if unknown
    embedding          BLOB   float32 little-endian, ``dimension`` values, unit L2 norm
    dimension          INTEGER
    backbone           TEXT   the descriptor id (cadenet_experience.descriptor): "efficientnet_lite0/weather-v1",
                              "physics-v1", or a plain network name ("efficientnet_lite0", "resnet50") for
                              the penultimate embedding alone; rows of other ids are kept but never loaded
    filter_name        TEXT   the CAPE filter applied ("" if none)
    filter_parameters  TEXT   JSON object name -> value
    confidence_delta   REAL   proxy quality: mean confidence, enhanced minus original (quality stream)
    delta_f1           REAL   F1(C2) - F1(C1) against ground truth where known (seeding), else NULL
    origin             TEXT   where the row came from: "feedback", "dawn:Fog/foggy-001.jpg", ...
    created_at         REAL   wall clock (s since the epoch) of the insert

Quality signal. The recommendation scores each neighbour by ``quality`` = delta_f1 where known,
else confidence_delta (the paper stores "the proxy quality signal (confidence delta)" online).

Durability. WAL journal, every append its own transaction. ``synchronous`` is a parameter:
NORMAL in WAL mode loses no committed row when the process dies (kill -9: the WAL is in the OS
page cache), but may lose the last transactions on power loss; FULL (the default here) syncs
the WAL at every commit, so a commit survives power loss too (a car's ignition is a power
loss). The SED appends a few rows a second at most, so FULL's fsync per commit is affordable
(~1-5 ms); seeding batches many rows per transaction.

Descriptors. The "backbone" of an SED is the active descriptor id: only rows of that id (and
dimension) are loaded, compared and counted; rows of any other descriptor or version stay in
the file untouched (``other_backbone_rows`` counts them), so switching descriptor never mixes
vectors of different recipes, and switching back finds the old rows again.

Cap and eviction. At most ``max_entries`` rows of the active backbone. Inserting beyond that
first deletes the OLDEST row of the condition that has the MOST rows (ties: the condition whose
oldest row is oldest), in the same transaction as the insert. Rationale: the k-NN weather vote
and rec* need every condition represented, so a long foggy drive must not flush the rare
snow experience; within a condition the oldest scenes go first (camera, season and filter
parameters drift; recent experience is the better guide). Rows of other backbones are kept and
not counted (switching back finds them again).

Loaded at start into :class:`cadenet_experience.knn.EmbeddingIndex` (numpy) plus per-entry
metadata arrays; every query runs in memory. Thread-safe: one lock guards the connection and
the arrays (the node appends from the feedback callback while the worker queries).
"""
from __future__ import annotations

from collections import Counter, deque
from dataclasses import dataclass, field
import json
import math
import os
import pathlib
import sqlite3
import threading
import time
from typing import Iterable, Sequence

import numpy as np

from cadenet_experience.knn import EmbeddingIndex

SCHEMA_VERSION = 1
DEFAULT_MAX_ENTRIES = 100_000
SYNCHRONOUS_MODES = ("NORMAL", "FULL")

_SCHEMA = """
CREATE TABLE IF NOT EXISTS scenes (
    id INTEGER PRIMARY KEY AUTOINCREMENT,
    stamp REAL,
    condition TEXT NOT NULL,
    condition_source INTEGER NOT NULL,
    severity REAL,
    embedding BLOB NOT NULL,
    dimension INTEGER NOT NULL,
    backbone TEXT NOT NULL,
    filter_name TEXT NOT NULL DEFAULT '',
    filter_parameters TEXT NOT NULL DEFAULT '{}',
    confidence_delta REAL,
    delta_f1 REAL,
    origin TEXT NOT NULL DEFAULT '',
    created_at REAL NOT NULL
);
CREATE INDEX IF NOT EXISTS scenes_backbone_id ON scenes (backbone, dimension, id);
CREATE INDEX IF NOT EXISTS scenes_origin ON scenes (origin);
"""
_INSERT = ("INSERT INTO scenes (stamp, condition, condition_source, severity, embedding, dimension, backbone, "
           "filter_name, filter_parameters, confidence_delta, delta_f1, origin, created_at) "
           "VALUES (?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?, ?)")
_COLUMNS = ("id", "stamp", "condition", "condition_source", "severity", "embedding", "dimension", "backbone",
            "filter_name", "filter_parameters", "confidence_delta", "delta_f1", "origin", "created_at")


class SedError(RuntimeError):
    """The SED file cannot be opened or used; the message says which file and why."""


def default_sed_path() -> pathlib.Path:
    """``$CADENET_SED`` if set, else ``~/.cadenet/sed.sqlite3``."""
    return pathlib.Path(os.path.expanduser(os.environ.get("CADENET_SED", "~/.cadenet/sed.sqlite3")))


def _finite_or_none(value) -> float | None:
    if value is None:
        return None
    value = float(value)
    return value if math.isfinite(value) else None


def _nan_if_none(value) -> float:
    return math.nan if value is None else float(value)


def eviction_victims(buckets: dict[str, Sequence[int]], incoming: Sequence[str], max_entries: int) -> list[int]:
    """
    Return the ids to delete so that the stored entries plus ``incoming`` fit in ``max_entries``.

    ``buckets``: condition -> stored ids, oldest first; ``incoming``: the conditions of the
    entries about to be inserted, in order. The rule (module doc): each time the database is
    full, delete the oldest stored entry of the condition with the most entries (counting the
    incoming ones already placed); ties go to the condition whose oldest entry is oldest.
    """
    queues = {c: deque(ids) for c, ids in buckets.items() if len(ids)}
    placed: Counter = Counter()
    size = sum(len(q) for q in queues.values())
    victims = []

    def evict_one() -> None:
        nonlocal size
        condition = max((c for c in queues if queues[c]),
                        key=lambda c: (len(queues[c]) + placed[c], -queues[c][0]))
        victims.append(queues[condition].popleft())
        size -= 1

    while size > max_entries:
        evict_one()
    for condition in incoming:
        while size >= max_entries:
            evict_one()
        placed[condition] += 1
        size += 1
    return victims


@dataclass
class SceneEntry:
    """One SED row (``id``/``created_at`` are set when stored)."""

    embedding: np.ndarray
    condition: str
    condition_source: int
    filter_name: str = ""
    filter_parameters: dict = field(default_factory=dict)
    confidence_delta: float = math.nan
    delta_f1: float = math.nan
    severity: float = math.nan
    stamp: float = math.nan
    origin: str = ""
    backbone: str = ""
    id: int = -1  # noqa: A003 (the row id, as SQLite names it)
    created_at: float = math.nan

    @property
    def quality(self) -> float:
        """Return the recommendation's quality signal: delta-F1 where known, else the confidence delta."""
        return self.delta_f1 if math.isfinite(self.delta_f1) else self.confidence_delta


class SceneEmbeddingDatabase:
    """The SED: SQLite on disk, numpy in memory (see the module doc)."""

    def __init__(self, path: str | os.PathLike, backbone: str, dimension: int,
                 max_entries: int = DEFAULT_MAX_ENTRIES, synchronous: str = "FULL",
                 exact_limit: int = 10_000, reduced_dimension: int = 128, candidates: int = 256):
        if max_entries < 1:
            raise ValueError(f"max_entries must be >= 1, got {max_entries}")
        synchronous = synchronous.upper()
        if synchronous not in SYNCHRONOUS_MODES:
            raise ValueError(f"synchronous must be one of {SYNCHRONOUS_MODES}, got {synchronous!r}")
        self.path = str(path)
        self.backbone = backbone
        self.dimension = int(dimension)
        self.max_entries = int(max_entries)
        self.synchronous = synchronous
        self.lock = threading.RLock()
        self.index = EmbeddingIndex(self.dimension, exact_limit=exact_limit, reduced_dimension=reduced_dimension,
                                    candidates=candidates, max_capacity=self.max_entries)
        self._allocate(0)
        self._slot_of: dict[int, int] = {}
        self._by_condition: dict[str, deque] = {}
        self.evicted = 0
        self.other_backbone_rows = 0
        self._connection = self._connect()
        self._load()

    # -- storage ---------------------------------------------------------------------------
    def _connect(self) -> sqlite3.Connection:
        if self.path != ":memory:":
            pathlib.Path(self.path).parent.mkdir(parents=True, exist_ok=True)
        try:
            connection = sqlite3.connect(self.path, check_same_thread=False, isolation_level=None, timeout=10.0)
            mode = connection.execute("PRAGMA journal_mode=WAL").fetchone()[0]
            if self.path != ":memory:" and str(mode).lower() != "wal":
                raise SedError(f"SED {self.path}: SQLite refused WAL mode (got {mode})")
            connection.execute(f"PRAGMA synchronous={self.synchronous}")
            connection.executescript(_SCHEMA)
            version = connection.execute("PRAGMA user_version").fetchone()[0]
            if version == 0:
                connection.execute(f"PRAGMA user_version={SCHEMA_VERSION}")
            elif version > SCHEMA_VERSION:
                raise SedError(f"SED {self.path}: schema version {version} is newer than this code's "
                               f"{SCHEMA_VERSION}")
        except sqlite3.DatabaseError as error:
            raise SedError(f"SED {self.path} cannot be used as an SQLite database: {error}") from error
        return connection

    def _allocate(self, capacity: int) -> None:
        def grown(old, fill, dtype):
            new = np.full(capacity, fill, dtype=dtype)
            if old is not None:
                new[: len(old)] = old
            return new

        get = self.__dict__.get
        self.ids = grown(get("ids"), -1, np.int64)
        self.conditions = grown(get("conditions"), "", object)
        self.condition_sources = grown(get("condition_sources"), -1, np.int16)
        self.quality = grown(get("quality"), np.nan, np.float32)
        self.severities = grown(get("severities"), np.nan, np.float32)
        self.filter_names = grown(get("filter_names"), "", object)
        self.filter_parameters = grown(get("filter_parameters"), None, object)

    def _remember(self, slots: np.ndarray, entries: Sequence[SceneEntry]) -> None:
        if self.index.vectors.shape[0] > len(self.ids):
            self._allocate(self.index.vectors.shape[0])
        for slot, entry in zip(slots, entries):
            self.ids[slot] = entry.id
            self.conditions[slot] = entry.condition
            self.condition_sources[slot] = entry.condition_source
            self.quality[slot] = entry.quality
            self.severities[slot] = entry.severity
            self.filter_names[slot] = entry.filter_name
            self.filter_parameters[slot] = dict(entry.filter_parameters)
            self._slot_of[entry.id] = int(slot)
            self._by_condition.setdefault(entry.condition, deque()).append(entry.id)

    def _forget(self, entry_id: int) -> None:
        slot = self._slot_of.pop(entry_id)
        condition = self.conditions[slot]
        bucket = self._by_condition[condition]
        if bucket and bucket[0] == entry_id:
            bucket.popleft()
        else:
            bucket.remove(entry_id)
        if not bucket:
            del self._by_condition[condition]
        self.index.remove([slot])
        self.ids[slot] = -1
        self.conditions[slot] = ""
        self.condition_sources[slot] = -1
        self.quality[slot] = np.nan
        self.severities[slot] = np.nan
        self.filter_names[slot] = ""
        self.filter_parameters[slot] = None

    @staticmethod
    def _row_to_entry(row) -> SceneEntry:
        values = dict(zip(_COLUMNS, row))
        embedding = np.frombuffer(values["embedding"], dtype="<f4").astype(np.float32)
        return SceneEntry(
            embedding=embedding, condition=values["condition"], condition_source=int(values["condition_source"]),
            filter_name=values["filter_name"], filter_parameters=json.loads(values["filter_parameters"] or "{}"),
            confidence_delta=_nan_if_none(values["confidence_delta"]), delta_f1=_nan_if_none(values["delta_f1"]),
            severity=_nan_if_none(values["severity"]), stamp=_nan_if_none(values["stamp"]),
            origin=values["origin"], backbone=values["backbone"], id=int(values["id"]),
            created_at=float(values["created_at"]))

    def _load(self) -> None:
        with self.lock:
            key = (self.backbone, self.dimension)
            buckets: dict[str, list[int]] = {}
            for entry_id, condition in self._connection.execute(
                    "SELECT id, condition FROM scenes WHERE backbone = ? AND dimension = ? ORDER BY id", key):
                buckets.setdefault(condition, []).append(entry_id)
            victims = eviction_victims(buckets, (), self.max_entries)  # the cap may have been lowered
            if victims:
                self._transaction(lambda c: c.executemany("DELETE FROM scenes WHERE id = ?",
                                                          [(i,) for i in victims]))
                self.evicted += len(victims)
            cursor = self._connection.execute(
                f"SELECT {', '.join(_COLUMNS)} FROM scenes WHERE backbone = ? AND dimension = ? ORDER BY id", key)
            while rows := cursor.fetchmany(4096):
                entries = [self._row_to_entry(row) for row in rows]
                self._remember(self.index.add(np.stack([e.embedding for e in entries]), fit=False), entries)
            if self.index.needs_fit:
                self.index.fit()  # once, after loading
            self.other_backbone_rows = self._connection.execute(
                "SELECT COUNT(*) FROM scenes WHERE NOT (backbone = ? AND dimension = ?)", key).fetchone()[0]

    def _transaction(self, work):
        """Run ``work(connection)`` in one IMMEDIATE transaction; rolled back on any error."""
        connection = self._connection
        if connection is None:
            raise SedError(f"SED {self.path} is closed")
        connection.execute("BEGIN IMMEDIATE")
        try:
            result = work(connection)
            connection.execute("COMMIT")
        except BaseException:
            connection.execute("ROLLBACK")
            raise
        return result

    # -- public ----------------------------------------------------------------------------
    def __len__(self) -> int:
        return len(self.index)

    def append(self, entry: SceneEntry) -> int:
        """Store one scene durably (committed when this returns); returns its id."""
        return self.append_many([entry])[0]

    def append_many(self, entries: Iterable[SceneEntry]) -> list[int]:
        """Store scenes in ONE transaction (seeding); returns their ids."""
        entries = list(entries)
        for entry in entries:
            embedding = np.asarray(entry.embedding, np.float32).reshape(-1)
            if embedding.shape[0] != self.dimension:
                raise ValueError(f"embedding has {embedding.shape[0]} values, the SED holds {self.dimension}-d "
                                 f"{self.backbone} embeddings")
            if not np.isfinite(embedding).all():
                raise ValueError("embedding has non-finite values")
            if not entry.condition:
                raise ValueError("a scene needs a condition")
            entry.embedding = embedding
            entry.backbone = self.backbone
        if not entries:
            return []
        if len(entries) > self.max_entries:
            raise ValueError(f"{len(entries)} entries do not fit in an SED of max_entries={self.max_entries}")
        with self.lock:
            # Victims are chosen before the transaction, applied in memory only after COMMIT,
            # so a failed write changes nothing.
            victims = eviction_victims(self._by_condition, [e.condition for e in entries], self.max_entries)
            now = time.time()
            rows = [(_finite_or_none(e.stamp), e.condition, int(e.condition_source), _finite_or_none(e.severity),
                     e.embedding.astype("<f4").tobytes(), self.dimension, self.backbone, e.filter_name,
                     json.dumps({str(k): float(v) for k, v in e.filter_parameters.items()}),
                     _finite_or_none(e.confidence_delta), _finite_or_none(e.delta_f1), e.origin, now)
                    for e in entries]

            def write(connection) -> list[int]:
                if victims:
                    connection.executemany("DELETE FROM scenes WHERE id = ?", [(i,) for i in victims])
                return [int(connection.execute(_INSERT, row).lastrowid) for row in rows]

            ids = self._transaction(write)
            for victim in victims:
                self._forget(victim)
            self.evicted += len(victims)
            for entry, entry_id in zip(entries, ids):
                entry.id, entry.created_at = entry_id, now
            self._remember(self.index.add(np.stack([e.embedding for e in entries])), entries)
            return ids

    def remove_origins(self, origins: Iterable[str]) -> int:
        """
        Delete every row (of any descriptor) whose origin is one of ``origins``, in one transaction.

        Returns how many rows went. Seeding uses it to keep only one split of a dataset in the file.
        """
        origins = sorted(set(origins))
        if not origins:
            return 0
        with self.lock:
            placeholders = [(origin,) for origin in origins]
            active = [int(row[0]) for origin in origins for row in self._connection.execute(
                "SELECT id FROM scenes WHERE origin = ? AND backbone = ? AND dimension = ?",
                (origin, self.backbone, self.dimension))]

            def delete(connection) -> int:
                before = connection.total_changes
                connection.executemany("DELETE FROM scenes WHERE origin = ?", placeholders)
                return connection.total_changes - before

            removed = self._transaction(delete)
            for entry_id in active:
                if entry_id in self._slot_of:
                    self._forget(entry_id)
            self.other_backbone_rows = self._connection.execute(
                "SELECT COUNT(*) FROM scenes WHERE NOT (backbone = ? AND dimension = ?)",
                (self.backbone, self.dimension)).fetchone()[0]
            return int(removed)

    def slots_of(self, ids: Iterable[int]) -> np.ndarray:
        return np.array([self._slot_of[int(i)] for i in ids if int(i) in self._slot_of], np.int64)

    def entry(self, entry_id: int) -> SceneEntry:
        """One stored row, read back from the file."""
        with self.lock:
            row = self._connection.execute(f"SELECT {', '.join(_COLUMNS)} FROM scenes WHERE id = ?",
                                           (int(entry_id),)).fetchone()
        if row is None:
            raise KeyError(f"no SED entry {entry_id}")
        return self._row_to_entry(row)

    def ids_in_memory(self) -> list[int]:
        with self.lock:
            return sorted(self._slot_of)

    def count_by_condition(self) -> dict[str, int]:
        with self.lock:
            return {c: len(ids) for c, ids in sorted(self._by_condition.items())}

    def known_conditions(self) -> tuple[str, ...]:
        with self.lock:
            return tuple(sorted(self._by_condition))

    def origins(self, active_only: bool = False) -> set[str]:
        """
        Return the distinct origins of the file's rows; ``active_only``.

        Of this descriptor's rows only (what seeding must skip: a row of another descriptor does not hold this one's
        vector).
        """
        query, key = "SELECT DISTINCT origin FROM scenes", ()
        if active_only:
            query, key = query + " WHERE backbone = ? AND dimension = ?", (self.backbone, self.dimension)
        with self.lock:
            return {row[0] for row in self._connection.execute(query, key)}

    def integrity_check(self) -> str:
        with self.lock:
            return self._connection.execute("PRAGMA integrity_check").fetchone()[0]

    def close(self) -> None:
        with self.lock:
            if self._connection is not None:
                self._connection.close()
                self._connection = None
