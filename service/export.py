"""Runs and ensembles as files analysis tools open: CSV (pandas) and netCDF (xarray), written once.

Both ``daq export`` and the service's content negotiation (``Accept: text/csv``,
``application/x-netcdf``) call the builders and writers here, so a file is the same whichever
path made it.  Pure: records in (``daq.store.queries.run_record``, ``service.analysis.ensemble``),
text or bytes out; no HTTP and no database.

* **netCDF**: netCDF-3 classic, written by ``scipy.io.netcdf_file`` (scipy is already a
  dependency; xarray, netCDF4-python, ncdump, MATLAB and R all read it).  CF style: every variable
  has ``units`` and ``long_name``; times are seconds since the Unix epoch in UTC (xarray decodes
  them to datetimes); flags are ``int8`` with ``flag_values``/``flag_meanings``; an ensemble point's
  run ids are a CF contiguous ragged array (``run_id(member)``, counted by ``run_count(point)``
  whose ``sample_dimension`` is ``member``).  Provenance (silolab version, the selection, the run
  ids, the dispersion model) is in the global attributes.
* **CSV**: one table, preceded by ``#`` comment lines that say the same as the netCDF's global
  attributes and each column's unit and meaning; ``pandas.read_csv(f, comment="#")`` reads it.
  Times are RFC 3339 UTC with ``Z``; a point's run ids are one field, separated by spaces.

Files carry no creation time: the same data give the same bytes (and the same ETag).
"""

from __future__ import annotations

import csv
import io
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from datetime import UTC, datetime
from typing import Any

from daq.store.queries import READING_COLUMNS, STEP_COLUMNS
from daq.store.queries import utc_text as store_utc_text
from daq.store.record import STEP

from . import __version__
from .schemas.results import EnsembleRead

JSON = "application/json"
CSV = "text/csv"
NETCDF = "application/x-netcdf"
MEDIA_TYPES = (JSON, CSV, NETCDF)  # in order of preference: JSON stays the default
SUFFIX = {CSV: "csv", NETCDF: "nc", JSON: "json"}

CONVENTIONS = "CF-1.8"
EPOCH_UNITS = "seconds since 1970-01-01 00:00:00"  # CF time units; the store's times are UTC
_INT_FILL = -2147483647  # netCDF-3's default int fill value, written only where a count is missing


# --- content negotiation -------------------------------------------------------------------------------------


def negotiate(accept: str | None, offered: Sequence[str] = MEDIA_TYPES) -> str | None:
    """Return the media type of ``offered`` that ``accept`` (an HTTP Accept header) prefers, else None.

    RFC 9110 12.5.1: ranges with q-values, ``type/*`` and ``*/*``; the most specific range that
    matches gives an offer its q; ties go to the earlier offer (JSON first).  No header: the first.
    """
    if accept is None or not accept.strip():
        return offered[0]
    ranges: list[tuple[str, str, float]] = []
    for item in accept.split(","):
        parts = [p.strip() for p in item.split(";")]
        kind = parts[0].lower()
        if not kind:
            continue
        q = 1.0
        for param in parts[1:]:
            name, _, value = param.partition("=")
            if name.strip().lower() == "q":
                try:
                    q = float(value)
                except ValueError:
                    q = 0.0
                q = q if math.isfinite(q) and 0.0 <= q <= 1.0 else 0.0
        main, _, sub = kind.partition("/")
        ranges.append((main, sub or "*", q))
    best: tuple[float, int] | None = None
    chosen = None
    for order, media in enumerate(offered):
        main, _, sub = media.partition("/")
        matches = [(specificity, q) for m, s, q in ranges
                   for specificity in [2 if (m, s) == (main, sub) else 1 if (m, s) == (main, "*")
                                       else 0 if (m, s) == ("*", "*") else -1]
                   if specificity >= 0]
        if not matches:
            continue
        q = max(matches)[1]  # the most specific matching range decides
        if q > 0 and (best is None or q > best[0]):
            best, chosen = (q, -order), media
    return chosen


