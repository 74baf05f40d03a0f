"""The app factory: the API under ``/api``, the workers started and stopped with the app, and
the dashboard (``web/``) at ``/`` when it has an ``index.html``.

``uvicorn --factory backend.main:create_app`` or ``lbw serve``.
"""

from __future__ import annotations

import gc
import logging
import socket
from collections.abc import AsyncIterator
from contextlib import asynccontextmanager
from pathlib import Path
from typing import Any

from fastapi import FastAPI, Request, status
from fastapi.encoders import jsonable_encoder
from fastapi.exceptions import RequestValidationError
from fastapi.responses import JSONResponse
from fastapi.staticfiles import StaticFiles
from fastapi_offline import FastAPIOffline
from sqlalchemy import Engine
from starlette.concurrency import run_in_threadpool

import lbw
from backend.api.main import api_router
from backend.api.responses import errors
from backend.body_limit import BodyLimit
from backend.core.config import Settings, get_settings
from backend.db import init_db, make_engine
from backend.errors import Conflict, ExecutorError, InvalidRequest, NotFound
from backend.read_auth import ReadAuth
from backend.read_cache import ReadCache, sqlite_file
from backend.trusted_hosts import TrustedHosts
from backend.worker import WorkerPool

log = logging.getLogger(__name__)

WEB_DIR = Path(__file__).resolve().parent.parent / "web"


def create_app(
    settings: Settings | None = None, *, engine: Engine | None = None, workers: bool = True
) -> FastAPI:
    """The service. ``engine`` replaces the one built from the settings (tests pass in-memory
    SQLite); ``workers=False`` or ``settings.workers == 0`` runs the API alone."""
    settings = settings or get_settings()

    @asynccontextmanager
    async def lifespan(app: FastAPI) -> AsyncIterator[None]:
        db = engine if engine is not None else make_engine(settings.database_url)
        init_db(db)
        try:
            settings.logs_dir.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise RuntimeError(f"cannot make the job log folder {settings.logs_dir}: {exc}") from None
        app.state.settings, app.state.engine, app.state.pool = settings, db, None
        if workers and settings.workers > 0:
            app.state.pool = WorkerPool(settings)
            app.state.pool.start()
        # What startup loaded (torch, pydantic schemas, SQLAlchemy mappers: ~300k objects) lives
        # as long as the process; a full collection walks it all (~110 ms here), which would stall
        # every request in flight. Freezing moves it out of the collector's generations.
        gc.collect()
        gc.freeze()
        log.info(
            "LbW Lab service: %s, %s executor, %s workers",
            settings.database_url,
            settings.executor,
            settings.workers if app.state.pool else 0,
        )
        try:
            yield
        finally:
            gc.unfreeze()  # an app made again in this process (tests) starts from a clean slate
            if app.state.pool is not None:
                await run_in_threadpool(app.state.pool.stop)
            if engine is None:
                db.dispose()

    # FastAPI's /docs page loads Swagger UI from a CDN; this subclass serves it from the package,
    # so the page works on a machine without internet
    app = FastAPIOffline(
        title="LbW Lab",
        version=lbw.__version__,
        lifespan=lifespan,
        description="Learning by Watching ablations as jobs: collect, train, bench; results and episodes.",
        responses=errors(400),  # any route, for a Host the service does not answer to
    )
    app.include_router(api_router, prefix="/api")
    _add_error_handlers(app)
    # the last added runs first: the Host check, then the token, then the read cache, so a kept
    # answer never reaches a request that either would refuse
    app.add_middleware(BodyLimit, max_bytes=settings.max_body_bytes)
    if engine is None:  # tests that pass an in-memory engine read uncached
        app.add_middleware(ReadCache, database=sqlite_file(settings.database_url))
    if (token := settings.token()) is not None:
        app.add_middleware(ReadAuth, token=token)
    if settings.trusted_hosts is not None:  # lbw serve always sets them (Settings.served_hosts)
        app.add_middleware(TrustedHosts, allowed=settings.trusted_hosts)
    if (WEB_DIR / "index.html").is_file():
        app.mount("/", StaticFiles(directory=WEB_DIR, html=True), name="web")
    return app


