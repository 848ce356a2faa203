"""The DAWN evaluation's SQLite cache (WEM/PEE, enhanced-image hashes, detections) and its stage clock."""
from __future__ import annotations

import collections
import hashlib
import json
import pathlib
import sqlite3

import numpy as np

from cadenet_common.detections import Detections

# --------------------------------------------------------------------------- cache


def source_fingerprint(*modules) -> str:
    """Return a short hash of the source files of ``modules`` (packages: every .py under them)."""
    digest = hashlib.blake2b(digest_size=8)
    for module in modules:
        path = pathlib.Path(module.__file__)
        files = sorted(path.parent.rglob("*.py")) if path.name == "__init__.py" else [path]
        for file in files:
            digest.update(file.name.encode())
            digest.update(file.read_bytes())
    return digest.hexdigest()


def content_hash(image: np.ndarray) -> str:
    digest = hashlib.blake2b(digest_size=16)
    digest.update(repr(image.shape).encode())
    digest.update(np.ascontiguousarray(image).data)
    return digest.hexdigest()


class EvaluationCache:
    """
    WEM features + PEE grid per image, route -> enhanced content, content -> detections (SQLite).

    ``path`` None keeps everything in memory (``--no-cache``). Writes are committed every
    ``commit_every`` images and at :meth:`close`; a cache of a killed run keeps what was committed.
    """

    def __init__(self, path: pathlib.Path | None):
        self.path = path
        if path is not None:
            path.parent.mkdir(parents=True, exist_ok=True)
        # another evaluation may be writing the same cache: wait for its transaction rather than fail
        self.db = sqlite3.connect(str(path) if path is not None else ":memory:", timeout=300.0)
        self.db.execute("PRAGMA journal_mode=WAL")
        self.db.execute("PRAGMA synchronous=NORMAL")
        self.db.executescript("""
            CREATE TABLE IF NOT EXISTS analysis (key TEXT PRIMARY KEY, features TEXT, grid BLOB, rows INT, cols INT,
                                                 seconds TEXT);
            CREATE TABLE IF NOT EXISTS routes (key TEXT PRIMARY KEY, content TEXT, seconds REAL, info TEXT);
            CREATE TABLE IF NOT EXISTS detections (key TEXT PRIMARY KEY, boxes BLOB, scores BLOB, class_ids BLOB,
                                                   seconds REAL);
        """)
        self.hits = collections.Counter()
        self.misses = collections.Counter()

    def get_analysis(self, key: str):
        row = self.db.execute("SELECT features, grid, rows, cols, seconds FROM analysis WHERE key=?", (key,)).fetchone()
        self._count("analysis", row)
        if row is None:
            return None
        grid = np.frombuffer(row[1], np.float32).reshape(row[2], row[3])
        return json.loads(row[0]), grid, json.loads(row[4])

    def put_analysis(self, key: str, features: dict, grid: np.ndarray, seconds: dict) -> None:
        grid = np.ascontiguousarray(grid, np.float32)
        self.db.execute("INSERT OR REPLACE INTO analysis VALUES (?, ?, ?, ?, ?, ?)",
                        (key, json.dumps(features), grid.tobytes(), grid.shape[0], grid.shape[1], json.dumps(seconds)))

    def get_route(self, key: str):
        row = self.db.execute("SELECT content, seconds, info FROM routes WHERE key=?", (key,)).fetchone()
        self._count("route", row)
        return None if row is None else (row[0], row[1], json.loads(row[2]))

    def put_route(self, key: str, content: str, seconds: float, info: dict) -> None:
        self.db.execute("INSERT OR REPLACE INTO routes VALUES (?, ?, ?, ?)", (key, content, seconds, json.dumps(info)))

    def get_detections(self, key: str):
        row = self.db.execute("SELECT boxes, scores, class_ids, seconds FROM detections WHERE key=?", (key,)).fetchone()
        self._count("detections", row)
        if row is None:
            return None
        detections = Detections(np.frombuffer(row[0], np.float32).reshape(-1, 4), np.frombuffer(row[1], np.float32),
                                np.frombuffer(row[2], np.int32))
        return detections, row[3]

    def put_detections(self, key: str, detections: Detections, seconds: float) -> None:
        self.db.execute("INSERT OR REPLACE INTO detections VALUES (?, ?, ?, ?, ?)",
                        (key, detections.boxes.astype(np.float32).tobytes(),
                         detections.scores.astype(np.float32).tobytes(),
                         detections.class_ids.astype(np.int32).tobytes(), seconds))

    def commit(self) -> None:
        self.db.commit()

    def close(self) -> None:
        self.db.commit()
        self.db.close()

    def _count(self, kind: str, row) -> None:
        (self.misses if row is None else self.hits)[kind] += 1


# --------------------------------------------------------------------------- timing

class StageClock:
    """
    Seconds per named stage.

    This run's (``spent``) and, for cached work, what it cost when it was computed (``cold``), so a warm rerun can still
    report the per-stage cost of a cold one.
    """

    def __init__(self):
        self.spent = collections.defaultdict(list)
        self.cold = collections.defaultdict(list)

    def record(self, stage: str, seconds: float, cached: bool = False) -> None:
        if not cached:
            self.spent[stage].append(seconds)
        self.cold[stage].append(seconds)

    def summary(self) -> dict:
        out = {}
        for stage in sorted(set(self.cold) | set(self.spent)):
            cold, spent = self.cold.get(stage, []), self.spent.get(stage, [])
            out[stage] = {"calls": len(cold), "computed_this_run": len(spent),
                          "median_ms": 1e3 * float(np.median(cold)) if cold else float("nan"),
                          "total_s_this_run": float(np.sum(spent)) if spent else 0.0,
                          "total_s_cold": float(np.sum(cold)) if cold else 0.0}
        return out
