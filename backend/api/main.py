"""All routers under one ``/api`` router."""

from fastapi import APIRouter

from backend.api.responses import errors
from backend.api.routes import (
    ablations,
    artifacts,
    episodes,
    health,
    jobs,
    meta,
    registry,
    results,
    session,
    thumbnails,
    viewer,
)

api_router = APIRouter()
for module in (ablations, jobs, results, episodes, registry, artifacts, meta, thumbnails, viewer):
    # with LBW_API_TOKEN set, reads need the token too (backend.read_auth)
    api_router.include_router(module.router, responses=errors(401))
for module in (health, session):  # open: the liveness check and the sign-in
    api_router.include_router(module.router)