def _field(loc: tuple | list) -> str:
    return ".".join(str(p) for p in loc if p not in ("body", "query", "path"))


def _add_error_handlers(app: FastAPI) -> None:
    @app.exception_handler(RequestValidationError)
    async def _invalid(_: Request, exc: RequestValidationError) -> JSONResponse:
        errors = exc.errors()
        message = "; ".join(f"{_field(e['loc']) or 'body'}: {e['msg']}" for e in errors)
        body = {"detail": jsonable_encoder(errors, exclude={"ctx", "url", "input"}), "message": message}
        return JSONResponse(body, status_code=status.HTTP_422_UNPROCESSABLE_CONTENT)

    @app.exception_handler(InvalidRequest)
    async def _invalid_field(_: Request, exc: InvalidRequest) -> JSONResponse:
        detail = [{"loc": ["query", exc.field], "msg": exc.message, "type": "value_error"}]
        return JSONResponse({"detail": detail, "message": str(exc)}, status_code=422)

    @app.exception_handler(NotFound)
    async def _not_found(_: Request, exc: NotFound) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_404_NOT_FOUND)

    @app.exception_handler(Conflict)
    async def _conflict(_: Request, exc: Conflict) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_409_CONFLICT)

    @app.exception_handler(ExecutorError)
    async def _executor(_: Request, exc: ExecutorError) -> JSONResponse:
        return JSONResponse({"detail": str(exc)}, status_code=status.HTTP_503_SERVICE_UNAVAILABLE)


def _bind_problem(host: str, port: int) -> str | None:
    """Why a listening socket could not take ``host:port`` now (``None``: it could). The probe
    sets SO_REUSEADDR as uvicorn does, so only a live listener counts as taken."""
    try:
        family, kind, proto, _, address = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0]
    except socket.gaierror as exc:
        return f"cannot resolve host {host!r} ({exc.strerror}); give an address with --host or LBW_HOST"
    try:
        with socket.socket(family, kind, proto) as probe:
            probe.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            probe.bind(address)
    except OSError as exc:
        return (
            f"cannot listen on {host}:{port} ({exc.strerror}; another lbw serve?); "
            "pick another port with --port or LBW_PORT"
        )
    return None


def serve(
    host: str | None = None,
    port: int | None = None,
    workers: int | None = None,
    access_log: bool | None = None,
    insecure: bool | None = None,
) -> None:
    """Run the API, the workers and the dashboard until interrupted (``lbw serve``)."""
    import uvicorn

    logging.basicConfig(level=logging.INFO, format="%(asctime)s %(levelname)s %(name)s: %(message)s")
    given = {"host": host, "port": port, "workers": workers, "access_log": access_log, "insecure": insecure}
    update: dict[str, Any] = {k: v for k, v in given.items() if v is not None}
    settings = Settings(**update) if update else get_settings()
    if not settings.loopback() and settings.token() is None and not settings.insecure:
        raise SystemExit(
            f"error: --host {settings.host} lets other machines reach the service, and LBW_API_TOKEN is "
            "not set: set it (the routes that change anything then need it) or pass --insecure"
        )
    settings = settings.model_copy(update={"trusted_hosts": settings.served_hosts()})
    if problem := _bind_problem(settings.host, settings.port):  # before workers start on the database
        raise SystemExit(f"error: {problem}")
    log.info("dashboard and API at http://%s:%s (OpenAPI at /docs)", settings.host, settings.port)
    uvicorn.run(
        create_app(settings),
        host=settings.host,
        port=settings.port,
        log_level="info",
        access_log=settings.access_log,
        timeout_graceful_shutdown=settings.shutdown_grace_s,
    )
