"""`Epoch`: array-valued instants with an explicit time scale.

Storage is one float64 array `tdb_s` (T,): TDB seconds past J2000 (2000-01-01T12:00:00 TDB),
identical to SPICE ET. All conversions are vectorised and follow SPICE:

- UTC <-> TAI: TAI - UTC = DELTA_AT from the leap-second table of the LSK (`np.searchsorted`);
  before 1972 SPICE uses DELTA_AT(1) - 1 = 9 s, and so do we.
- TAI <-> TDB: ET - TAI = DELTA_T_A + K sin(E), E = M + EB sin(M), M = M0 + M1 ET
  (constants from the LSK). TDB -> TAI is closed form; TAI -> TDB is a fixed-point iteration
  (contraction factor K M1 ~ 3e-10, three passes reach float64 round-off).

"UTC seconds" below means the UTC calendar label counted at 86400 s per day from
2000-01-01T12:00:00 UTC (leap seconds not counted); "TAI seconds" are SI seconds past
2000-01-01T12:00:00 TAI (SPICE's TAI). A float64 `tdb_s` near 2026 resolves 0.12 us.
"""

from __future__ import annotations

import functools
import re
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from lunanav.core.constants import DAY_S
from lunanav.core.data import leapseconds_path

SCALES = ("UTC", "TAI", "TDB")
_J2000_DATE = np.datetime64("2000-01-01", "D")
_J2000_LABEL_NS = np.datetime64("2000-01-01T12:00:00", "ns")
_HALF_DAY_S = 43_200
_JD_J2000 = 2451545.0
_ISO_UNITS = {0: "s", 3: "ms", 6: "us", 9: "ns"}
_FORMAT_HELP = (
    "expected 'YYYY-MM-DDTHH:MM:SS[.fff] SCALE' (a space may replace 'T', seconds are "
    "optional) with SCALE one of UTC, TAI, TDB, e.g. '2026-06-11T15:00:00 UTC'"
)
_ISO_RE = re.compile(
    r"^\s*(\d{4}-\d{2}-\d{2})[T ](\d{2}):(\d{2})(?::(\d{2})(\.\d*)?)?\s+([A-Za-z]+)\s*$"
)
_MONTHS = {
    m: i + 1
    for i, m in enumerate(
        ("JAN", "FEB", "MAR", "APR", "MAY", "JUN", "JUL", "AUG", "SEP", "OCT", "NOV", "DEC")
    )
}


@dataclass(frozen=True)
class _LeapTable:
    """LSK constants. `utc_b[i]` (UTC seconds) starts the step with TAI - UTC = `dat[i]`."""

    delta_t_a: float
    k: float
    eb: float
    m0: float
    m1: float
    utc_b: np.ndarray  # (L+2,) with -inf and +inf sentinels
    dat: np.ndarray  # (L+2,) TAI - UTC, s
    tai_b: np.ndarray  # (L+2,) utc_b + dat: TAI seconds at which each step starts


def _lsk_number(token: str) -> float:
    return float(token.replace("D", "E").replace("d", "e"))


@functools.lru_cache(maxsize=1)
def _leap_table() -> _LeapTable:
    """Parse the DELTET/ assignments of the LSK text (data blocks only)."""
    text = leapseconds_path().read_text(encoding="latin-1")
    blocks = re.findall(r"\\begindata(.*?)(?:\\begintext|\Z)", text, flags=re.DOTALL)
    data = " ".join(blocks)
    values = {
        key: body.strip("()").split()
        for key, body in re.findall(r"DELTET/(\w+)\s*=\s*(\([^)]*\)|\S+)", data)
    }
    pairs = [tok.strip(",") for tok in values["DELTA_AT"] if tok.strip(",")]
    dat, utc_b = [], []
    for value, date in zip(pairs[0::2], pairs[1::2], strict=True):
        year, mon, day = date.lstrip("@").split("-")
        d = np.datetime64(f"{int(year):04d}-{_MONTHS[mon.upper()]:02d}-{int(day):02d}", "D")
        utc_b.append(float((d - _J2000_DATE).astype(np.int64) * 86400 - _HALF_DAY_S))
        dat.append(_lsk_number(value))
    dat_arr = np.array([dat[0] - 1.0, *dat, dat[-1]])
    utc_arr = np.array([-np.inf, *utc_b, np.inf])
    m0, m1 = (_lsk_number(t) for t in values["M"])
    return _LeapTable(
        delta_t_a=_lsk_number(values["DELTA_T_A"][0]),
        k=_lsk_number(values["K"][0]),
        eb=_lsk_number(values["EB"][0]),
        m0=m0,
        m1=m1,
        utc_b=utc_arr,
        dat=dat_arr,
        tai_b=utc_arr + dat_arr,
    )


