"""Results on disk: atomic NetCDF and CSV writing and per-user summaries.

Nothing is left half-written: every file is written through `lunanav.core.atomic` (temporary
file in the same folder, then `os.replace`).
"""

from __future__ import annotations

import csv
import io
import re
from pathlib import Path

import numpy as np
import xarray as xr

from lunanav.core.atomic import atomic_path, write_text_atomic  # noqa: F401  (re-exported)
from lunanav.core.constants import C_MPS


def write_netcdf(ds: xr.Dataset, path: Path) -> None:
    """NetCDF4 with compression; booleans stored as int8 flags (NetCDF has no bool). A
    datetime64 `time` coordinate is UTC in lunanav: the file says so (`time_scale`)."""
    out, encoding = netcdf_ready(ds)
    with atomic_path(path) as tmp:
        out.to_netcdf(tmp, engine="netcdf4", encoding=encoding)


def netcdf_ready(ds: xr.Dataset) -> tuple[xr.Dataset, dict]:
    """`write_netcdf`'s dataset as stored (flags as int8, `time_scale`) and its encoding
    (also used by `lunanav.results.series_file`, which writes the same file in slices)."""
    out = ds.copy()
    if "time" in out.coords and out["time"].dtype.kind == "M":  # issue 14: every output
        out.attrs.setdefault("time_scale", "UTC")
    for name, var in out.variables.items():
        if var.dtype == bool:
            out[name] = var.astype(np.int8)
            out[name].attrs.update(var.attrs, flag_values="0 1", boolean=1)
    encoding = {
        name: {"zlib": True, "complevel": 4}
        for name, var in out.data_vars.items()
        if var.dtype.kind in "fiu"
    }
    return out, encoding


def read_netcdf(path: Path) -> xr.Dataset:
    """Open a lunanav results file, restoring boolean flags."""
    ds = xr.load_dataset(path, engine="netcdf4")
    for name, var in ds.variables.items():
        if var.attrs.get("boolean") == 1:
            attrs = {k: v for k, v in var.attrs.items() if k not in ("boolean", "flag_values")}
            ds[name] = var.astype(bool)
            ds[name].attrs = attrs
    return ds


def _pct(a: np.ndarray, q: float) -> float:
    a = a[np.isfinite(a)]
    return float(np.percentile(a, q)) if a.size else float("nan")


def user_summary(ds: xr.Dataset) -> list[dict]:
    """One row per user: availability of a fix, DOP percentiles, satellites and C/N0 ranges."""
    rows = []
    for user in ds["user"].values:
        u = ds.sel(user=user)
        cn0 = u["cn0_dbhz"].values
        cn0_tracked = np.where(u["tracked"].values, cn0, np.nan)
        gaps = ~u["fix"].values
        rows.append({
            "user": str(user),
            "kind": str(u["user_kind"].values),
            "epochs": int(u.sizes["time"]),
            "availability": float(np.mean(u["fix"].values)),
            # each epoch stands for one step, capped at the analysed span
            "max_outage_s": float(min(longest_run(gaps), u.sizes["time"] - 1)
                                  * ds.attrs.get("step_s", np.nan)),
            "mean_visible": float(u["n_visible"].mean()),
            "mean_tracked": float(u["n_tracked"].mean()),
            "min_tracked": int(u["n_tracked"].min()),
            "max_tracked": int(u["n_tracked"].max()),
            "gdop_p50": _pct(u["gdop"].values, 50), "gdop_p95": _pct(u["gdop"].values, 95),
            "pdop_p50": _pct(u["pdop"].values, 50), "pdop_p95": _pct(u["pdop"].values, 95),
            "hdop_p50": _pct(u["hdop"].values, 50), "hdop_p95": _pct(u["hdop"].values, 95),
            "vdop_p50": _pct(u["vdop"].values, 50), "vdop_p95": _pct(u["vdop"].values, 95),
            "cn0_min_dbhz": (float(np.nanmin(cn0_tracked)) if np.isfinite(cn0_tracked).any()
                             else float("nan")),
            "cn0_max_dbhz": (float(np.nanmax(cn0_tracked)) if np.isfinite(cn0_tracked).any()
                             else float("nan")),
        })
        if "terrain_blocked" in ds:  # [terrain] runs: what the DEM horizon took away
            hz = u["horizon_elevation_deg"].values
            rows[-1].update({
                "terrain_blocked_pairs": int(u["terrain_blocked"].values.sum()),
                "horizon_max_deg": float(np.max(hz)) if np.isfinite(hz).all() else float("nan"),
            })
    return rows


