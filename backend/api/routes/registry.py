"""``/api/models`` and ``/api/datasets``: the trained models and collected datasets, with what
their ``meta.json`` says (metrics, history, estimation quality) and what links them (a model's
data and bench results, a dataset's models).

The lists read the database alone (what the table shows is recorded in each row's ``summary``
when its step finishes; ``crud.model_facts``, ``crud.dataset_facts``); one artifact's page reads
its ``meta.json`` through a cache kept per file modification time. A missing or unreadable file
is no error: the answer holds what the database has and ``meta_error`` says why the rest is not
there.
"""

from __future__ import annotations

from pathlib import Path
from typing import Annotated, Any, TypeVar

from fastapi import APIRouter, Query, Response
from fastapi.responses import FileResponse
from pydantic import ValidationError
from sqlmodel import Session, SQLModel, col

from backend import crud, thumbnails
from backend.api.deps import (
    SQL_INT_MAX,
    IdPath,
    IdQuery,
    Limit,
    Offset,
    SessionDep,
    SettingsDep,
    json_response,
)
from backend.api.responses import errors
from backend.api.routes.episodes import recording_url
from backend.db import get_row
from backend.errors import NotFound
from backend.models import (
    CodeVersion,
    Dataset,
    DatasetCounts,
    DatasetPublic,
    DatasetRef,
    DatasetsPublic,
    DatasetSummary,
    EpochMetrics,
    EstimationQuality,
    Model,
    ModelPublic,
    ModelsPublic,
    Refurbishment,
    ValidationMetrics,
)
from lbw.train.bc import Variant

router = APIRouter()
META = crud.MetaCache()
"""The ``meta.json`` files read so far, by path (this process's)."""
DRIVE_RECORDING = "drive.rrd"
"""``lbw collect --record`` writes the drive's first minute here, in the dataset's folder."""
MODEL_FILE = "model.pt"

BudgetQuery = Annotated[
    float | None, Query(ge=0, le=1440, description="[min] the budget: the minutes of collected data")
]
SeedQuery = Annotated[int | None, Query(ge=-SQL_INT_MAX, le=SQL_INT_MAX)]
M = TypeVar("M", bound=SQLModel)


# --- models -----------------------------------------------------------------------------------


@router.get("/models", tags=["models"], response_model=ModelsPublic, responses=errors(404))
def list_models(
    session: SessionDep,
    variant: Variant | None = None,
    budget: BudgetQuery = None,
    seed: SeedQuery = None,
    dataset: Annotated[
        str | None,
        Query(min_length=1, max_length=200, description="a dataset's key: the models trained on it"),
    ] = None,
    ablation: IdQuery = None,
    limit: Limit = 200,
    offset: Offset = 0,
) -> Response:
    """The trained models, oldest first, from the database alone: variant, budget, training seed,
    the data it was trained on (``dataset``: its key and ``/api/datasets`` id), size, epochs,
    speed and validation L1 / ADE / FDE. ``ablation``: the models of that ablation's steps (404
    for an unknown one)."""
    f = crud.ModelFilter(variant=variant, budget=budget, seed=seed, dataset=dataset, ablation=ablation)
    return json_response(crud.list_models(session, f, limit=limit, offset=offset))


@router.get("/models/{model_id}", tags=["models"], responses=errors(404))
def get_model(model_id: IdPath, session: SessionDep, settings: SettingsDep) -> ModelPublic:
    """One model: its row, its ``meta.json`` (training config, network, validation metrics overall
    and per command, history per epoch, loss curve) and the bench results that drove it."""
    row = get_row(session, Model, model_id, "model")
    summary = crud.model_summaries(session, [col(Model.id) == model_id])[0]
    folder = _folder(settings.runs_dir, "models", row.key, row.path)
    meta, error = META.read(folder)
    problems = [error] if error else []
    fields = _model_meta(session, meta, problems) if meta is not None else {}
    return ModelPublic.model_validate(
        {
            **summary.model_dump(),
            **fields,
            "path": row.path,
            "meta_url": recording_url(settings.runs_dir, _file(folder, crud.META_FILE)),
            "checkpoint_url": recording_url(settings.runs_dir, _file(folder, MODEL_FILE)),
            "benches": crud.benches_of_model(session, row),
            "meta_error": "; ".join(problems) or None,
        }
    )


