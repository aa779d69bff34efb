"""A (time, user) NetCDF series written slice by slice: the full 1 Hz precision.nc of the
streamed chain (`lunanav.scenario.stream`, issue 15) without holding the series in memory.

The file is the one `lunanav.results.datasets.write_netcdf` writes for the whole dataset:

1. after the first time slice, the whole-length file is created empty: xarray writes the
   coordinates (the full time axis) and global attributes, and each data variable is created
   as xarray creates it for the slice with `write_netcdf`'s encoding (`netcdf_ready`, read
   back from a probe file of that slice): the same variables, dtypes, attributes,
   `_FillValue`, zlib level 4 and shuffle, and netCDF-C's default chunk shapes for the full
   length, as the whole-dataset write gets them;
2. each slice's values are stored into those variables (netCDF4, no masking or scaling),
   buffered per variable to whole bands of its HDF5 chunks along time so that every chunk
   is compressed once (a partial chunk would be read, inflated and deflated again at each
   slice), with no HDF5 chunk cache;
3. `finish` closes the file; the caller moves it into place (`move_into_place`, atomic). The
   file lives under a hidden temporary name in the output folder until then, and `abort` (any
   exception) removes it: nothing half-written ever has the final name.

Memory: one band per variable, chunk_time x users values (netCDF-C's default chunks of about 16 MiB,
`DEFAULT_CHUNK_BYTES`; `band_bytes`), not the series.
"""

from __future__ import annotations

import math
import os
import queue
import tempfile
import threading
from pathlib import Path

import netCDF4
import numpy as np
import xarray as xr

from lunanav.core.atomic import atomic_path
from lunanav.core.errors import LunanavError
from lunanav.results.datasets import netcdf_ready

__all__ = ["DEFAULT_CHUNK_BYTES", "SeriesWriter", "WriterThread", "band_bytes",
           "move_into_place", "open_series"]

#: netCDF-C's target chunk size for a variable with fixed dimensions (4.9: DEFAULT_CHUNK_SIZE)
DEFAULT_CHUNK_BYTES = 16 * 1024 * 1024


def band_bytes(n_time: int, n_user: int, itemsize: int) -> int:
    """Bytes of one time band (one chunk's rows, every user) of a (n_time, n_user) variable
    in netCDF-C's default chunks: each dimension cut into the same number k of pieces, k =
    ceil(sqrt(n_time n_user itemsize / DEFAULT_CHUNK_BYTES)) (checked against netCDF-C 4.9
    for 3 to 1,000 users and 1,861 to 86,401 epochs in tests/test_stream.py)."""
    k = max(1, math.ceil(math.sqrt(n_time * n_user * itemsize / DEFAULT_CHUNK_BYTES)))
    return math.ceil(n_time / k) * n_user * itemsize


class _Band:
    """One variable's rows buffered up to the end of its current band of chunks, then stored
    (deflated) from that one buffer, reused for the next band: no allocation per band (a
    freed band of tens of MB stays in the allocator's heap, and a second buffer to deflate
    from while the next fills cost 0.7 GB more at 100 users x 24 h, measured)."""

    def __init__(self, var, n_time: int):
        var.set_auto_maskandscale(False)
        # no HDF5 chunk cache (netCDF4's default is 64 MiB per variable): a band is whole
        # chunks, each deflated and written straight from the buffer, nothing held twice
        var.set_var_chunk_cache(size=0, nelems=0, preemption=1.0)
        chunks = var.chunking()
        self.var = var
        self.rows = n_time if chunks == "contiguous" else int(chunks[0])
        self.buf = np.empty((self.rows,) + tuple(var.shape[1:]), dtype=var.dtype)
        self.start, self.fill = 0, 0  # band start (global row), rows buffered

    def put(self, values: np.ndarray) -> None:
        i = 0
        while i < len(values):
            n = min(self.rows - self.fill, len(values) - i)
            self.buf[self.fill:self.fill + n] = values[i:i + n]
            self.fill, i = self.fill + n, i + n
            if self.fill == self.rows:
                self.flush()

    def flush(self) -> None:
        if self.fill:
            self.var[self.start:self.start + self.fill] = self.buf[:self.fill]
        self.start, self.fill = self.start + self.fill, 0


