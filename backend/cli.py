"""``lbw serve``: the service's command, registered with the ``lbw`` CLI through the
``lbw.commands`` entry-point group (pyproject.toml), so that ``lbw`` imports nothing from
``backend`` (the layering in docs/design: sim -> ... -> pipeline -> backend)."""

from __future__ import annotations

from typing import Annotated

import typer


def serve_cmd(
    host: Annotated[str | None, typer.Option(help="Address to bind (default 127.0.0.1, LBW_HOST)")] = None,
    port: Annotated[int | None, typer.Option(help="Port (default 8000, LBW_PORT)")] = None,
    workers: Annotated[
        int | None, typer.Option(help="Jobs run at once (default: the number of cores, LBW_WORKERS)")
    ] = None,
    access_log: Annotated[
        bool | None,
        typer.Option("--access-log/--no-access-log", help="Log every request (default off, LBW_ACCESS_LOG)"),
    ] = None,
    insecure: Annotated[
        bool,
        typer.Option(
            "--insecure",
            help="Bind a non-loopback --host without LBW_API_TOKEN (anyone who reaches it may use it)",
        ),
    ] = False,
) -> None:
    """The service: REST API (OpenAPI at /docs), job workers and the dashboard, until Ctrl-C."""
    if workers is not None and workers < 0:
        typer.echo("error: --workers must be >= 0", err=True)
        raise typer.Exit(2)
    # the service (FastAPI, SQLModel, workers) is loaded only when the command runs
    from backend.main import serve

    serve(host=host, port=port, workers=workers, access_log=access_log, insecure=insecure or None)