def _model_meta(session: Session, meta: dict[str, Any], problems: list[str]) -> dict[str, Any]:
    """The fields of a model's answer that its ``meta.json`` gives, typed; what has another shape
    is left out and named in ``problems``."""
    facts = crud.model_facts({}, [], meta)
    datasets = crud.dataset_refs(session)
    validation = meta.get("val")
    if isinstance(validation, dict) and isinstance(validation.get("l1_per_command"), dict):
        by_name = {crud.COMMAND_NAMES.get(str(k), str(k)): v for k, v in validation["l1_per_command"].items()}
        validation = {**validation, "l1_per_command": by_name}
    out: dict[str, Any] = {
        "config": _object(meta, "config", problems),
        "network": _object(meta, "model_config", problems),
        "validation": _lenient(ValidationMetrics, validation, "val", problems),
        "train_samples_by_source": _counts(meta.get("train_samples_by_source")),
        "history": _rows(EpochMetrics, meta.get("history"), "history", problems),
        "loss_curve": _curve(meta.get("loss_curve"), problems),
        "refurbishment": _lenient(Refurbishment, meta.get("refurbish"), "refurbish", problems),
        "code": _lenient(CodeVersion, meta.get("code"), "code", problems),
        "samples_per_epoch": crud.as_int(meta.get("samples_per_epoch")),
        "steps": crud.as_int(meta.get("steps")),
        "device": crud.as_str(meta.get("device")),
        "train_samples": crud.as_int(meta.get("train_samples")),
        "epochs": crud.as_int(meta.get("epochs")),
        "samples_per_s": crud.as_number(meta.get("samples_per_s")),
        "wall_s": crud.as_number(meta.get("wall_s")),
        "val_l1": crud.as_number(crud.section(meta, "val").get("l1")),
        **{
            k: facts[k]
            for k in ("parameters", "val_ade", "val_fde", "init_key", "town")
            if facts.get(k) is not None
        },
    }
    if facts.get("init_key") is not None:
        out["fine_tuned"] = True
    for name, key in (("dataset", facts.get("dataset_key")), ("val_dataset", facts.get("val_dataset_key"))):
        if key is not None:
            out[name] = datasets.get(key) or DatasetRef(key=key)
    return {k: v for k, v in out.items() if v is not None}


# --- datasets ---------------------------------------------------------------------------------


@router.get("/datasets", tags=["datasets"], response_model=DatasetsPublic, responses=errors(404))
def list_datasets(
    session: SessionDep,
    town: Annotated[str | None, Query(min_length=1, max_length=200)] = None,
    minutes: BudgetQuery = None,
    seed: SeedQuery = None,
    ablation: IdQuery = None,
    limit: Limit = 200,
    offset: Offset = 0,
) -> Response:
    """The collected datasets, oldest first, from the database alone: the drive (town, minutes,
    data seed, traffic), the counts (ego, LbW, LbW per ego, watched tracks), the estimation
    quality against the simulator's truth, and how many models were trained on each.
    ``ablation``: the datasets of that ablation's steps (404 for an unknown one)."""
    f = crud.DatasetFilter(town=town, minutes=minutes, seed=seed, ablation=ablation)
    return json_response(crud.list_datasets(session, f, limit=limit, offset=offset))


@router.get("/datasets/{dataset_id}", tags=["datasets"], responses=errors(404))
def get_dataset(dataset_id: IdPath, session: SessionDep, settings: SettingsDep) -> DatasetPublic:
    """One dataset: its row, its ``meta.json`` (counts, dropped samples by reason, estimation
    quality, braking causes, config), the drive's recording when there is one, and the models
    trained on it."""
    row = get_row(session, Dataset, dataset_id, "dataset")
    summary = crud.dataset_summaries(session, [col(Dataset.id) == dataset_id])[0]
    folder = _folder(settings.runs_dir, "datasets", row.key, row.path)
    meta, error = META.read(folder)
    problems = [error] if error else []
    fields = _dataset_meta(meta, problems) if meta is not None else {}
    return DatasetPublic.model_validate(
        {
            **summary.model_dump(),
            **fields,
            "path": row.path,
            "meta_url": recording_url(settings.runs_dir, _file(folder, crud.META_FILE)),
            "recording_url": recording_url(settings.runs_dir, _file(folder, DRIVE_RECORDING)),
            "figure_url": f"/api/datasets/{dataset_id}/figure.png" if _has_figure(folder, summary) else None,
            "models": crud.models_trained_on(session, row.key),
            "meta_error": "; ".join(problems) or None,
        }
    )


@router.get(
    "/datasets/{dataset_id}/figure.png",
    tags=["datasets"],
    response_class=FileResponse,
    responses=errors(404),
)
def dataset_figure(dataset_id: IdPath, session: SessionDep, settings: SettingsDep) -> FileResponse:
    """The paper's Fig. 2 for a frame of the dataset: the ego's LiDAR and detections, its BEV
    with the visibility map and waypoints, a watched car's estimated BEV with its waypoints (from
    the stored drive alone; made on first request, then cached). 404 when the dataset's files
    are gone or its drive watched no car."""
    from lbw.data.store import DATA_FILE, DatasetError

    row = get_row(session, Dataset, dataset_id, "dataset")
    folder = _folder(settings.runs_dir, "datasets", row.key, row.path)
    if not (folder / DATA_FILE).is_file():
        raise NotFound("data of dataset", dataset_id)
    try:
        path = thumbnails.dataset_figure(settings.runs_dir, folder)
    except (DatasetError, ValueError, KeyError) as exc:
        raise NotFound("figure of dataset", dataset_id, str(exc)) from None
    return FileResponse(path, media_type="image/png", headers={"Cache-Control": "max-age=3600"})


