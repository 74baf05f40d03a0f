"""All routers under one ``/api`` router."""

from fastapi import APIRouter

from backend.api.routes import ablations, artifacts, episodes, health, jobs, meta, results, thumbnails, viewer

api_router = APIRouter()
for module in (ablations, jobs, results, episodes, artifacts, health, meta, thumbnails, viewer):
    api_router.include_router(module.router)