def render(document: Document, media: str, *, leading: Sequence[tuple[str, Any]] = ()) -> tuple[bytes, str]:
    """The document as (body, Content-Type) in ``media`` (CSV or netCDF)."""
    if media == NETCDF:
        return to_netcdf(document), NETCDF
    if media == CSV:
        return to_csv(document, leading=leading).encode("utf-8"), CSV + "; charset=utf-8"
    raise ValueError(f"no file format for media type {media!r}; allowed: {CSV}, {NETCDF}")


def not_acceptable_message(accept: str) -> str:
    """The 406 message: what was asked for and the media types offered."""
    shown = accept if len(accept) <= 200 else accept[:200] + "..."
    return f"Accept: {shown!r} names no media type this resource is served as; allowed: {', '.join(MEDIA_TYPES)}"


# --- the table model -----------------------------------------------------------------------------------------


@dataclass(frozen=True)
class Column:
    """One variable: its name, unit (``""`` if none; ``"1"`` in netCDF), meaning and kind.

    ``kind``: ``float``, ``int``, ``flag`` (a bool), ``time`` (an RFC 3339 UTC string), ``text``,
    or ``ids`` (a list of ints: a ragged array in netCDF, space separated in CSV).
    """

    name: str
    units: str
    long_name: str
    kind: str = "float"
    flag_meanings: str = "false true"
    nc_name: str = ""  # the netCDF variable's name where ``name`` is taken by another table's ("" = name)


@dataclass(frozen=True)
class Table:
    """Rows along one dimension (``step``, ``reading``, ``point``)."""

    dimension: str
    columns: tuple[Column, ...]
    rows: list[dict[str, Any]]


@dataclass(frozen=True)
class Document:
    """What one file holds: a title, global attributes (provenance) and one or more tables."""

    title: str
    attrs: dict[str, Any]
    tables: tuple[Table, ...]
    csv_table: int = 0  # the table a CSV holds (CSV is one table)


def utc_text(value: Any) -> str | None:
    """An RFC 3339 UTC time with ``Z`` from a datetime (naive: UTC) or an ISO string; None stays None."""
    if value is None:
        return None
    if isinstance(value, str):
        value = datetime.fromisoformat(value.replace("Z", "+00:00"))
    return store_utc_text(value)


# --- builders ------------------------------------------------------------------------------------------------


def _step_columns() -> tuple[Column, ...]:
    out = []
    for name in STEP_COLUMNS:
        if name == "completed_at_utc":
            out.append(Column(name, "", "time the step was committed (UTC)", "time"))
            continue
        q = STEP[name]
        kind = "flag" if name == "relaxed" else "int" if name in ("step_index", "taps", "taps_total") else "float"
        meanings = "timed_out relaxed" if name == "relaxed" else "false true"
        out.append(Column(name, q.unit, q.description, kind, meanings))
    return tuple(out)


READING_COLUMN_INFO = {
    "step_index": Column("step_index", "", "step the reading belongs to (-1: before the first step)", "int",
                         nc_name="reading_step_index"),
    "t_s": Column("t_s", "s", "time on the acquisition clock"),
    "mass_g": Column("mass_g", "g", "balance reading"),
    "stable": Column("stable", "", "the balance flagged the reading stable", "flag", "dynamic stable"),
    "phase": Column("phase", "", "what the procedure was doing (baseline, tap, lower, relax, ...)", "text"),
}

# Run metadata that goes into a run file's global attributes (numbers keep their unit in their name).
_RUN_ATTRS = ("id", "client_id", "source", "status", "status_reason", "started_at_utc", "ended_at_utc",
              "mass_total_g", "overload_g", "diameter_cm", "bead_type", "bead_density_g_cm3", "bead_diameter_mm",
              "phi_w_deg", "phi_deg", "operator", "note", "taps_per_step", "lower_um", "steps_planned",
              "software_version", "excluded", "exclusion_reason", "campaign")