def _dataset_meta(meta: dict[str, Any], problems: list[str]) -> dict[str, Any]:
    facts = crud.dataset_facts({}, meta)
    dropped = _counts(meta.get("dropped"))
    wall = crud.numbers_of(meta.get("wall_s"))
    causes: dict[str, float] = {}
    for name, value in crud.section(meta, "causes").items():
        if crud.as_number(value) is not None:
            causes[name] = value
        elif isinstance(value, dict) and name != "config":  # e.g. the true causes by kind
            causes |= {f"{name}.{k}": v for k, v in crud.numbers_of(value).items()}
    out: dict[str, Any] = {
        "counts": _lenient(DatasetCounts, meta.get("counts"), "counts", problems),
        "estimation": _lenient(EstimationQuality, meta.get("estimation"), "estimation", problems),
        "dropped": dropped,
        "dropped_total": sum(dropped.values()) if isinstance(meta.get("dropped"), dict) else None,
        "causes": causes,
        "wall_s_by_stage": wall,
        "wall_s": wall.get("total"),
        "bytes": crud.as_int(meta.get("data_bytes")),
        "config": _object(meta, "config", problems),
        "code": _lenient(CodeVersion, meta.get("code"), "code", problems),
        **{k: facts[k] for k in ("town", "minutes", "seed", "traffic") if facts.get(k) is not None},
    }
    return {k: v for k, v in out.items() if v is not None}


# --- reading meta.json ------------------------------------------------------------------------


def _folder(runs_dir: Path, kind: str, key: str, path: str | None) -> Path:
    """An artifact's folder: ``runs/<kind>/<key>`` (where the pipeline puts it), or the path its
    row recorded when only that one has a ``meta.json``."""
    canonical = runs_dir / kind / key
    if path and not (canonical / crud.META_FILE).is_file() and (Path(path) / crud.META_FILE).is_file():
        return Path(path)
    return canonical


def _has_figure(folder: Path, summary: DatasetSummary) -> bool:
    """Its data file is there and it watched a car (what the figure draws)."""
    from lbw.data.store import DATA_FILE

    return (folder / DATA_FILE).is_file() and summary.counts.lbw_samples != 0


def _file(folder: Path, name: str) -> str | None:
    return str(folder / name) if (folder / name).is_file() else None


def _clean(value: Any) -> Any:
    """Non-finite numbers (``NaN`` where a collection had no LbW samples) as ``None``."""
    if isinstance(value, float):
        return value if crud.as_number(value) is not None else None
    if isinstance(value, dict):
        return {k: _clean(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_clean(v) for v in value]
    return value


def _lenient(cls: type[M], data: Any, section: str, problems: list[str]) -> M | None:
    """``data`` as ``cls`` without the fields of another shape (named in ``problems``)."""
    if data is None:
        return None
    if not isinstance(data, dict):
        problems.append(f"{section} is not an object")
        return None
    data = _clean(data)
    try:
        return cls.model_validate(data)
    except ValidationError as exc:
        bad = sorted({str(e["loc"][0]) for e in exc.errors() if e["loc"]})
        problems.append(f"{section}: {', '.join(bad) or 'a field'} of another shape")
    try:
        return cls.model_validate({k: v for k, v in data.items() if k not in bad})
    except ValidationError:
        return None


def _rows(cls: type[M], data: Any, section: str, problems: list[str]) -> list[M] | None:
    if data is None:
        return None
    if not isinstance(data, list):
        problems.append(f"{section} is not a list")
        return None
    rows, skipped = [], 0
    for item in data:
        try:
            rows.append(cls.model_validate(_clean(item)))
        except ValidationError:
            skipped += 1
    if skipped:
        problems.append(f"{section}: {skipped} of {len(data)} rows of another shape left out")
    return rows


def _curve(data: Any, problems: list[str]) -> list[float] | None:
    if data is None:
        return None
    if not isinstance(data, list) or any(crud.as_number(v) is None for v in data):
        problems.append("loss_curve is not a list of numbers")
        return None
    return [float(v) for v in data]


def _counts(data: Any) -> dict[str, int]:
    return {k: v for k, v in crud.numbers_of(data).items() if isinstance(v, int)}


def _object(meta: dict[str, Any], name: str, problems: list[str]) -> dict[str, Any] | None:
    value = meta.get(name)
    if value is not None and not isinstance(value, dict):
        problems.append(f"{name} is not an object")
        return None
    return _clean(value)
