"""The nearest safe action by L1 distance (faiss), and the index settings a database may record."""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from superball.control.safety.database import manifest_file
from superball.control.safety.modes import parse_safety
from superball.errors import UserError
from superball.extras import require


@dataclass
class SafeActionIndex:
    """Nearest safe action by L1 distance (faiss, ``METRIC_L1``).

    Up to ``exact_below`` entries: an exact flat scan. Above: ``kind="hnsw"`` (default) a
    hierarchical navigable small-world graph searched directly in L1 (``M`` links per node,
    ``ef`` candidates per search), or ``kind="ivf"`` an inverted-file index (IVF-Flat) with
    ``nlist`` L1 k-means cells (default 4 sqrt(N)), of which ``nprobe`` are scanned exactly.
    :meth:`recall` measures either against the exact scan. On 40 000 v1 entries, median single
    query, one thread (``superball safety bench --policy-queries``; near the safe set / uniform /
    the Table 6.1 policies' unsafe commands): HNSW M 16, ef 80 (default) 60 / 56 / 41 us at recall
    0.994 / 0.992 / 0.9985; M 32, ef 24, ``ef_construction`` 400: 30-35 / 28-29 / 19-20 us at
    0.983 / 0.938 / 0.994. Recall decides how close a replacement is, never whether it is safe.

    Args:
        data: safe motor positions (N, n_motors) [m].
    """

    data: np.ndarray
    nlist: int | None = None
    nprobe: int = 64
    exact_below: int = 2000
    seed: int = 0
    kind: str = "hnsw"
    M: int = 16
    ef: int = 80
    ef_construction: int = 200

    def __post_init__(self):
        faiss = require("faiss", "safety")

        self.data = np.ascontiguousarray(self.data, dtype=np.float32)
        for name in ("M", "ef", "ef_construction", "nprobe"):
            if int(getattr(self, name)) < 1:
                raise UserError(f"SafeActionIndex {name} = {getattr(self, name)}: must be >= 1")
        if self.data.ndim != 2 or len(self.data) == 0:
            raise UserError(f"SafeActionIndex: need a non-empty (N, n_motors) database, got shape {self.data.shape}")
        d = self.data.shape[1]
        self._d1, self._i1 = np.empty((1, 1), np.float32), np.empty((1, 1), np.int64)
        self._flat = faiss.IndexFlat(d, faiss.METRIC_L1)
        self._flat.add(self.data)
        if len(self.data) <= self.exact_below:
            self._index = self._flat
            return
        if self.kind == "hnsw":
            h = faiss.IndexHNSWFlat(d, self.M, faiss.METRIC_L1)
            h.hnsw.efConstruction = self.ef_construction
            h.add(self.data)
            h.hnsw.efSearch = self.ef
            self._index = h
            return
        if self.kind != "ivf":
            raise UserError(f"SafeActionIndex kind = {self.kind!r}: allowed 'hnsw', 'ivf'")
        nlist = self.nlist or max(16, int(4 * np.sqrt(len(self.data))))
        self._quantizer = faiss.IndexFlat(d, faiss.METRIC_L1)
        ivf = faiss.IndexIVFFlat(self._quantizer, d, nlist, faiss.METRIC_L1)
        ivf.cp.seed = self.seed
        ivf.train(self.data)
        ivf.add(self.data)
        ivf.nprobe = min(self.nprobe, nlist)
        self._index = ivf

    def query(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """(nearest safe actions (B, n_motors), their L1 distances (B,)) for queries (B, n_motors) [m]."""
        q = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float32)
        if len(q) == 1:  # the controller's case: preallocated outputs save the wrapper's allocations
            self._index.search(q, 1, D=self._d1, I=self._i1)
            return self.data[self._i1[:, 0]], self._d1[:, 0].copy()
        d, i = self._index.search(q, 1)
        return self.data[i[:, 0]], d[:, 0]

    def exact(self, x: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        """Exact L1 nearest neighbours (flat scan), for recall checks."""
        q = np.ascontiguousarray(np.atleast_2d(x), dtype=np.float32)
        d, i = self._flat.search(q, 1)
        return self.data[i[:, 0]], d[:, 0]

    def recall(self, queries: np.ndarray) -> float:
        """Share of queries whose answer is as close (L1) as the exact nearest neighbour."""
        _, da = self.query(queries)
        _, de = self.exact(queries)
        return float(np.mean(da <= de * (1 + 1e-6) + 1e-7))


#: index settings a database may record (``database.json`` field ``index``, ``superball safety bench --save``)
INDEX_SETTINGS = ("kind", "M", "ef", "ef_construction", "nprobe", "nlist", "exact_below")


def index_settings(folder: str | Path) -> dict:
    """The index settings recorded in a database folder (``database.json`` field ``index``; {} when
    none), checked: ``kind`` 'hnsw' or 'ivf', the others whole numbers >= 0."""
    folder, _ = parse_safety(folder)
    try:
        manifest = json.loads(manifest_file(folder).read_text())
    except (OSError, json.JSONDecodeError) as e:
        raise UserError(f"safety database {folder}: unreadable database.json ({type(e).__name__}: {e})") from None
    s = manifest.get("index", {})
    where = f"safety database {folder}/database.json: field 'index'"
    if not isinstance(s, dict) or set(s) - set(INDEX_SETTINGS):
        raise UserError(f"{where} = {s!r}: allowed keys {', '.join(INDEX_SETTINGS)}")
    for k, v in s.items():
        ok = v in ("hnsw", "ivf") if k == "kind" else isinstance(v, int) and not isinstance(v, bool) and v >= 0
        if not ok:
            raise UserError(f"{where}: {k} = {v!r}: " + ("allowed 'hnsw', 'ivf'" if k == "kind" else "must be a whole "
                             "number >= 0"))  # fmt: skip
    return dict(s)


def index_tag(folder: str | Path) -> str:
    """A trial-key suffix naming the database's recorded index ("" when it records none): results that
    ran with another index are not reused."""
    s = index_settings(folder)
    return f"|index{json.dumps(s, sort_keys=True, separators=(',', ':'))}" if s else ""
