"""Reading an .rrd back for tests: rerun-sdk 0.41 has no rerun.dataframe; rerun.chunk does it."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import pyarrow as pa
from rerun.chunk import RrdReader

TIMELINE = "sim_time"


@dataclass
class Recorded:
    """One store of an .rrd: per entity, sample times [ns], temporal rows and static values."""

    times: dict[str, np.ndarray] = field(default_factory=dict)
    rows: dict[str, dict[str, list[Any]]] = field(default_factory=dict)
    static: dict[str, dict[str, Any]] = field(default_factory=lambda: defaultdict(dict))

    def values(self, entity: str, component: str) -> np.ndarray:
        """The temporal rows of a component as an array, in time order."""
        return np.asarray(self.rows[entity][component], dtype=np.float64)


def read_rrd(path: Path, blueprint: bool = False) -> Recorded:
    """The recording (or the blueprint) store of the file, chunks merged per entity."""
    reader = RrdReader(path)
    store = reader.blueprints()[0] if blueprint else None
    recorded = Recorded()
    times: dict[str, list[np.ndarray]] = defaultdict(list)
    rows: dict[str, dict[str, list[Any]]] = defaultdict(lambda: defaultdict(list))
    for chunk in reader.stream(store=store):
        batch = chunk.to_record_batch()
        names = [f.name for f in batch.schema if (f.metadata or {}).get(b"rerun:kind") == b"data"]
        if chunk.is_static or TIMELINE not in batch.schema.names:
            for name in names:
                recorded.static[chunk.entity_path][name] = batch.column(name)[-1].as_py()
            continue
        times[chunk.entity_path].append(batch.column(TIMELINE).cast(pa.int64()).to_numpy())
        for name in names:
            rows[chunk.entity_path][name] += batch.column(name).to_pylist()
    for entity, parts in times.items():
        order = np.argsort(np.concatenate(parts), kind="stable")
        recorded.times[entity] = np.concatenate(parts)[order]
        recorded.rows[entity] = {c: [v[i] for i in order] for c, v in rows[entity].items()}
    return recorded
