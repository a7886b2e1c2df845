"""``daq serve``: the REST API and live page on the run store (``service`` is imported lazily).

Same database resolution as every ``daq`` command: ``--db`` > ``$SILOLAB_DB`` > ./silolab.db.
Writes (POST /runs, exclusions) need ``$SILOLAB_TOKEN``; without it they are refused.
"""

from __future__ import annotations

import argparse
import logging
import os
import socket
import sys

from daq.cli.common import EXIT_OK, UsageError


def add_parsers(sub) -> None:
    """Add ``daq serve`` to the subcommands ``sub``."""
    p = sub.add_parser(
        "serve",
        help="serve the REST API (/docs) and the live page (/) on the run store",
        description="Serve ensembles, live fits, overload predictions, plots and a live page from the run "
                    "store that `daq run` writes. Writes need SILOLAB_TOKEN (Authorization: Bearer ...).",
    )
    p.add_argument("--host", default="127.0.0.1", help="address to listen on (default 127.0.0.1; 0.0.0.0 = all)")
    p.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    p.add_argument("--db", metavar="URL", help="SQLAlchemy URL (default $SILOLAB_DB or sqlite:///silolab.db)")
    p.add_argument("--read-only", action="store_true",
                   help="open the store read-only (SQLite mode=ro; automatic for a write-protected file): "
                        "every write is refused with 403")
    p.add_argument("--no-warm-up", action="store_true",
                   help="say ready at once instead of first computing what a live page asks first (the campaign, "
                        "the default fits and figures), which takes seconds on a large store")
    p.add_argument("--log-level", default="info", choices=["critical", "error", "warning", "info", "debug"],
                   help="server log level (default info)")
    p.set_defaults(handler=run)


def check_port_free(host: str, port: int) -> None:
    """Raise ``UsageError`` unless ``host:port`` can be listened on now (before any work is done).

    Binds the way uvicorn does (SO_REUSEADDR, so a port left in TIME_WAIT counts as free) and lets
    go at once.  Another program can still take the port in between; then uvicorn says so.
    """
    if not 0 < port < 65536:
        raise UsageError(f"--port {port} is outside 1..65535")
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM,
                                                             flags=socket.AI_PASSIVE)[0]
    except socket.gaierror as exc:
        raise UsageError(f"--host {host!r} is not an address of this machine ({exc.strerror})") from None
    with socket.socket(family, kind, proto) as probe:
        probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            probe.bind(address)
        except OSError as exc:
            raise UsageError(f"--port {port}: cannot listen on {host}:{port} ({exc.strerror}); "
                             f"choose another --port") from None


def run(args: argparse.Namespace) -> int:
    """Serve the API and the live page until Ctrl-C (``daq serve``)."""
    check_port_free(args.host, args.port)
    import uvicorn

    from daq.store import resolve_db_url
    from daq.store.engine import read_only_reason, redact_url, sqlite_path
    from daq.store.errors import StoreUrlError
    from service.main import create_app
    from service.settings import Settings

    url = resolve_db_url(args.db)
    path = sqlite_path(url)
    why = read_only_reason(path) if path is not None else None
    read_only = getattr(args, "read_only", False) or why is not None
    settings = Settings.from_env(db_url=url, read_only=read_only or None)
    try:
        app = create_app(settings)
    except StoreUrlError as exc:
        raise UsageError(f"--db: {exc}") from None
    print(f"daq serve: database {redact_url(settings.db_url)}" + (" (read-only)" if settings.read_only else ""),
          file=sys.stderr)
    damage = app.state.store_check.damage
    if damage:
        print(f"daq serve: warning: the store is damaged (quick_check: {damage}); it is served, every reply says so "
              "(X-Store-Warning) and every write is refused. Back it up, then rebuild it with `daq recover`",
              file=sys.stderr)
    if not getattr(args, "no_warm_up", False):
        warm_up(app)  # before the ready line: the live page's first GETs are then cache hits
    print(f"daq serve: live page http://{args.host}:{args.port}/   API docs http://{args.host}:{args.port}/docs",
          file=sys.stderr)
    if settings.read_only:
        said = f" ({why})" if why else ""
        print(f"daq serve: the store is read-only{said}; every write is refused (403)", file=sys.stderr)
    elif not os.environ.get("SILOLAB_TOKEN"):
        print("daq serve: writes are disabled; set SILOLAB_TOKEN=<secret> to accept POST /runs and exclusions",
              file=sys.stderr)
    # Open /events streams (live pages) never end by themselves; give them 3 s on Ctrl-C, then close.
    config = uvicorn.Config(app, host=args.host, port=args.port, log_level=args.log_level,
                            timeout_graceful_shutdown=3)
    logging.getLogger("uvicorn.error").addFilter(_ForcedStop())  # after Config: it configures the loggers
    try:
        uvicorn.Server(config).run()
    except KeyboardInterrupt:  # uvicorn re-raises the Ctrl-C it handled once it has stopped (so does uvicorn.run)
        pass
    return EXIT_OK


WARM_UP_PATHS = ("/campaign", "/fits")  # then the live page's own: /fits and its figures at the suggested density


def warm_up(app) -> float:
    """GET, in process, what a live page asks first, so that those replies are cached when ``daq serve``
    says it is ready; return the seconds it took.

    The requests go through the app itself (httpx's ASGI transport: the same routes, middleware and
    cache as a client's), so the cache keys are exactly those of a browser's later GETs: ``/campaign``,
    ``/fits``, and, at the density the campaign suggests, ``/fits?density_g_cm3=...`` and the page's two
    figures.  The store watcher is not started (no lifespan), so nothing here bumps the generation.
    A failure only costs the warm-up: the server starts all the same, and computes on the first request.
    """
    import asyncio
    import time

    t0 = time.perf_counter()
    token = os.environ.get("SILOLAB_TOKEN")
    headers = {"Authorization": f"Bearer {token}"} if token else {}

    async def get_all() -> None:
        import httpx

        transport = httpx.ASGITransport(app=app)
        async with httpx.AsyncClient(transport=transport, base_url="http://warm-up", headers=headers,
                                     timeout=None) as client:
            replies = [await client.get(path) for path in WARM_UP_PATHS]
            campaign = replies[0].json() if replies[0].status_code == 200 else {}
            density = campaign.get("suggested_density_g_cm3")
            if density is not None:
                q = f"density_g_cm3={density}"
                for path in (f"/fits?{q}", f"/plots/ensemble.svg?{q}", f"/plots/overload.svg?{q}"):
                    await client.get(path)

    try:
        asyncio.run(get_all())
    except Exception:  # noqa: BLE001 - a warm-up must never stop the server
        logging.getLogger(__name__).debug("warm-up failed", exc_info=True)
    return time.perf_counter() - t0


class _ForcedStop(logging.Filter):
    """A second Ctrl-C makes uvicorn quit at once, skipping the app's shutdown; the app's lifespan is
    then cancelled, which Starlette reports as a failed shutdown with a CancelledError traceback.
    Say what happened in one line instead."""

    def filter(self, record: logging.LogRecord) -> bool:
        text = record.getMessage().rstrip()
        if text.startswith("Traceback") and text.endswith("CancelledError"):
            record.msg, record.args = "forced to stop (a second Ctrl-C): the shutdown was cut short", ()
            record.levelno, record.levelname = logging.WARNING, "WARNING"
        return True
