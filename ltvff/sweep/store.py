"""A sweep's folder: sweep.json (what it is), runs.jsonl (each row appended as it arrives: a
restart reads it to skip finished runs), and runs.csv / runs.parquet rewritten atomically
every few seconds and at the end, for pandas or polars."""

from __future__ import annotations

import contextlib
import csv
import hashlib
import io
import json
import math
import os
import time
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from blocks import BuildError
from blocks.files import atomic_write, write_text_atomic
from ltvff import forking
from ltvff.without_pandas import refuse_pandas

MANIFEST, JOURNAL, CSV, PARQUET = "sweep.json", "runs.jsonl", "runs.csv", "runs.parquet"
FINISHED = ("ok", "failed", "diverged")  # a lost run is run again on restart
REWRITE_EVERY_S = 2.0
REWRITE_SHARE = 0.05  # of the parent's time, at most, spent rewriting tables of long sweeps


def spec_digest(data: Mapping[str, Any], mode: str) -> str:
    """What decides a run's numbers besides its own values: the spec (its [sweep], the plan,
    aside) and the mode."""
    spec = {key: value for key, value in data.items() if key != "sweep"}
    text = json.dumps({"spec": spec, "mode": mode}, sort_keys=True, default=repr)
    return hashlib.sha256(text.encode()).hexdigest()[:24]


def _plain(value: Any) -> Any:
    """A table cell: scalars as they are, anything else as JSON text."""
    if value is None or isinstance(value, bool | int | float | str):
        return value
    return json.dumps(value)


class SweepStore:
    """The files of one sweep in `out`; rows by run key."""

    def __init__(self, out: Path, columns: Sequence[str]) -> None:
        self.out = Path(out)
        self.columns = list(columns)
        self.rows: dict[str, dict[str, Any]] = {}
        self._journal: io.TextIOWrapper | None = None
        self._next_write = time.monotonic() + REWRITE_EVERY_S  # a short sweep: at close()

    def open(
        self, manifest: dict[str, Any], plan: Mapping[str, int], fresh: bool = False
    ) -> dict[str, dict[str, Any]]:
        """Start or resume: the finished rows already in `out` of the runs in `plan` (run key
        -> index), same spec and mode only. Rows of other plans stay in the journal only.
        fresh: start over, the files of a sweep already there removed."""
        self.out.mkdir(parents=True, exist_ok=True)
        previous = self.out / MANIFEST
        if fresh:
            for path in self.files():
                path.unlink()
        if previous.exists():
            try:
                old = json.loads(previous.read_text())
            except (OSError, json.JSONDecodeError):
                old = {}
            if old.get("spec_digest") != manifest["spec_digest"]:
                raise BuildError(
                    f"{self.out} holds a sweep of another spec or mode; give another --out "
                    "or delete that folder",
                    "--out",
                )
        write_text_atomic(previous, json.dumps(manifest, indent=2, default=repr) + "\n")
        self._cut_torn_line()
        for row in self._read_journal():
            if row.get("status") in FINISHED and row["key"] in plan:
                self.rows[row["key"]] = {**row, "run": plan[row["key"]]}
        self._journal = (self.out / JOURNAL).open("a", encoding="utf-8")
        return dict(self.rows)

    def _cut_torn_line(self) -> None:
        """Drop a last line without its newline (a sweep killed mid-write), so that the next
        row does not run on into it."""
        path = self.out / JOURNAL
        if not path.exists():
            return
        with path.open("rb+") as journal:
            text = journal.read()
            if text and not text.endswith(b"\n"):
                journal.truncate(text.rfind(b"\n") + 1)

    def _read_journal(self) -> Iterable[dict[str, Any]]:
        path = self.out / JOURNAL
        if not path.exists():
            return
        for line in path.read_text(encoding="utf-8").splitlines():
            try:
                row = json.loads(line)
            except json.JSONDecodeError:
                continue  # a damaged line: that run is done again
            if isinstance(row, dict) and "key" in row:
                yield row

    def add(self, row: dict[str, Any]) -> None:
        """Record a row: appended to the journal at once, tables rewritten every few seconds
        (from REWRITE_EVERY_S after the store is made; close() writes them last)."""
        assert self._journal is not None, "open() the store first"
        self.rows[row["key"]] = row
        self._journal.write(json.dumps(row) + "\n")
        self._journal.flush()
        if time.monotonic() > self._next_write:
            self.write_tables()

    def sorted_rows(self) -> list[dict[str, Any]]:
        """Every row, in plan order."""
        return sorted(self.rows.values(), key=lambda row: row["run"])

    def write_tables(self) -> list[Path]:
        """runs.csv, and runs.parquet when pyarrow is installed; each replaced atomically. The
        next rewrite comes after REWRITE_EVERY_S, or later when rewriting takes long."""
        started = time.monotonic()
        if self._journal is not None:
            os.fsync(self._journal.fileno())
        rows = self.sorted_rows()
        written = [self._write_csv(rows)]
        with contextlib.suppress(ImportError):
            written.append(self._write_parquet(rows))
        took = time.monotonic() - started
        self._next_write = started + max(REWRITE_EVERY_S, took / REWRITE_SHARE)
        return written

    def _write_csv(self, rows: list[dict[str, Any]]) -> Path:
        text = io.StringIO()
        writer = csv.writer(text)
        writer.writerow(self.columns)
        for row in rows:
            writer.writerow([_csv_cell(row.get(column)) for column in self.columns])
        return write_text_atomic(self.out / CSV, text.getvalue())

    def _write_parquet(self, rows: list[dict[str, Any]]) -> Path:
        """runs.parquet, written by a process forked for it that refuses pandas, which pyarrow
        imports (0.3 s) only to ask whether the data is pandas'; ImportError without pyarrow."""
        path = self.out / PARQUET
        return forking.call_forked(_parquet_file, path, self.columns, rows, set_up=refuse_pandas)

    def files(self) -> list[Path]:
        """The sweep's files that exist, in the order they are described."""
        names = (MANIFEST, JOURNAL, CSV, PARQUET)
        return [self.out / name for name in names if (self.out / name).exists()]

    def close(self) -> None:
        """Write the tables a last time and close the journal."""
        if self._journal is not None:
            self.write_tables()
            self._journal.close()
            self._journal = None


def _parquet_file(path: Path, columns: Sequence[str], rows: list[dict[str, Any]]) -> Path:
    """`path`, a Parquet file of the rows' columns, replaced atomically; a column of mixed
    kinds is kept as text."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {}
    for column in columns:
        cells = [_plain(row.get(column)) for row in rows]
        try:
            arrays[column] = pa.array(cells)
        except (pa.ArrowInvalid, pa.ArrowTypeError):  # mixed kinds: keep them as text
            arrays[column] = pa.array([None if c is None else str(c) for c in cells])
    with atomic_write(path, suffix=".parquet") as tmp:
        pq.write_table(pa.table(arrays), tmp)
    return path


def _csv_cell(value: Any) -> Any:
    if value is None or (isinstance(value, float) and math.isnan(value)):
        return ""
    return _plain(value)