def run_document(record: Mapping[str, Any], *, readings: bool = False) -> Document:
    """One run (``run_record``'s dict): its steps, and with ``readings`` its raw balance readings."""
    attrs: dict[str, Any] = {"Conventions": CONVENTIONS, "title": f"silolab run {record['id']}",
                             "source": f"silolab {__version__} run store", "silolab_version": __version__,
                             "run_ids": str(record["id"])}
    for key in _RUN_ATTRS:
        value = record.get(key)
        attrs[f"run_{key}" if key in ("id", "source", "status") else key] = (
            utc_text(value) if key.endswith("_utc") else value)
    rig = record.get("rig") or {}
    attrs["rig"] = rig.get("name")
    attrs["rig_is_simulated"] = rig.get("is_simulated")
    steps = [{**s, "completed_at_utc": utc_text(s.get("completed_at_utc"))} for s in record["steps"]]
    tables = [Table("step", _step_columns(), steps)]
    if readings:
        tables.append(Table("reading", tuple(READING_COLUMN_INFO[c] for c in READING_COLUMNS),
                            list(record.get("readings") or [])))
    return Document(f"silolab run {record['id']}", attrs, tuple(tables), csv_table=1 if readings else 0)


ENSEMBLE_COLUMNS = (
    Column("mass_total_g", "g", "poured mass M_t of the group (mean of its runs)"),
    Column("overload_g", "g", "piston mass Q"),
    Column("mass_apparent_g", "g", "mean apparent mass M_e at the selected density"),
    Column("delta_g", "g", "dispersion Delta of M_e among the group's fills (sample std, 0 for one fill)"),
    Column("sem_g", "g", "standard error of the mean M_e, delta_g / sqrt(n)"),
    Column("n", "", "fills in the group", "int"),
    Column("delta_used_g", "g", "Delta the fits weigh the point with (own spread or the dispersion model)"),
    Column("sem_used_g", "g", "standard error the fits use, delta_used_g / sqrt(n)"),
    Column("delta_from_model", "", "delta_used_g comes from the dispersion model", "flag", "own_spread model"),
    Column("run_ids", "", "ids of the runs averaged into the point", "ids"),
)

# Selection keys of an ensemble document, in the order the provenance lists them (those present).
SELECTION_KEYS = ("density_g_cm3", "overload_g", "mass_tolerance_g", "overload_tolerance_g", "include_unrelaxed",
                  "diameter_cm", "rig")


def ensemble_document(ensemble: EnsembleRead, *, selection: Mapping[str, Any] | None = None) -> Document:
    """The ensemble (``analysis.ensemble``'s result) as one table of points with its provenance.

    ``selection``: extra selection filters to record beside the document's own (e.g. a rig)."""
    doc = ensemble.model_dump(exclude_unset=True)  # a file's rows and attributes are records
    chosen = {k: doc[k] for k in SELECTION_KEYS if k in doc}
    chosen.update({k: v for k, v in (selection or {}).items() if v is not None})
    points = doc["points"]
    run_ids = sorted({i for p in points for i in p["run_ids"]})
    attrs: dict[str, Any] = {
        "Conventions": CONVENTIONS,
        "title": f"silolab ensemble at density {doc['density_g_cm3']:g} g/cm3, overload {doc['overload_g']:g} g",
        "source": f"silolab {__version__} GET /ensemble", "silolab_version": __version__,
        "selection": ", ".join(f"{k}={_text(v)}" for k, v in chosen.items()),
        **{f"selection_{k}": v for k, v in chosen.items()},
        "run_ids": " ".join(map(str, run_ids)),
        "n_runs_used": doc["n_runs_used"],
        "excluded": "; ".join(f"run {r['run_id']}: {r['reason']}" for r in doc.get("excluded", [])),
        "skipped": "; ".join(f"run {r['run_id']}: {r['reason']}" for r in doc.get("skipped", [])),
        "unrelaxed_steps": doc.get("unrelaxed_steps"),
        "unrelaxed_steps_left_out": doc.get("unrelaxed_steps_left_out"),
    }
    disp = doc.get("dispersion") or {}
    if disp:
        attrs["dispersion_model"] = disp.get("form")
        attrs["dispersion_available"] = disp.get("available")
        attrs["dispersion_message"] = disp.get("message")
        for key, value in (disp.get("params") or {}).items():
            attrs[f"dispersion_{key}"] = value
        for key in ("reference_mass_g", "reference_density_g_cm3", "floor_g", "n_groups", "n_densities", "dof",
                    "deviance_per_dof", "sparse_n"):
            attrs[f"dispersion_{key}"] = disp.get(key)
    return Document(attrs["title"], attrs, (Table("point", ENSEMBLE_COLUMNS, list(points)),))


