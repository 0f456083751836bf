"""A sweep's folder: one JSON file per finished case, the spec that made them, one table.

Layout of ``--out``::

    sweep.json          the spec (base resolved in full), its hash, the cases (hash, params, seed)
    sweep.toml, base.toml   the spec and its base config as TOML (``visionsync sweep`` reruns it)
    cases/<hash>.json   one row per finished case, written atomically as it finishes
    results.csv         the table: swept keys, seed, status, message, case, every metric
    results.parquet     the same table (when pyarrow is installed)
    figures/*.png       curves, heatmaps (:mod:`visionsync.sweep.figures`)

The case files are the durable record: a killed sweep leaves every finished case's row, and
``--resume`` skips them. The table is rebuilt from the rows, in the sweep's case order, so the
same sweep gives the same table whatever ran it (wall times stay in the case files).
"""

from __future__ import annotations

import csv
import io
import json
import logging
import os
import shutil
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from visionsync.atomic import OutputTarget, atomic_write, listing, result_folder, write_json, write_text
from visionsync.errors import OutputError, OutputExistsError
from visionsync.inputs import read_text
from visionsync.sweep.spec import Case

__all__ = [
    "SWEEP_FILES",
    "SweepFolder",
    "table_columns",
    "table_rows",
    "csv_text",
    "write_parquet",
    "read_csv",
    "have_parquet",
]

log = logging.getLogger(__name__)

#: What a sweep folder holds (``--force`` replaces a folder that holds nothing else).
SWEEP_FILES = (
    "sweep.json",
    "sweep.toml",
    "base.toml",
    "cases",
    "results.csv",
    "results.parquet",
    "figures",
    "study.md",
    "findings.json",
)
#: The fixed columns after the swept keys.
FIXED_COLUMNS = ("seed", "status", "message", "case")


class SweepFolder:
    """The ``--out`` of a sweep, checked before any work (:meth:`open`)."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        self.cases = self.path / "cases"
        self.target: OutputTarget | None = None  # what open() checked

    # -------------------------------------------------------------- opening
    @classmethod
    def open(
        cls, path: Path | str, spec_hash: str, resume: bool = False, force: bool = False, label: str = "--out"
    ) -> tuple[SweepFolder, bool]:
        """Check ``path`` for a sweep with hash ``spec_hash`` (nothing is changed yet: :meth:`begin`
        does that); returns the folder and whether it resumes one (its finished rows are kept).

        * a new or empty folder: a fresh sweep;
        * a folder of the same sweep: ``resume`` continues it, ``force`` replaces it;
        * a folder of another sweep: refused unless ``force`` (``resume`` never mixes two specs);
        * any other non-empty folder: refused (``force`` too, unless it holds only sweep files).

        Raises:
            OutputExistsError, OutputError: the folder cannot be used as asked.
        """
        given = Path(path)
        place = OutputTarget(given, "dir", update=True, label=label).check()  # links and '..' resolved
        folder = cls(place.dest)
        p = folder.path
        name_of = place.name
        manifest = p / "sweep.json"
        if p.is_dir() and manifest.is_file():
            try:
                old = json.loads(read_text(manifest, "sweep.json", OutputError))
                old_hash, old_name = str(old["spec_hash"]), str(old.get("name", "?"))
            except (OSError, ValueError, KeyError, TypeError) as exc:
                raise OutputError(
                    f"{name_of} holds an unreadable sweep.json ({exc}); choose another --out"
                ) from None
            same = old_hash == spec_hash
            done = len(list(folder.cases.glob("*.json"))) if folder.cases.is_dir() else 0
            if resume and same:
                folder.target = place
                return folder, True
            if not force:
                if same:
                    raise OutputExistsError(
                        f"{name_of} holds this sweep's results ({done} cases done); use --resume to "
                        "continue it, or --force to start it again"
                    )
                raise OutputExistsError(
                    f"{name_of} holds the results of another sweep ({old_name!r}, spec {old_hash}; this "
                    f"spec is {spec_hash}); --resume continues only the same spec: choose another --out, "
                    "or use --force to replace them"
                )
            OutputTarget(given, "dir", force=True, owns=frozenset(SWEEP_FILES), update=True, label=label,
                         ours=result_folder("sweep.json")).check_contents()
            folder.target = place
            return folder, False
        if resume and p.is_dir() and listing(p):
            raise OutputExistsError(
                f"{name_of} holds no sweep (no sweep.json) to resume; choose another --out"
            )
        OutputTarget(given, "dir", force=force, owns=frozenset(SWEEP_FILES), update=True, label=label,
                     ours=result_folder("sweep.json")).check_contents()
        folder.target = place
        return folder, False

    def begin(self, resumed: bool) -> None:
        """Start writing: the folder is verified to be the one checked (:meth:`OutputTarget.verify`:
        no link on the way changed, nothing replaced it), then a sweep that does not resume first
        removes an earlier sweep's files."""
        if self.target is not None:
            self.target.verify()
        if not resumed and self.path.is_dir():
            self._clear()

    def _clear(self) -> None:
        # sweep.json last: a clear cut off half-way still leaves a folder recognisably this sweep's
        for name in [*SWEEP_FILES[1:], SWEEP_FILES[0]]:
            q = self.path / name
            if q.is_dir() and not q.is_symlink():
                shutil.rmtree(q)
            elif q.exists() or q.is_symlink():
                q.unlink()

    # -------------------------------------------------------------- writing
    def write_manifest(self, document: Mapping[str, Any], spec_toml: str, base_toml: str) -> None:
        """``sweep.json`` (written first: it marks the folder as this sweep's), ``sweep.toml`` and
        ``base.toml``."""
        write_json(self.path / "sweep.json", document)
        write_text(self.path / "base.toml", base_toml)
        write_text(self.path / "sweep.toml", spec_toml)

    def write_row(self, case: Case, row: Mapping[str, Any]) -> dict[str, Any]:
        """The finished case's row, atomically; returns it as stored."""
        stored = {
            "case": case.key,
            "index": case.number,
            "params": case.params,
            "seed": case.seed,
            "status": row["status"],
            "message": row["message"],
            "wall_s": row.get("wall_s", 0.0),
            "metrics": row.get("metrics", {}),
        }
        write_json(self.cases / f"{case.key}.json", stored)
        return stored

    def finished(self) -> dict[str, dict[str, Any]]:
        """Rows already written, by case hash (a file that cannot be read is left to be re-run)."""
        out: dict[str, dict[str, Any]] = {}
        if not self.cases.is_dir():
            return out
        for f in sorted(self.cases.glob("*.json")):
            try:  # a regular file of ours only: a pipe or a device there is never read
                row = json.loads(read_text(f, "case row", OutputError))
                out[str(row["case"])] = row
            except (OSError, ValueError, KeyError, TypeError):
                log.warning("sweep: %s cannot be read; its case runs again", f)
        return out

    def agree(self, rows: dict[str, dict[str, Any]], known: set[str]) -> None:
        """Make ``rows`` hold exactly the case files of the cases ``known`` (read only where a
        file has no row yet: a signal landed between its rename and its row reaching ``rows``)."""
        names = {n[: -len(".json")] for n in (os.listdir(self.cases) if self.cases.is_dir() else ())
                 if n.endswith(".json")}
        on_disk = names & known
        for key in [k for k in rows if k not in on_disk]:
            del rows[key]
        missing = on_disk - set(rows)
        if missing:
            rows.update({k: r for k, r in self.finished().items() if k in missing})

    def write_table(
        self, keys: Sequence[str], cases: Sequence[Case], rows: Mapping[str, Mapping[str, Any]]
    ) -> list[Path]:
        """``results.csv`` (and ``results.parquet`` with pyarrow) from the rows, in case order."""
        columns, records = table_rows(keys, cases, rows)
        paths = [write_text(self.path / "results.csv", csv_text(columns, records))]
        if have_parquet():
            paths.append(write_parquet(self.path / "results.parquet", columns, records, keys))
        return paths


