"""The Dask clusters a sweep runs on, closed to everyone but the user who started the run.

- :func:`local_cluster`: the in-process cluster of ``lunanav trade`` (and
  :func:`lunanav.studies.sweeps.run_tasks` with ``scheduler="local"``). Scheduler, nannies and
  workers talk TLS (``tls://``) with mutual authentication, using a key and a self-signed
  certificate created in memory for this run only (``distributed.Security.temporary()``); they
  listen on 127.0.0.1 at ports the OS picks (port 0). A client without that certificate is
  refused at the TLS handshake, so another local account cannot connect and run code as this
  user (with plain ``tcp://`` it could). No HTTP server is started at all (distributed otherwise
  always starts one: the scheduler's on 8787, or on a random port with a warning when 8787 is
  taken, and one per worker), unless ``dashboard=True``, which starts the scheduler's dashboard
  on 127.0.0.1 at a random port.
- :func:`external_security`: the checks and TLS credentials for ``--scheduler ADDRESS``: a
  ``tls://`` address with a CA file and a client certificate (options, or the Dask
  configuration ``distributed.comm.tls.*`` as ``dask`` reads it), or a plain ``tcp://`` one
  only when ``insecure`` is given.

distributed is imported here and by :mod:`lunanav.studies.sweeps` only (the trade study's
runner), and only when a cluster is started or a scheduler's credentials are checked (the
functions below; `ClosedScheduler` and `ClosedWorker` are built on their first access): so
importing lunanav, this module or a study does not import it (0.2-0.3 s of start-up).
"""

from __future__ import annotations

import logging
import ssl
from dataclasses import dataclass
from pathlib import Path
from typing import TYPE_CHECKING

from lunanav.core.errors import LunanavError

if TYPE_CHECKING:
    from distributed import Security, SpecCluster

__all__ = ["ClusterError", "SchedulerAccess", "external_security", "local_cluster"]

log = logging.getLogger(__name__)


class ClusterError(LunanavError):
    """A scheduler address or TLS option that cannot be used (one line, exit code 2)."""


class _NoHTTP:
    """Mixin: keep the (empty) routing application other code may touch, but listen nowhere.

    distributed's Scheduler and Worker call ``start_http_server`` unconditionally; this stands
    in for it, so no HTTP port is opened (no dashboard, no /health, /metrics or /proxy)."""

    def start_http_server(self, routes, dashboard_address, default_port=0, ssl_options=None):
        from distributed.http.routing import RoutingApplication  # lazy: see the module doc

        self.http_application = RoutingApplication([])
        self.http_server = None


_CLOSED = {"ClosedScheduler": "A Scheduler without an HTTP server.",
           "ClosedWorker": "A Worker without an HTTP server (imported by name in the worker "
                           "processes)."}


def __getattr__(name: str):
    """`ClosedScheduler(_NoHTTP, Scheduler)`, `ClosedWorker(_NoHTTP, Worker)`: defined on their
    first access (importing distributed), then module attributes like any class, so that they
    pickle by name into the worker processes."""
    if name not in _CLOSED:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    from distributed import Scheduler, Worker  # lazy: see the module doc

    base = Scheduler if name == "ClosedScheduler" else Worker
    cls = type(name, (_NoHTTP, base), {"__doc__": _CLOSED[name], "__module__": __name__,
                                       "__qualname__": name})
    return globals().setdefault(name, cls)


def local_cluster(n_workers: int, processes: bool = True, dashboard: bool = False,
                  security: Security | None = None,
                  silence_logs: int = logging.ERROR) -> SpecCluster:
    """A started TLS cluster on 127.0.0.1: `n_workers` workers of one thread each (worker
    processes under nannies when `processes`, else threads of this process); credentials per
    run (`security`, default ``Security.temporary()``) in ``cluster.security``; no HTTP server
    unless `dashboard` (then the scheduler's, on 127.0.0.1 at a random port)."""
    from distributed import Nanny, Scheduler, Security, SpecCluster  # lazy: see the module doc
    from distributed.worker_memory import parse_memory_limit  # lazy, as above

    closed_scheduler, closed_worker = __getattr__("ClosedScheduler"), __getattr__("ClosedWorker")
    security = security or Security.temporary()
    host, protocol = "127.0.0.1", "tls://"
    scheduler = {
        "cls": Scheduler if dashboard else closed_scheduler,
        "options": {"host": host, "port": 0, "protocol": protocol, "security": security,
                    "dashboard": dashboard,
                    # with a dashboard: loopback only, a free port (never 8787 or ":0",
                    # which would listen on every interface)
                    "dashboard_address": f"{host}:0" if dashboard else None},
    }
    worker_options = {
        "host": host, "protocol": protocol, "security": security, "nthreads": 1,
        "dashboard": False, "dashboard_address": None, "silence_logs": silence_logs,
        "memory_limit": parse_memory_limit("auto", 1, n_workers, logger=log),
    }
    if processes:
        worker = {"cls": Nanny, "options": {**worker_options, "worker_class": closed_worker}}
    else:
        worker = {"cls": closed_worker, "options": worker_options}
    return SpecCluster(scheduler=scheduler, workers={i: worker for i in range(n_workers)},
                       worker=worker, security=security, silence_logs=silence_logs)