def _text(value: Any) -> str:
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, float):
        return repr(value)  # every digit: the header says exactly what was selected
    return str(value)


# --- writers -------------------------------------------------------------------------------------------------


def to_csv(document: Document, *, leading: Sequence[tuple[str, Any]] = ()) -> str:
    """The document's CSV table with its ``#`` header; ``leading``: constant columns put first (``run_id``)."""
    table = document.tables[document.csv_table]
    buffer = io.StringIO()
    buffer.write(f"# {document.title}\n")
    for key, value in document.attrs.items():
        if value is not None and value != "" and key != "title":
            buffer.write(f"# {key}: {_comment(value)}\n")
    for name, _ in leading:
        buffer.write(f"# column {name}: run id\n")
    for col in table.columns:
        unit = f" [{col.units}]" if col.units else ""
        what = {"time": " (RFC 3339, UTC)", "ids": " (space separated)", "flag": " (True/False)"}.get(col.kind, "")
        buffer.write(f"# column {col.name}{unit}: {col.long_name}{what}\n")
    writer = csv.writer(buffer, lineterminator="\n")
    writer.writerow([name for name, _ in leading] + [c.name for c in table.columns])
    constant = [value for _, value in leading]
    for row in table.rows:
        writer.writerow(constant + [_csv_value(row.get(c.name), c) for c in table.columns])
    return buffer.getvalue()


def _comment(value: Any) -> str:
    text = _text(value)
    return " | ".join(text.splitlines())  # one comment line per attribute, whatever the text holds


def _csv_value(value: Any, col: Column) -> Any:
    if value is None:
        return ""
    if col.kind == "ids":
        return " ".join(str(int(v)) for v in value)
    if col.kind == "float":
        return repr(float(value))  # shortest repr that round-trips: pandas reads back the same double
    return value


def to_netcdf(document: Document) -> bytes:
    """The document as netCDF-3 classic bytes (every table, its dimension, CF attributes)."""
    import numpy as np
    from scipy.io import netcdf_file

    buffer = io.BytesIO()
    nc = netcdf_file(buffer, "w", version=1)
    try:
        for key, value in document.attrs.items():
            if value is not None:
                setattr(nc, key, _nc_attr(value))
        for table in document.tables:
            # Fixed lengths (an empty table is a dimension of length 0, which xarray reads back as
            # such): no record dimension, so no variable is written record by record.
            nc.createDimension(table.dimension, len(table.rows))
            for col in table.columns:
                values = [row.get(col.name) for row in table.rows]
                if col.kind == "ids":
                    _ragged(nc, table, col, values, np)
                    continue
                _variable(nc, table.dimension, col, values, np)
        nc.flush()
        return buffer.getvalue()  # taken before close(), which closes the buffer
    finally:
        nc.close()