class SeriesWriter:
    """Writes a (time, user) dataset of `n_time` epochs slice by slice (module doc). Slices
    come in time order: `write(first_slice)`, `write(next)`, ..., then `finish()` (the
    temporary path) or `abort()`."""

    def __init__(self, final_path: Path, time_values: np.ndarray):
        self.final_path = Path(final_path)
        self.final_path.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(prefix=f".{self.final_path.name}.", suffix=".partial",
                                   dir=self.final_path.parent)
        os.close(fd)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # a plain open's permissions, as lunanav.core.atomic
        self.path = Path(tmp)
        self.time_values = time_values
        self.nc = None
        self.bands: dict[str, _Band] = {}
        self.rows_written = 0

    def _create(self, chunk: xr.Dataset) -> None:
        """The whole-length file from the first slice: xarray writes the coordinates (the
        full time axis) and the global attributes, and the first slice as `write_netcdf`
        writes it to a probe file; each data variable is created from the probe's (dtype,
        filters, `_FillValue`, attributes with xarray's `coordinates`) at the full length,
        with netCDF-C's default chunks as xarray's whole-dataset write gets them."""
        out, encoding = netcdf_ready(chunk)
        coords = {name: (c.dims, self.time_values if name == "time" else c.values, c.attrs)
                  for name, c in out.coords.items()}
        xr.Dataset(coords=coords, attrs=out.attrs).to_netcdf(self.path, engine="netcdf4")
        probe = self.path.with_suffix(".probe")
        try:
            out.to_netcdf(probe, engine="netcdf4", encoding=encoding)
            self.nc = netCDF4.Dataset(self.path, "a")
            with netCDF4.Dataset(probe) as p:
                if "coordinates" in self.nc.ncattrs() and "coordinates" not in p.ncattrs():
                    self.nc.delncattr("coordinates")  # xarray's list of unused coordinates
                for name in out.data_vars:
                    self._variable(p[name])
        finally:
            probe.unlink(missing_ok=True)
        # closed and opened again before any value is stored: netCDF-C creates the new
        # variables' HDF5 datasets lazily and does not apply their chunk-cache setting then,
        # so in the creating session every chunk stayed in memory uncompressed until close
        # (the whole series deflated there, serially, after the stream: measured 18 s CPU of
        # a 66 s 100-user day, and its memory); reopened, each band is deflated as it fills
        self.nc.close()
        self.nc = netCDF4.Dataset(self.path, "a")
        n_time = len(self.time_values)
        self.bands = {name: _Band(self.nc[name], n_time) for name in out.data_vars}

    def _variable(self, probe) -> None:
        """`probe` (a variable of the first slice's file) created at the full length."""
        attrs = {k: probe.getncattr(k) for k in probe.ncattrs()}
        f = probe.filters()
        var = self.nc.createVariable(probe.name, probe.datatype, probe.dimensions,
                                     zlib=f["zlib"], complevel=f["complevel"],
                                     shuffle=f["shuffle"], fletcher32=f["fletcher32"],
                                     fill_value=attrs.pop("_FillValue", None))
        var.setncatts(attrs)

    def write(self, chunk: xr.Dataset) -> None:
        """Append the next slice (a dataset of `chunk.sizes['time']` epochs)."""
        if self.nc is None:
            self._create(chunk)
        out, _ = netcdf_ready(chunk)
        for name, band in self.bands.items():
            band.put(out[name].values)
        self.rows_written += chunk.sizes["time"]

    def finish(self) -> Path:
        """Flush and close; the complete file at its temporary path."""
        if self.rows_written != len(self.time_values):
            raise LunanavError(f"series file: {self.rows_written} of "
                               f"{len(self.time_values)} epochs written")
        for band in self.bands.values():
            band.flush()
        self.nc.close()
        self.nc = None
        return self.path

    def abort(self) -> None:
        """Close and remove the temporary file (nothing is left under any name)."""
        try:
            if self.nc is not None:
                self.nc.close()
        finally:
            self.nc = None
            self.path.unlink(missing_ok=True)


class WriterThread:
    """Runs jobs (the slices' writes) in order on ONE background thread, the only thread that
    calls netCDF while it runs (netCDF-C is not thread-safe; netCDF4-python releases the GIL
    in nc_put_vara, so a band's deflate overlaps the caller's next chunk of compute).

    `submit(fn, *args)` queues fn(*args) and returns at once unless `depth` jobs are waiting
    (then it waits: at most `depth` slices held besides the one being written). `close()`
    waits for the queue to drain and re-raises the first exception of a job (later jobs are
    skipped after one fails); `submit` re-raises it too. `inline=True` runs every job at
    once in the caller's thread (a 1-thread run stays an honest 1-core run)."""

    def __init__(self, inline: bool = False, depth: int = 2):
        self.inline = inline
        self.error: BaseException | None = None
        self._queue: queue.Queue = queue.Queue(maxsize=max(1, depth))
        self._thread = None
        if not inline:
            self._thread = threading.Thread(target=self._loop, name="lunanav-series-writer",
                                            daemon=True)
            self._thread.start()

    def _loop(self) -> None:
        while True:
            job = self._queue.get()
            if job is None:
                return
            if self.error is None:
                try:
                    job[0](*job[1])
                except BaseException as exc:  # handed to the caller by submit/close
                    self.error = exc

    def _raise(self) -> None:
        if self.error is not None:
            raise self.error

    def submit(self, fn, *args) -> None:
        self._raise()
        if self.inline:
            fn(*args)
        else:
            self._queue.put((fn, args))

    def close(self) -> None:
        """Wait until every queued job has run (or was skipped after an error); re-raise."""
        if self._thread is not None:
            self._queue.put(None)
            self._thread.join()
            self._thread = None
        self._raise()