def longest_run(flags: np.ndarray) -> int:
    """Length of the longest run of True in a 1-D boolean array."""
    f = np.concatenate([[False], np.asarray(flags, bool), [False]]).astype(np.int8)
    d = np.diff(f)
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1)
    return int((ends - starts).max()) if starts.size else 0


#: A spreadsheet evaluates a cell that starts with one of these as a formula (OWASP "CSV
#: injection"); a text cell starting so (or with the guard ' itself) gets a leading '.
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r", "'")


def _is_number_text(text: str) -> bool:
    try:
        float(text)
    except ValueError:
        return False
    return True


def csv_cell(value):
    """A text cell made safe for spreadsheets: `=1+1` -> `'=1+1` (numbers, and text that
    reads as a number such as '-1.5', are left alone). Quoting of commas, quotes and line
    breaks is the csv module's. Inverse: `csv_cell_text`."""
    if (isinstance(value, str) and value.startswith(_FORMULA_START) and value != "-"
            and not _is_number_text(value)):  # "-" alone is the usual empty mark, not a formula
        return "'" + value
    return value


def csv_cell_text(cell: str) -> str:
    """The text `csv_cell` was given (drops the formula guard)."""
    if cell.startswith("'") and not _is_number_text(cell):
        return cell[1:]
    return cell


def rows_to_csv(rows: list[dict]) -> str:
    buf = io.StringIO()
    if rows:
        fields = list(dict.fromkeys(k for r in rows for k in r))  # union, first-seen order
        w = csv.writer(buf, lineterminator="\n")
        w.writerow([csv_cell(str(k)) for k in fields])
        fmt = lambda v: f"{v:.6g}" if isinstance(v, float) else csv_cell(v)
        for r in rows:  # a missing key is an empty cell (as csv.DictWriter's restval)
            w.writerow([fmt(r.get(k, "")) for k in fields])
    return buf.getvalue()


def write_csv(rows: list[dict], path: Path) -> None:
    write_text_atomic(path, rows_to_csv(rows))


PRECISION_COLUMNS = (
    "pos_h_3sigma_m", "pos_v_3sigma_m", "pos_3d_3sigma_m", "vel_h_3sigma_mps",
    "vel_v_3sigma_mps", "vel_3d_3sigma_mps", "clock_3sigma_m",
)