# ------------------------------------------------------------------ the table
def table_columns(keys: Sequence[str], rows: Iterable[Mapping[str, Any]]) -> list[str]:
    """Swept keys, the fixed columns, then every metric (sorted)."""
    metrics: set[str] = set()
    for r in rows:
        metrics.update(r.get("metrics", {}))
    return [*keys, *FIXED_COLUMNS, *sorted(metrics)]


def table_rows(
    keys: Sequence[str], cases: Sequence[Case], rows: Mapping[str, Mapping[str, Any]]
) -> tuple[list[str], list[dict[str, Any]]]:
    """The columns and one record per finished case, in the sweep's order."""
    done = [(c, rows[c.key]) for c in cases if c.key in rows]
    columns = table_columns(keys, (r for _, r in done))
    records = []
    for c, r in done:
        rec: dict[str, Any] = {k: c.params.get(k) for k in keys}
        rec.update(seed=c.seed, status=r["status"], message=r.get("message", ""), case=c.key)
        rec.update(r.get("metrics", {}))
        records.append(rec)
    return columns, records


def _cell(v: Any) -> str:
    if v is None:
        return ""
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, float):
        return repr(v) if v == v and abs(v) != float("inf") else ""
    return str(v)


def csv_text(columns: Sequence[str], records: Sequence[Mapping[str, Any]]) -> str:
    """The table as CSV (floats in full precision, empty cells for missing values)."""
    buf = io.StringIO()
    w = csv.writer(buf, lineterminator="\n")
    w.writerow(columns)
    for r in records:
        w.writerow([_cell(r.get(c)) for c in columns])
    return buf.getvalue()


def have_parquet() -> bool:
    """Whether pyarrow is installed (Parquet is written then)."""
    try:
        import pyarrow  # noqa: F401
    except ImportError:
        return False
    return True


def _column(values: list[Any]) -> tuple[str, list[Any]]:
    present = [v for v in values if v is not None]
    if present and all(isinstance(v, bool) for v in present):
        return "bool", values
    if present and all(isinstance(v, int) and not isinstance(v, bool) for v in present):
        return "int64", values
    if all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in present):
        return "float64", [None if v is None else float(v) for v in values]
    return "string", [None if v is None else (v if isinstance(v, str) else json.dumps(v)) for v in values]


def write_parquet(
    path: Path, columns: Sequence[str], records: Sequence[Mapping[str, Any]], keys: Sequence[str] = ()
) -> Path:
    """The table as Parquet (pyarrow), typed per column: numbers, strings, booleans; nulls where missing."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays, fields = [], []
    for c in columns:
        kind, values = _column([r.get(c) for r in records])
        if c in ("status", "message", "case"):
            kind, values = "string", [str(v) for v in values]
        typ = {"bool": pa.bool_(), "int64": pa.int64(), "float64": pa.float64(), "string": pa.string()}[kind]
        arrays.append(pa.array(values, type=typ))
        fields.append(pa.field(c, typ))
    table = pa.Table.from_arrays(arrays, schema=pa.schema(fields))
    atomic_write(path, lambda p: pq.write_table(table, str(p)))
    return Path(path)


def read_csv(path: Path | str) -> list[dict[str, str]]:
    """``results.csv`` as one dict per row (text cells)."""
    with open(path, newline="", encoding="utf-8") as f:
        return list(csv.DictReader(f))