def _variable(nc: Any, dim: str, col: Column, values: list[Any], np: Any) -> None:
    attrs: dict[str, Any] = {"long_name": col.long_name, "units": col.units or "1"}
    name = col.nc_name or col.name
    if col.kind == "float":
        data = np.array([np.nan if v is None else float(v) for v in values], dtype=">f8")
        var = nc.createVariable(name, "d", (dim,))
        if any(v is None for v in values):
            attrs["_FillValue"] = np.nan
    elif col.kind == "int":
        data = np.array([_INT_FILL if v is None else int(v) for v in values], dtype=">i4")
        var = nc.createVariable(name, "i", (dim,))
        if any(v is None for v in values):
            attrs["_FillValue"] = np.int32(_INT_FILL)
    elif col.kind == "flag":
        data = np.array([-1 if v is None else int(bool(v)) for v in values], dtype="i1")
        var = nc.createVariable(name, "b", (dim,))
        attrs["flag_values"] = np.array([0, 1], dtype="i1")
        attrs["flag_meanings"] = col.flag_meanings  # with long_name, says what 0 and 1 mean
        if any(v is None for v in values):
            attrs["_FillValue"] = np.int8(-1)
    elif col.kind == "time":
        data = np.array([np.nan if v is None else _epoch_s(v) for v in values], dtype=">f8")
        var = nc.createVariable(name, "d", (dim,))
        attrs.update(units=EPOCH_UNITS, calendar="standard", standard_name="time")
        if any(v is None for v in values):
            attrs["_FillValue"] = np.nan
    else:  # text: a char array along a string dimension; xarray joins and decodes it (``_Encoding``)
        encoded = [(v or "").encode("utf-8") for v in values]
        width = max([len(b) for b in encoded] + [1])
        strlen = f"{name}_strlen"
        nc.createDimension(strlen, width)
        data = np.array([list(b.ljust(width, b"\0")) for b in encoded], dtype="u1").view("S1").reshape(
            len(values), width)
        var = nc.createVariable(name, "c", (dim, strlen))
        attrs["_Encoding"] = "utf-8"
        del attrs["units"]
    if len(values):
        var[:] = data
    for key, value in attrs.items():
        setattr(var, key, value)


def _ragged(nc: Any, table: Table, col: Column, values: list[Any], np: Any) -> None:
    """A column of id lists as a CF contiguous ragged array: ``run_id(member)`` and ``run_count(point)``."""
    flat = [int(i) for ids in values for i in (ids or [])]
    member = "member"
    nc.createDimension(member, len(flat))
    ids = nc.createVariable("run_id", "i", (member,))
    if flat:
        ids[:] = np.array(flat, dtype=">i4")
    ids.long_name = "run ids of the points, point after point (run_count of them each)"
    ids.units = "1"
    count = nc.createVariable("run_count", "i", (table.dimension,))
    if values:
        count[:] = np.array([len(v or []) for v in values], dtype=">i4")
    count.long_name = "how many of run_id belong to each point (CF contiguous ragged array)"
    count.units = "1"
    count.sample_dimension = member


def _epoch_s(text: str) -> float:
    moment = datetime.fromisoformat(text.replace("Z", "+00:00"))
    moment = moment.replace(tzinfo=UTC) if moment.tzinfo is None else moment
    return moment.timestamp()


def _nc_attr(value: Any) -> Any:
    import numpy as np

    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, int):
        return np.int32(value) if -2**31 < value < 2**31 else str(value)  # netCDF-3 has no 64-bit integers
    if isinstance(value, float):
        return np.float64(value)  # scipy would write a bare float as 32-bit
    text = json.dumps(value, sort_keys=True) if isinstance(value, dict | list) else str(value)
    # As UTF-8 bytes (netCDF-3 characters are bytes; xarray decodes them as UTF-8): scipy would
    # encode a str as ASCII and fail on a note such as "José's fill".
    return text.encode("utf-8")