def open_series(path: Path) -> xr.Dataset:
    """A lunanav NetCDF file opened lazily (dask, the file's own chunks), boolean flags
    restored (lazily) as `lunanav.results.datasets.read_netcdf` restores them."""
    return _restore_flags(xr.open_dataset(path, engine="netcdf4", chunks={}))


def _restore_flags(ds: xr.Dataset) -> xr.Dataset:
    for name, var in list(ds.variables.items()):
        if var.attrs.get("boolean") == 1:
            attrs = {k: v for k, v in var.attrs.items() if k not in ("boolean", "flag_values")}
            ds[name] = var.astype(bool)
            ds[name].attrs = attrs
    return ds


def move_into_place(tmp: Path, path: Path) -> None:
    """Move a finished temporary file to `path` atomically (the output folder is told, as for
    every file written through `lunanav.core.atomic`)."""
    with atomic_path(path) as target:
        os.replace(tmp, target)


#: a block of users read at a time holds at most about this much (all its variables)
BLOCK_BYTES = 128 * 1024 * 1024


def user_blocks(ds: xr.Dataset, key: str = "pos_3d_3sigma_m") -> list[slice]:
    """Slices of users to read a lazily opened (time, user) file by: the user extent of
    `key`'s chunks (each chunk inflated once), cut further so that a block holds at most
    BLOCK_BYTES of all variables (a chunk is then inflated once per piece); the whole
    dataset where it is in memory."""
    n = ds.sizes["user"]
    chunks = ds[key].chunks if key in ds else None
    if not chunks:
        return [slice(0, n)]
    per_user = sum(v.dtype.itemsize * v.size // max(1, v.sizes.get("user", 1))
                   for v in ds.data_vars.values())
    step = max(1, BLOCK_BYTES // max(1, per_user))
    edges = np.concatenate([[0], np.cumsum(chunks[1])])
    return [slice(int(c), int(min(c + step, b)))
            for a, b in zip(edges[:-1], edges[1:], strict=True) for c in range(a, b, step)]


def iter_user_blocks(ds: xr.Dataset, names: list[str] | None = None):
    """The dataset (its variables `names`, default all) one block of users at a time
    (`user_blocks`), each loaded into memory. A file opened by `open_series` is read block by
    block straight from the file (one array per variable, no dask pieces to join); a
    dataset in memory is one block."""
    sub = ds if names is None else ds[names]
    source = ds.encoding.get("source")
    blocks = user_blocks(ds)
    lazy = source is not None and any(v.chunks for v in sub.data_vars.values())
    if not lazy:
        yield from (sub.isel(user=sl) for sl in blocks)
        return
    # read with netCDF4 and no HDF5 chunk cache (64 MiB per variable by default: 0.8 GB held
    # over the block reads at 100 users x 24 h, measured); a block inflates each chunk once.
    # The stored values are the decoded ones: no scale/offset, the float _FillValue is NaN.
    with netCDF4.Dataset(source) as nc:
        nc.set_auto_maskandscale(False)
        for name in sub.data_vars:
            nc[name].set_var_chunk_cache(size=0, nelems=0, preemption=1.0)
        coords = sub.drop_vars(list(sub.data_vars))
        for sl in blocks:
            block = coords.isel(user=sl).load()
            for name, var in sub.data_vars.items():
                if var.dims[:2] == ("time", "user") and nc[name].dimensions[:2] == var.dims[:2]:
                    vals = nc[name][:, sl]
                else:  # any other layout: through xarray
                    vals = var.isel(user=sl).values
                block[name] = (var.dims, vals.astype(var.dtype, copy=False), var.attrs)
            yield block
            del block  # one block alive at a time (the caller drops its reference too)


def by_user_blocks(ds: xr.Dataset, fn) -> list:
    """fn(block dataset, loaded into memory) over `iter_user_blocks`, the row lists joined:
    the per-user statistics of a file too large to load (exactly those of the whole dataset
    where `fn` is per user)."""
    rows: list = []
    for block in iter_user_blocks(ds):
        rows += fn(block)
        del block  # before the next block is read
    return rows
