"""A sweep's results: the journal of finished runs, the Parquet table, the summary and the plot.

The results directory holds

- ``runs.jsonl``: the journal, one JSON line per finished run, appended (and flushed to disk) as each run
  ends — a killed sweep loses only the runs in flight, and a line cut short by the kill is dropped;
- ``results.parquet``: one row per run of the sweep, in run order, rebuilt from the journal at the end;
- ``sweep.toml`` (the sweep file as run), ``summary.txt`` and ``plot.png``.

Rows are keyed by run id (:class:`~comanip.sweep.spec.Run`): resuming runs only the ids that are not in the
journal yet (and those interrupted; with ``--retry-failed`` also those that failed or timed out); journal lines
of ids the sweep no longer has are kept but left out of the table. The error text of a row that did not
complete starts with where it comes from: ``sweep FILE, run N (key = value, …): `` then the run's own error.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from comanip.exceptions import ComanipError
from comanip.sweep.spec import Run, SweepSpec

__all__ = [
    "FIXED_COLUMNS",
    "RETRY",
    "RETRY_FAILED",
    "Journal",
    "build_rows",
    "metric_columns",
    "plot_results",
    "read_results",
    "summary_table",
    "write_parquet",
]

JOURNAL = "runs.jsonl"
TABLE = "results.parquet"
# statuses a resumed sweep runs again: the run did not end on its own
RETRY = frozenset({"interrupted"})
# statuses ``--retry-failed`` runs again too: the run may succeed another time (a larger limit, a fixed bug, a
# worker that is not killed); a divergence is the run's result and is kept
RETRY_FAILED = frozenset({"failed", "timeout"})
FIXED_COLUMNS = ("run", "run_id", "point", "sample")
RESULT_COLUMNS = ("status", "error", "warnings", "wall_time_s", "real_time_factor")


class Journal:
    """The append-only record of finished runs in ``directory/runs.jsonl``.

    Only one process may write it at a time: :meth:`lock` holds an exclusive lock on the directory (POSIX).
    """

    def __init__(self, directory: str | os.PathLike[str]) -> None:
        self.directory = Path(directory)
        self.path = self.directory / JOURNAL
        self._file: Any = None
        self._lock: Any = None

    def read(self) -> dict[str, dict[str, Any]]:
        """The finished runs by id (the last line wins; a truncated or garbled line is skipped)."""
        out: dict[str, dict[str, Any]] = {}
        if not self.path.is_file():
            return out
        with open(self.path, encoding="utf-8") as f:
            for line in f:
                if not line.endswith("\n"):
                    break  # cut short by a kill
                try:
                    rec = json.loads(line)
                except json.JSONDecodeError:
                    continue
                if isinstance(rec, dict) and isinstance(rec.get("run_id"), str):
                    out[rec["run_id"]] = rec
        return out

    @contextlib.contextmanager
    def lock(self) -> Iterator[None]:
        """Hold the directory for writing; a second sweep on it fails at once, naming the directory."""
        self.directory.mkdir(parents=True, exist_ok=True)
        fh = open(self.directory / ".lock", "a+")
        try:
            try:
                import fcntl
            except ImportError:  # pragma: no cover (Windows: no lock)
                fcntl = None  # type: ignore[assignment]
            if fcntl is not None:
                try:
                    fcntl.flock(fh, fcntl.LOCK_EX | fcntl.LOCK_NB)
                except OSError:
                    raise ComanipError(f"another sweep is writing {self.directory}; wait for it to end, or give "
                                       "another --out") from None
            yield
        finally:
            fh.close()

    def open(self) -> None:
        """Open for appending; a last line cut short by a kill is removed first."""
        self.directory.mkdir(parents=True, exist_ok=True)
        if self.path.is_file():
            with open(self.path, "rb+") as f:
                data = f.read()
                if data and not data.endswith(b"\n"):
                    f.truncate(data.rfind(b"\n") + 1)
        self._file = open(self.path, "a", encoding="utf-8")

    def append(self, record: dict[str, Any]) -> None:
        """Write one finished run, on disk before returning."""
        self._file.write(json.dumps(record, allow_nan=True, separators=(",", ":")) + "\n")
        self._file.flush()
        os.fsync(self._file.fileno())

    def flush(self) -> None:
        """Put what was appended on disk (after an interrupted :meth:`append`)."""
        if self._file is not None:
            self._file.flush()
            os.fsync(self._file.fileno())

    def close(self) -> None:
        if self._file is not None:
            self._file.close()
            self._file = None

    def clear(self) -> None:
        """Forget every result (``--restart``)."""
        self.close()
        for name in (JOURNAL, TABLE):
            with contextlib.suppress(FileNotFoundError):
                (self.directory / name).unlink()


# --------------------------------------------------------------------------- #
# the table                                                                    #
# --------------------------------------------------------------------------- #
def _metric_order() -> list[str]:
    import dataclasses

    from comanip.sim.metrics import Metrics

    return [f.name for f in dataclasses.fields(Metrics)]


def metric_columns(records: list[dict[str, Any]]) -> list[str]:
    """The metric columns of the records, in the order of :class:`~comanip.sim.metrics.Metrics` (joints in
    model order: ``tracking_rms_rad[theta]``, …)."""
    seen: dict[str, list[str]] = {}
    for rec in records:
        for col in rec.get("metrics") or {}:
            base = col.split("[", 1)[0]
            cols = seen.setdefault(base, [])
            if col not in cols:
                cols.append(col)
    order = _metric_order()
    out = []
    for base in order + sorted(set(seen) - set(order)):
        out.extend(seen.get(base, []))
    return out


def _column_kind(values: list[Any]) -> str:
    """How a parameter column is written: bool, int, float, str, or JSON text (lists, tables, mixed kinds)."""
    if all(isinstance(v, bool) for v in values):
        return "bool"
    if all(isinstance(v, int) and not isinstance(v, bool) for v in values):
        return "int"
    if all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
        return "float"
    if all(isinstance(v, str) for v in values):
        return "str"
    return "json"


def build_rows(spec: SweepSpec, runs: list[Run], records: dict[str, dict[str, Any]]) -> list[dict[str, Any]]:
    """One row per run that has a record, in run order: place, labels, parameters, outcome, metrics.

    Parameters that are lists or tables are JSON text; the metrics of a run that has none are None.
    """
    present = [records[r.run_id] for r in runs if r.run_id in records]
    mcols = metric_columns(present)
    labels = [a.name for a in spec.grid if a.labels is not None]
    keys = list(spec.keys)
    kinds = {k: _column_kind([r.params.get(k) for r in runs]) for k in keys}
    rows = []
    for r in runs:
        rec = records.get(r.run_id)
        if rec is None:
            continue
        row: dict[str, Any] = {"run": r.index, "run_id": r.run_id, "point": r.point, "sample": r.sample}
        for name in labels:
            row[name] = r.labels.get(name)
        for k in keys:
            v: Any = r.params.get(k)
            row[k] = json.dumps(v) if kinds[k] == "json" else float(v) if kinds[k] == "float" else v
        for c in RESULT_COLUMNS:
            row[c] = rec.get(c)
        if row["error"] and rec.get("status") != "completed":
            row["error"] = f"{spec.describe_run(r)}: {row['error']}"
        metrics = rec.get("metrics") or {}
        for c in mcols:
            v = metrics.get(c)
            row[c] = None if v is None else float(v)
        rows.append(row)
    return rows


def write_parquet(rows: list[dict[str, Any]], path: str | os.PathLike[str], columns: list[str] | None = None) -> Path:
    """Write rows as a Parquet table (atomically: a temporary file renamed into place)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    path = Path(path)
    if columns is None:
        columns = list(rows[0]) if rows else list(FIXED_COLUMNS + RESULT_COLUMNS)
    table = pa.Table.from_pylist(rows, schema=_schema(rows, columns))
    tmp = path.with_name(path.name + ".tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path


def _schema(rows: list[dict[str, Any]], columns: list[str]) -> Any:
    import pyarrow as pa

    fields = []
    for c in columns:
        values = [r.get(c) for r in rows if r.get(c) is not None]
        if c in ("run", "point", "sample"):
            tp = pa.int64()
        elif c in ("wall_time_s", "real_time_factor"):
            tp = pa.float64()
        elif values and all(isinstance(v, bool) for v in values):
            tp = pa.bool_()
        elif values and all(isinstance(v, int) and not isinstance(v, bool) for v in values):
            tp = pa.int64()
        elif values and all(isinstance(v, int | float) and not isinstance(v, bool) for v in values):
            tp = pa.float64()
        elif not values and c not in RESULT_COLUMNS and c not in ("run_id",):
            tp = pa.float64()  # a metric no run produced
        else:
            tp = pa.string()
        fields.append(pa.field(c, tp))
    return pa.schema(fields)


def read_results(path: str | os.PathLike[str]) -> list[dict[str, Any]]:
    """The rows of a sweep's ``results.parquet`` (or of the directory that holds it), as dicts."""
    p = Path(path)
    if p.is_dir():
        p = p / TABLE
    if not p.is_file():
        raise ComanipError(f"no sweep results at {p}: run `comanip sweep SWEEP --out {p.parent}` first")
    try:
        import pyarrow.parquet as pq
    except ImportError as e:
        raise ComanipError("reading sweep results needs pyarrow: pip install 'comanip[sweep]'") from e
    return pq.read_table(p).to_pylist()


# --------------------------------------------------------------------------- #
# the summary                                                                  #
# --------------------------------------------------------------------------- #
def resolve_metrics(wanted: tuple[str, ...] | list[str], columns: list[str]) -> list[str]:
    """Metric columns for names like ``sway_max_deg``, ``tracking_rms_rad[phi]``, ``tracking_rms_rad[1]`` or
    ``tracking_rms_rad`` (every joint)."""
    out = []
    for name in wanted:
        if name in columns:
            out.append(name)
            continue
        base, _, idx = name.partition("[")
        family = [c for c in columns if c.split("[", 1)[0] == base and "[" in c]
        if idx and idx.rstrip("]").isdigit() and int(idx.rstrip("]")) < len(family):
            out.append(family[int(idx.rstrip("]"))])
        elif not idx:
            out.extend(family)
    return list(dict.fromkeys(out))


def _fmt(x: Any) -> str:
    if x is None:
        return "–"
    if isinstance(x, float):
        if not math.isfinite(x):
            return "n/a"
        return f"{x:.4g}"
    return str(x)


def _axis_cells(spec: SweepSpec, row: dict[str, Any]) -> list[str]:
    cells = []
    for a in spec.grid:
        if a.labels is not None:
            cells.append(str(row[a.name]))
        else:
            cells.append(_fmt(row[a.keys[0]]))
    return cells


def _table(header: list[str], body: list[list[str]]) -> str:
    widths = [max(len(h), *(len(r[i]) for r in body)) if body else len(h) for i, h in enumerate(header)]
    lines = ["  ".join(h.ljust(w) for h, w in zip(header, widths))]
    lines.append("  ".join("-" * w for w in widths))
    lines += ["  ".join(c.rjust(w) for c, w in zip(r, widths)) for r in body]
    return "\n".join(lines)


def summary_table(spec: SweepSpec, rows: list[dict[str, Any]], *, total: int | None = None,
                  max_points: int = 60, max_errors: int = 10) -> str:
    """Counts by status, then one line per grid point: runs, completed, and each plotted metric (the mean over
    the completed samples, with min–max when there are several), then the first errors."""
    total = len(rows) if total is None else total
    counts: dict[str, int] = {}
    for r in rows:
        counts[r["status"]] = counts.get(r["status"], 0) + 1
    parts = [f"{n} {s}" for s, n in sorted(counts.items(), key=lambda kv: (kv[0] != "completed", kv[0]))]
    head = f"{spec.name}: {len(rows)} of {total} runs" + (f" ({', '.join(parts)})" if parts else "")
    columns = list(rows[0]) if rows else []
    metrics = resolve_metrics(spec.plot.metrics, columns)
    by_point: dict[int, list[dict[str, Any]]] = {}
    for r in rows:
        by_point.setdefault(r["point"], []).append(r)
    header = [a.name for a in spec.grid] + ["runs", "ok"] + metrics
    body = []
    for point in sorted(by_point)[:max_points]:
        group = by_point[point]
        ok = [r for r in group if r["status"] == "completed"]
        cells = [*_axis_cells(spec, group[0]), str(len(group)), str(len(ok))]
        for m in metrics:
            vals = [r[m] for r in ok if r.get(m) is not None and math.isfinite(r[m])]
            if not vals:
                cells.append("–")
            elif len(vals) == 1 or spec.samples == 1:
                cells.append(_fmt(vals[0]) if len(vals) == 1 else _fmt(sum(vals) / len(vals)))
            else:
                cells.append(f"{_fmt(sum(vals) / len(vals))} [{_fmt(min(vals))}, {_fmt(max(vals))}]")
        body.append(cells)
    out = [head, "", _table(header, body)]
    if len(by_point) > max_points:
        out.append(f"… {len(by_point) - max_points} more grid points in the Parquet table")
    failed = [r for r in rows if r["status"] != "completed"]
    if failed:
        out += ["", "runs that did not complete:"]
        labelled = {k for a in spec.grid if a.labels is not None for k in a.keys}
        runs = spec.runs()
        for r in failed[:max_errors]:
            where = [f"{a.name} = {r[a.name]}" for a in spec.grid if a.labels is not None]
            where += [f"{k} = {_fmt(r[k])}" for k in spec.keys if k not in labelled]
            err = (r.get("error") or "").splitlines()[0] if r.get("error") else ""
            if 0 <= r["run"] < len(runs):  # the table's error names the sweep and the keys: the line does here
                err = err.removeprefix(f"{spec.describe_run(runs[r['run']])}: ")
            err = err if len(err) <= 160 else err[:159] + "…"
            out.append(f"  run {r['run']} ({', '.join(where)}): {r['status']}: {err}")
        if len(failed) > max_errors:
            out.append(f"  … {len(failed) - max_errors} more")
    return "\n".join(out)


# --------------------------------------------------------------------------- #
# the plot                                                                     #
# --------------------------------------------------------------------------- #
def _plot_x(spec: SweepSpec, rows: list[dict[str, Any]]) -> str | None:
    """``[plot] x``, else the first numeric grid axis of one key, else the first numeric random draw (not a seed)."""
    if spec.plot.x is not None:
        return spec.plot.x

    def numeric(k: str) -> bool:
        return bool(rows) and all(isinstance(r.get(k), int | float) and not isinstance(r.get(k), bool) for r in rows)

    for a in spec.grid:
        if a.labels is None and numeric(a.keys[0]):
            return a.keys[0]
    for d in spec.random:
        if d.distribution != "seed" and numeric(d.key):
            return d.key
    return None


def plot_results(spec: SweepSpec, rows: list[dict[str, Any]], out: str | os.PathLike[str], *, dpi: int = 110) -> Path:
    """Each plotted metric against the swept ``x`` (one panel per metric), one series per combination of the
    other grid axes; several samples show as points with their mean as a line; runs that did not complete are
    marked ✕ along the bottom. matplotlib only (no pyplot): ``pip install 'comanip[sweep]'``."""
    try:
        from matplotlib.figure import Figure
    except ImportError as e:
        raise ComanipError("plotting needs matplotlib: pip install 'comanip[sweep]' (or pip install matplotlib)") from e
    columns = list(rows[0]) if rows else []
    metrics = resolve_metrics(spec.plot.metrics, columns)
    x_key = _plot_x(spec, rows)
    n = max(1, len(metrics))
    ncols = 1 if n == 1 else 2
    nrows = math.ceil(n / ncols)
    fig = Figure(figsize=(6.0 * ncols, 3.2 * nrows + 0.6), layout="constrained")
    axes = [fig.add_subplot(nrows, ncols, i + 1) for i in range(n)]
    others = [a for a in spec.grid if x_key not in a.keys]

    def series_of(r: dict[str, Any]) -> str:
        return ", ".join(f"{a.name} = {r[a.name] if a.labels is not None else _fmt(r[a.keys[0]])}" for a in others)

    def xval(r: dict[str, Any]) -> float:
        return float(r[x_key]) * spec.plot.x_scale if x_key is not None else float(r["run"])

    groups: dict[str, list[dict[str, Any]]] = {}
    for r in rows:
        groups.setdefault(series_of(r), []).append(r)
    drawn = x_key in {d.key for d in spec.random}  # every run has its own x: points, no line
    for ax, m in zip(axes, metrics):
        bad_labelled = False
        for i, (label, group) in enumerate(groups.items()):
            color = f"C{i % 10}"
            ok = [r for r in group if r["status"] == "completed" and r.get(m) is not None and math.isfinite(r[m])]
            name = (label or None) if ok else None  # a series with nothing to show stays out of the legend
            if drawn:
                ax.plot([xval(r) for r in ok], [r[m] for r in ok], "o", color=color, alpha=0.7, ms=4, label=name)
            else:
                if spec.samples > 1:
                    ax.plot([xval(r) for r in ok], [r[m] for r in ok], ".", color=color, alpha=0.35, ms=4)
                means: dict[float, list[float]] = {}
                for r in ok:
                    means.setdefault(xval(r), []).append(r[m])
                xs = sorted(means)
                ax.plot(xs, [sum(means[x]) / len(means[x]) for x in xs], "-o" if spec.samples == 1 else "-",
                        color=color, ms=4, label=name)
            bad = [xval(r) for r in group if r["status"] != "completed"]
            if bad:
                ax.plot(bad, [0.02] * len(bad), "x", color="red", ms=7, transform=ax.get_xaxis_transform(),
                        label=None if bad_labelled else "did not complete")
                bad_labelled = True
        ax.set_ylabel(m)
        ax.set_xlabel(spec.plot.x_label or (x_key or "run"))
        ax.grid(alpha=0.3)
        if ax is axes[0] and (len(groups) > 1 or any(r["status"] != "completed" for r in rows)):
            ax.legend(fontsize=8, loc="best")
    ok_n = sum(r["status"] == "completed" for r in rows)
    fig.suptitle(f"{spec.name}: {ok_n} of {len(rows)} runs completed")
    path = Path(out)
    fig.savefig(path, dpi=dpi)
    return path