@dataclass(frozen=True)
class SchedulerAccess:
    """How to reach an existing scheduler: its address and the client's credentials."""

    address: str
    security: Security | None  # None: plain tcp (accepted with insecure only)
    insecure: bool = False


def _readable(option: str, path: str | Path) -> str:
    p = Path(path)
    try:
        with open(p, "rb") as fh:
            fh.read(1)
    except OSError as exc:
        raise ClusterError(f"{option} {p}: cannot read the file ({exc.strerror or exc})") from None
    return str(p)


def external_security(address: str, ca_file: str | Path | None = None,
                      cert: str | Path | None = None, key: str | Path | None = None,
                      insecure: bool = False) -> SchedulerAccess:
    """Check `address` and the TLS options for an existing cluster; return what the client
    needs. Raises ClusterError (one line: what is wrong, what to pass)."""
    proto, sep, rest = address.partition("://")
    if not sep:  # distributed reads "host:port" as tcp
        proto, rest = "tcp", address
    given = {"--tls-ca-file": ca_file, "--tls-cert": cert, "--tls-key": key}
    if not rest:
        raise ClusterError(f"--scheduler {address}: no host:port (allowed: local, serial, "
                           "tls://HOST:PORT, or tcp://HOST:PORT with --insecure)")
    if proto == "tcp":
        if not insecure:
            raise ClusterError(
                f"--scheduler {address}: a plain tcp:// scheduler is neither encrypted nor "
                "authenticated (whoever can reach it can run code as you); use a tls:// "
                "address with --tls-ca-file, --tls-cert and --tls-key, or pass --insecure "
                "to accept it")
        if any(v is not None for v in given.values()):
            raise ClusterError(f"--scheduler {address}: the --tls-* options need a tls:// "
                               "address")
        return SchedulerAccess(address, None, insecure=True)
    if proto == "inproc":  # a cluster inside this process: nobody else can reach it
        return SchedulerAccess(address, None)
    if proto != "tls":
        raise ClusterError(f"--scheduler {address}: protocol {proto}:// is not supported "
                           "(allowed: local, serial, tls://HOST:PORT, or tcp://HOST:PORT "
                           "with --insecure)")
    from distributed import Security  # lazy: see the module doc

    if any(v is not None for v in given.values()):
        if ca_file is None or cert is None:
            missing = " and ".join(o for o in ("--tls-ca-file", "--tls-cert") if given[o] is None)
            raise ClusterError(f"--scheduler {address}: {missing} missing (a Dask TLS "
                               "cluster needs the CA file and this client's certificate; "
                               "--tls-key unless the key is in the certificate file)")
        files = {o: _readable(o, v) for o, v in given.items() if v is not None}
        security = Security(require_encryption=True, tls_ca_file=files["--tls-ca-file"],
                            tls_client_cert=files["--tls-cert"],
                            tls_client_key=files.get("--tls-key"))
    else:  # the Dask configuration (distributed.comm.tls.*), as dask reads it
        security = Security(require_encryption=True)
        if not security.tls_ca_file or not security.tls_client_cert:
            raise ClusterError(
                f"--scheduler {address}: no TLS credentials; pass --tls-ca-file, --tls-cert "
                "and --tls-key (or set distributed.comm.tls.ca-file and "
                "distributed.comm.tls.client.cert/.key in a Dask config file)")
        for option, value in (("distributed.comm.tls.ca-file", security.tls_ca_file),
                              ("distributed.comm.tls.client.cert", security.tls_client_cert),
                              ("distributed.comm.tls.client.key", security.tls_client_key)):
            if value and "-----BEGIN" not in value:
                _readable(option, value)
    # load them once here, so a wrong file is one line now, not a traceback at connect time
    # (PEM text given inline in a Dask config is left to distributed)
    pem_inline = any(v and "-----BEGIN" in v for v in (
        security.tls_ca_file, security.tls_client_cert, security.tls_client_key))
    try:
        if pem_inline:
            return SchedulerAccess(address, security)
        ctx = ssl.create_default_context(ssl.Purpose.SERVER_AUTH, cafile=security.tls_ca_file)
        ctx.load_cert_chain(security.tls_client_cert, security.tls_client_key)
    except (ssl.SSLError, OSError, ValueError) as exc:
        raise ClusterError(f"--scheduler {address}: the TLS files do not load as a CA "
                           f"certificate and a client certificate/key pair ({exc})") from None
    return SchedulerAccess(address, security)