def precision_summary(prec: xr.Dataset, index: int) -> list[dict]:
    """Precision of every user at one instant (like the seed's Table 6), plus context."""
    rows = []
    when = str(prec["time"].values[index])[:23]
    for user in prec["user"].values:
        u = prec.sel(user=user)
        fixed = np.isfinite(u["pos_3d_3sigma_m"].values)
        row = {"user": str(user), "phase": str(u["user_phase"].values), "at_utc": when}
        if "filter_model" in u.coords:
            row["filter"] = str(u["filter_model"].values)
            row["sources"] = str(u["sources"].values)
            if "clock_source" in u.coords:
                row["clock_source"] = str(u["clock_source"].values)
        for key in PRECISION_COLUMNS:
            if key in u:
                row[key] = float(u[key].values[index])
        row["clock_3sigma_s"] = row["clock_3sigma_m"] / C_MPS
        if "n_tracked" in u:
            row["n_tracked"] = int(u["n_tracked"].values[index])
        row["share_with_solution"] = float(fixed.mean())
        # Over the epochs with a measurement update (>= 4 tracked), i.e. "when enough
        # satellites are visible" in the seed's words (dynamic filter: from its first update
        # on), from [filter] settle_s on.
        upd = fixed & ~u["no_update"].values if "no_update" in u else fixed
        t = prec["time"].values
        upd = upd & (t >= t[0] + np.timedelta64(int(prec.attrs.get("settle_s", 0.0) * 1e9), "ns"))
        after = t >= t[0] + np.timedelta64(int(prec.attrs.get("settle_s", 0.0) * 1e9), "ns")
        row["share_updating"] = float(upd.sum() / max(after.sum(), 1))  # of the epochs after settle
        if "n_meas" in u and row.get("filter") == "dynamic":  # epochs with a measurement
            row["share_measuring"] = float((u["n_meas"].values > 0).mean())
        for key in ("pos_h_3sigma_m", "pos_3d_3sigma_m", "vel_3d_3sigma_mps", "clock_3sigma_m"):
            if key not in u:
                continue
            v = u[key].values[upd]
            row[f"{key}_p50_updating"] = float(np.median(v)) if v.size else float("nan")
            row[f"{key}_p95_updating"] = float(np.percentile(v, 95)) if v.size else float("nan")
        for key in ("formal_pos_h_3sigma_m", "formal_vel_h_3sigma_mps"):
            if key in u:
                row[key] = float(u[key].values[index])
        for key in [k for k in u.data_vars if k.startswith("n_")
                    and k not in ("n_meas", "n_tracked")]:  # per-source availability
            v = u[key].values
            v = v[np.isfinite(v)]
            row[f"{key[2:]}_available"] = float((v > 0).mean()) if v.size else float("nan")
            row[f"{key[2:]}_mean_in_use"] = float(v.mean()) if v.size else float("nan")
        if "weak_gnss_cn0_p50_dbhz" in u:
            c = u["weak_gnss_cn0_p50_dbhz"].values
            row["weak_gnss_cn0_p50_dbhz"] = (float(np.nanmedian(c)) if np.isfinite(c).any()
                                             else float("nan"))
        if "predicted_utc" in prec.attrs:  # dynamic filter: mapped to a later epoch
            row["predicted_utc"] = prec.attrs["predicted_utc"]
            for key in ("pos_3d_3sigma_predicted_m", "vel_3d_3sigma_predicted_mps",
                        "pos_3d_3sigma_predicted_noise_m", "vel_3d_3sigma_predicted_noise_mps"):
                row[key] = float(u[key].values)
        rows.append(row)
    return rows


_MD_ESCAPES = {"\\": "\\\\", "|": "\\|", "`": "\\`", "<": "\\<", "\r\n": "\\n",
               "\n": "\\n", "\r": "\\n"}
_MD_RE = re.compile(r"\r\n|[\\|`<\r\n]")


def md_escape(text: str) -> str:
    """Text safe in a Markdown table cell or heading: backslash, `|`, backticks and `<` get a
    backslash (CommonMark escapes), a line break becomes the two characters `\\n`, so a
    name cannot end a cell, open code or HTML, or start a new line. Inverse: `md_unescape`."""
    return _MD_RE.sub(lambda m: _MD_ESCAPES[m.group(0)], str(text))


def md_unescape(text: str) -> str:
    """The text `md_escape` was given."""
    return re.sub(r"\\(.)", lambda m: "\n" if m.group(1) == "n" else m.group(1), text)


def rows_to_markdown(rows: list[dict], columns: list[str] | None = None) -> str:
    if not rows:
        return ""
    columns = [md_escape(c) for c in (columns or list(rows[0]))]
    rows = [{md_escape(k): v for k, v in r.items()} for r in rows]
    fmt = lambda v: f"{v:.4g}" if isinstance(v, float) else md_escape(str(v))
    lines = ["| " + " | ".join(columns) + " |", "|" + "---|" * len(columns)]
    lines += ["| " + " | ".join(fmt(r.get(c, "")) for c in columns) + " |" for r in rows]
    return "\n".join(lines) + "\n"