def _utc_to_tai(utc_s: np.ndarray) -> np.ndarray:
    """TAI = UTC + DELTA_AT(UTC), UTC seconds -> TAI seconds."""
    lt = _leap_table()
    idx = np.searchsorted(lt.utc_b, utc_s, side="right") - 1
    return utc_s + lt.dat[idx]


def _tai_to_utc(tai_s: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """TAI seconds -> (UTC seconds, in_leap). Inside a positive leap second, UTC seconds fall
    in [U_b, U_b + 1) of the next day and `in_leap` is True (the label is 23:59:60.x)."""
    lt = _leap_table()
    idx = np.searchsorted(lt.tai_b, tai_s, side="right") - 1
    utc_s = tai_s - lt.dat[idx]
    step = lt.dat[idx + 1] - lt.dat[idx]
    in_leap = (step > 0) & (tai_s >= lt.tai_b[idx + 1] - step)
    return utc_s, in_leap


def _tdb_minus_tai(tdb_s: np.ndarray) -> np.ndarray:
    """ET - TAI = DELTA_T_A + K sin(E), E = M + EB sin(M), M = M0 + M1 ET, seconds."""
    lt = _leap_table()
    m = lt.m0 + lt.m1 * tdb_s
    e = m + lt.eb * np.sin(m)
    return lt.delta_t_a + lt.k * np.sin(e)


def _tai_to_tdb(tai_s: np.ndarray) -> np.ndarray:
    """Solve ET = TAI + DELTA_T_A + K sin(E(ET)) by fixed-point iteration."""
    tdb_s = tai_s + _leap_table().delta_t_a
    for _ in range(3):
        tdb_s = tai_s + _tdb_minus_tai(tdb_s)
    return tdb_s


def _as_1d_float(values, name: str) -> np.ndarray:
    arr = np.atleast_1d(np.asarray(values, dtype=np.float64))
    if arr.ndim != 1:
        raise ValueError(f"{name} must be a scalar or a 1-D array, got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ValueError(f"{name} must be finite (no NaN/inf)")
    return arr


def _split_ns(ns: np.ndarray) -> np.ndarray:
    """int64 nanoseconds -> float seconds without losing the fraction (whole + frac)."""
    whole, frac = np.divmod(ns, 1_000_000_000)
    return whole.astype(np.float64) + frac.astype(np.float64) * 1e-9


class Epoch:
    """Array of instants, stored as TDB seconds past J2000 (= SPICE ET), shape (T,)."""

    __slots__ = ("_tdb_s",)

    def __init__(self, tdb_s):
        arr = _as_1d_float(tdb_s, "tdb_s").copy()
        arr.setflags(write=False)
        self._tdb_s = arr

    # ---- constructors -------------------------------------------------------------------
    @classmethod
    def from_tdb_s(cls, tdb_s) -> Epoch:
        """From TDB seconds past J2000 (SPICE ET)."""
        return cls(tdb_s)

    @classmethod
    def from_tai_s(cls, tai_s) -> Epoch:
        """From TAI seconds past 2000-01-01T12:00:00 TAI."""
        return cls(_tai_to_tdb(_as_1d_float(tai_s, "tai_s")))

    @classmethod
    def from_utc_datetime64(cls, values) -> Epoch:
        """From numpy datetime64 values read as UTC labels (no leap second representable)."""
        arr = np.atleast_1d(np.asarray(values))
        if arr.ndim != 1 or not np.issubdtype(arr.dtype, np.datetime64):
            raise ValueError(
                f"expected a 1-D datetime64 array, got dtype {arr.dtype} shape {arr.shape}"
            )
        if np.any(np.isnat(arr)):
            raise ValueError("datetime64 input contains NaT")
        ns = (arr.astype("datetime64[ns]") - _J2000_LABEL_NS).astype(np.int64)
        return cls(_tai_to_tdb(_utc_to_tai(_split_ns(ns))))

    @classmethod
    def from_string(cls, text: str | Sequence[str]) -> Epoch:
        """From ISO strings with a required scale word: '2026-06-11T15:00:00.25 UTC'.

        Scales: UTC, TAI, TDB. '23:59:60.x UTC' is accepted on leap-second days.
        Raises ValueError describing the format on anything else.
        """
        texts = [text] if isinstance(text, str) else list(text)
        fields = []
        for item in texts:
            match = _ISO_RE.match(item) if isinstance(item, str) else None
            if match is None:
                raise ValueError(f"cannot parse epoch {item!r}: {_FORMAT_HELP}")
            scale = match.group(6).upper()
            if scale not in SCALES:
                raise ValueError(
                    f"unknown time scale {match.group(6)!r} in {item!r}: allowed scales are "
                    f"{', '.join(SCALES)} ({_FORMAT_HELP})"
                )
            fields.append(
                (
                    match.group(1),
                    match.group(2),
                    match.group(3),
                    match.group(4) or "0",
                    match.group(5) or "",
                    scale,
                )
            )
        if not fields:
            return cls(np.empty(0))
        dates, hh, mm, ss, frac, scales = zip(*fields, strict=True)
        try:
            days = (np.array(dates, dtype="datetime64[D]") - _J2000_DATE).astype(np.int64)
        except ValueError:
            bad = next(t for t, d in zip(texts, dates, strict=True) if not _valid_date(d))
            raise ValueError(f"invalid calendar date in {bad!r}: {_FORMAT_HELP}") from None
        hh, mm, ss = (np.array(v, dtype=np.int64) for v in (hh, mm, ss))
        frac_s = np.array([float("0" + f) if f not in ("", ".") else 0.0 for f in frac])
        scales = np.array(scales)
        bad = (hh > 23) | (mm > 59) | (ss > 60) | ((ss == 60) & (scales != "UTC"))
        if np.any(bad):
            item = texts[int(np.argmax(bad))]
            raise ValueError(f"time of day out of range in {item!r}: {_FORMAT_HELP}")
        label_int = days * 86400 - _HALF_DAY_S + hh * 3600 + mm * 60 + ss
        label_s = label_int.astype(np.float64) + frac_s
        tai_s = label_s.copy()
        is_utc = scales == "UTC"
        leap = ss == 60
        lt = _leap_table()
        leap_ends = lt.utc_b[1:-1][np.diff(lt.dat)[:-1] > 0]
        # np.isin only with a second 60 present (it imports numpy.ma, ~30 ms of `validate`)
        not_leap_day = leap & ~np.isin(label_int, leap_ends) if np.any(leap) else leap
        if np.any(not_leap_day):
            item = texts[int(np.argmax(not_leap_day))]
            raise ValueError(
                f"{item!r}: second 60 is only valid at the end of a leap-second "
                "day of the leap-second table"
            )
        # 23:59:60.x labels the second before the boundary U_b: TAI = U_b + DELTA_AT - 1 + x.
        tai_s[is_utc] = _utc_to_tai(label_s[is_utc]) - leap[is_utc]
        tdb_s = _tai_to_tdb(tai_s)
        is_tdb = scales == "TDB"
        tdb_s[is_tdb] = label_s[is_tdb]
        return cls(tdb_s)

    @classmethod
    def grid(cls, start: Epoch, duration_s: float, step_s: float) -> Epoch:
        """Uniform grid in UTC: start + k step_s, k = 0..floor(duration_s/step_s) (inclusive
        end when step_s divides duration_s). Elapsed SI time includes any leap second."""
        if len(start) != 1:
            raise ValueError(f"grid start must be a single epoch, got {len(start)}")
        if not (np.isfinite(step_s) and step_s > 0):
            raise ValueError(f"step_s must be a positive number of seconds, got {step_s}")
        if not (np.isfinite(duration_s) and duration_s >= 0):
            raise ValueError(f"duration_s must be >= 0 seconds, got {duration_s}")
        n = int(np.floor(duration_s / step_s * (1.0 + 1e-12) + 1e-9)) + 1
        utc0, _ = _tai_to_utc(start.tai_s)
        return cls(_tai_to_tdb(_utc_to_tai(utc0[0] + step_s * np.arange(n))))

    # ---- views --------------------------------------------------------------------------
    @property
    def tdb_s(self) -> np.ndarray:
        """TDB seconds past J2000 (SPICE ET), (T,), read-only."""
        return self._tdb_s

    @property
    def tai_s(self) -> np.ndarray:
        """TAI seconds past 2000-01-01T12:00:00 TAI: TAI = ET - DELTA_T_A - K sin(E), (T,)."""
        return self._tdb_s - _tdb_minus_tai(self._tdb_s)

    def utc_datetime64(self) -> np.ndarray:
        """UTC labels as datetime64[ns], (T,). A leap second reads 23:59:59.999999999."""
        utc_s, in_leap = _tai_to_utc(self.tai_s)
        whole = np.floor(utc_s)
        ns = whole.astype(np.int64) * 1_000_000_000 + np.round((utc_s - whole) * 1e9).astype(
            np.int64
        )
        ns[in_leap] = whole[in_leap].astype(np.int64) * 1_000_000_000 - 1
        return _J2000_LABEL_NS + ns.astype("timedelta64[ns]")

    def utc_iso(self, digits: int = 6) -> list[str]:
        """UTC ISO strings with the scale word, e.g. '2026-06-11T15:00:00.000000 UTC'.
        `digits` fractional-second digits (0, 3, 6 or 9); leap seconds read '23:59:60.x'."""
        if digits not in _ISO_UNITS:
            raise ValueError(f"digits must be one of {sorted(_ISO_UNITS)}, got {digits}")
        utc_s, in_leap = _tai_to_utc(self.tai_s)
        utc_s = utc_s - in_leap  # label the leap second as 23:59:59.x, renamed :60 below
        scale = 10**digits
        whole = np.floor(utc_s)
        units = whole.astype(np.int64) * scale + np.round((utc_s - whole) * scale).astype(np.int64)
        # rounding must not carry a leap second into the next day
        units[in_leap] = np.minimum(
            units[in_leap], (whole[in_leap].astype(np.int64) + 1) * scale - 1
        )
        unit = _ISO_UNITS[digits]
        stamps = np.datetime64("2000-01-01T12:00:00", unit) + units.astype(f"timedelta64[{unit}]")
        text = np.datetime_as_string(stamps, unit=unit)
        if np.any(in_leap):
            leap_text = text[in_leap]
            text[in_leap] = np.char.add(
                np.char.add(leap_text.astype("U17"), "60"), np.strings.slice(leap_text, 19, None)
            )
        return [s + " UTC" for s in text.tolist()]

    def jd_tdb(self) -> tuple[np.ndarray, np.ndarray]:
        """(jd_whole, jd_fraction) TDB Julian date split for jplephem: whole = 2451545 + n days
        (exact), fraction = (ET - 86400 n) / 86400 in [0, 1)."""
        days = np.floor(self._tdb_s / DAY_S)
        return _JD_J2000 + days, (self._tdb_s - days * DAY_S) / DAY_S

    def offset(self, seconds) -> Epoch:
        """Shift by `seconds` (scalar or (T,)) of UTC calendar time (86400 s per UTC day)."""
        utc_s, _ = _tai_to_utc(self.tai_s)
        return Epoch(_tai_to_tdb(_utc_to_tai(utc_s + np.asarray(seconds, dtype=np.float64))))

    def elapsed_s(self, since: Epoch) -> np.ndarray:
        """TDB seconds elapsed since `since` (one epoch, or T of them): ET - ET_since, (T,)."""
        if len(since) not in (1, len(self)):
            raise ValueError(f"since must hold 1 or {len(self)} epochs, got {len(since)}")
        return self._tdb_s - since.tdb_s

    # ---- container protocol -------------------------------------------------------------
    def __len__(self) -> int:
        return self._tdb_s.shape[0]

    def __getitem__(self, index) -> Epoch:
        return Epoch(np.atleast_1d(self._tdb_s[index]))

    def __repr__(self) -> str:
        n = len(self)
        if n == 0:
            return "Epoch([], scale=TDB)"
        iso = self[[0, -1]].utc_iso(3) if n > 1 else self.utc_iso(3)
        span = iso[0] if n == 1 else f"{iso[0]} .. {iso[1]}"
        return f"Epoch(n={n}, {span}, stored as TDB s past J2000 (ET))"


def _valid_date(date: str) -> bool:
    try:
        np.datetime64(date, "D")
    except ValueError:
        return False
    return True


def whole_steps(span_s: float, step_s: float) -> int | None:
    """How many `step_s` make `span_s` when that is a whole number (the ratio within 1e-9 of
    an integer), else None: the one check that a step divides a span (a filter step the
    scenario step, a sample interval the filter step, an integrator step the output step)."""
    ratio = span_s / step_s
    n = round(ratio)
    return n if abs(ratio - n) <= 1e-9 else None
