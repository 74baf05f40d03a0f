"""``/api/models`` and ``/api/datasets``: the rows the workers record when a collect or train step
finishes, filtered and paginated, each linked to its data, its models and its bench results, with
what its ``meta.json`` says; a missing or damaged file answers with the database's part and a
``meta_error``, never a 500; the lists read no file and are kept by the read cache."""

from __future__ import annotations

import json
import time
from pathlib import Path

import pytest
from fastapi.testclient import TestClient
from sqlmodel import Session, col, select
from tiny_spec import TINY

from backend import crud, queue
from backend.api.responses import ErrorMessage
from backend.core.config import Settings
from backend.db import make_engine, write_session
from backend.main import create_app
from backend.models import BenchResult, Dataset, Job, JobKind, Model
from backend.synthetic import dataset_meta, model_meta, seed_scale, write_meta

SPEC = {**TINY, "variants": ["ego", "lbw"], "seeds": [0, 1], "validate_models": True}
"""Two collections (the data and the validation drive), four models, their benches."""


@pytest.fixture
def runs(tmp_path):
    return tmp_path / "runs"


@pytest.fixture
def engine():
    return make_engine("sqlite://")


@pytest.fixture
def client(engine, runs):
    with TestClient(create_app(Settings(runs_dir=runs, workers=0), engine=engine)) as c:
        yield c


def _data_keys(session: Session, job: Job) -> tuple[str, str | None]:
    """The keys of a train job's data and validation data: the collect steps it waits for."""
    deps = [session.get(Job, d) for d in queue.deps_of(session, [job.id])[job.id]]
    data = next(d.key for d in deps if d.params == job.params["data"])
    return data, next((d.key for d in deps if d.kind == JobKind.COLLECT and d.key != data), None)


def _result(session: Session, job: Job, runs: Path) -> dict:
    """What the pipeline returns for the job's step, with its files written under ``runs``."""
    if job.kind == JobKind.COLLECT:
        p = job.params
        folder = write_meta(
            runs / "datasets" / job.key, dataset_meta(job.key, p["town"], p["minutes"], p["seed"])
        )
        return {
            "dataset": str(folder),
            "ego_samples": 600,
            "lbw_samples": 1500,
            "wall_s": 4.76,
            "bytes": 1680000,
        }
    if job.kind == JobKind.TRAIN:
        data, val = _data_keys(session, job)
        meta = model_meta(job.key, data, job.params["variant"], job.params["seed"], val_dataset_key=val)
        folder = write_meta(runs / "models" / job.key, meta)
        (folder / "model.pt").write_bytes(b"weights")
        return {
            "model": str(folder / "model.pt"),
            "variant": job.params["variant"],
            "train_samples": 900,
            "epochs": 5,
            "samples_per_s": 137.1,
            "wall_s": 32.5,
            "val_l1": meta["val"]["l1"],
        }
    success = 0.5 if job.tags.get("seed") == 1 else 1.0
    episode = {"episode": "nc-empty-Town02-r00-s0", "outcome": "success" if success == 1.0 else "collision"}
    return {
        "suite": job.tags["suite"],
        "model": "elsewhere",
        "episodes": 1,
        "success_rate": success,
        "episode_results": [episode],
    }


def _drain(engine, runs: Path) -> None:
    """Play the workers' part: claim every job, write its files and record its result."""
    while True:
        with write_session(engine) as s:
            job = queue.claim(s, "w")
            if job is None:
                return
            crud.finish_job(s, job.id, "w", _result(s, job, runs))


@pytest.fixture
def ablation(client, engine, runs) -> dict:
    body = client.post("/api/ablations", json={"spec": SPEC}).json()
    _drain(engine, runs)
    return body


def test_models_are_listed_filtered_and_paginated_by_what_their_steps_were(client, ablation) -> None:
    listed = client.get("/api/models").json()
    assert listed["count"] == 4
    models = listed["data"]
    assert [m["id"] for m in models] == sorted(m["id"] for m in models)  # oldest first
    assert {(m["variant"], m["seed"], m["budget"]) for m in models} == {
        (v, s, 0.1) for v in ("ego", "lbw") for s in (0, 1)
    }
    m = models[0]
    assert m["town"] == "Town01" and m["ablations"] == [ablation["id"]] and not m["fine_tuned"]
    assert (m["epochs"], m["train_samples"], m["parameters"], m["val_ade"], m["val_fde"]) == (
        5,
        900,
        233252,
        1.2,
        2.3,
    )
    data = m["dataset"]
    assert data["town"] == "Town01" and data["minutes"] == 0.1
    assert client.get(f"/api/datasets/{data['id']}").json()["key"] == data["key"]

    def ids(**params) -> list[int]:
        page = client.get("/api/models", params=params).json()
        assert page["count"] == len(page["data"]) or {"limit", "offset"} & set(params)
        return [m["id"] for m in page["data"]]

    every = [m["id"] for m in models]
    assert len(ids(variant="lbw")) == 2 and len(ids(seed=1)) == 2 and ids(variant="ego", seed=1) != []
    assert ids(budget=0.1) == every and ids(budget=5) == []
    assert ids(dataset=data["key"]) == every and ids(dataset="0123456789abcdef") == []
    assert ids(ablation=ablation["id"]) == every
    assert ids(limit=2) == every[:2] and ids(limit=2, offset=2) == every[2:] and ids(offset=9) == []
    assert client.get("/api/models", params={"limit": 1}).json()["count"] == 4  # the count of every match
    other = client.post("/api/ablations", json={"spec": {**TINY, "variants": ["lbw"]}}).json()
    assert ids(ablation=other["id"]) == []  # its steps have not finished


def test_a_model_shows_its_meta_its_data_and_the_benches_that_drove_it(client, ablation, engine) -> None:
    listed = client.get("/api/models", params={"variant": "lbw", "seed": 1}).json()["data"]
    model = client.get(f"/api/models/{listed[0]['id']}").json()
    assert model["meta_error"] is None
    assert model["config"]["variant"] == "lbw" and model["network"]["fusion"] == "late"
    assert model["validation"] == {
        "l1": model["val_l1"],
        "ade": 1.2,
        "fde": 2.3,
        "samples": 300,
        "l1_per_command": {"follow": 0.5, "left": 0.9, "right": 0.8, "straight": 0.6},
    }
    assert [e["epoch"] for e in model["history"]] == [1, 2, 3, 4, 5] and model["history"][0]["val_l1"] == 4.0
    assert model["loss_curve"] == [3.0, 1.5, 1.0, 0.75] and model["loss_curve_every"] == 10
    assert model["train_samples_by_source"] == {"ego": 275, "lbw": 625} and model["device"] == "cpu"
    key = model["key"]
    assert model["meta_url"] == f"/api/artifacts/models/{key}/meta.json"
    assert model["checkpoint_url"] == f"/api/artifacts/models/{key}/model.pt"
    assert client.get(model["checkpoint_url"]).content == b"weights"
    assert model["path"].endswith(f"models/{key}")  # the folder, not the result's model.pt
    datasets = {d["key"]: d for d in client.get("/api/datasets").json()["data"]}
    assert model["dataset"]["id"] == datasets[model["dataset"]["key"]]["id"]
    assert model["val_dataset"]["id"] == datasets[model["val_dataset"]["key"]]["id"]
    assert model["dataset"]["key"] != model["val_dataset"]["key"]
    (bench,) = model["benches"]
    assert (bench["suite"], bench["town"], bench["success_rate"], bench["seed"]) == (
        "nc-empty",
        "Town02",
        0.5,
        1,
    )
    result = client.get(f"/api/results/{bench['id']}").json()
    assert result["variant"] == "lbw" and result["seed"] == 1  # the bench of this model, not another's
    with Session(engine) as s:  # a bench result of no job that names the model's folder counts too
        s.add(BenchResult(key="by-folder", suite="nc-dense", model=f"/else/runs/models/{key}", episodes=3))
        s.add(BenchResult(key="not-it", suite="nc-dense", model=f"/else/runs/models/{key}x"))
        s.commit()
    benches = client.get(f"/api/models/{listed[0]['id']}").json()["benches"]
    assert [(b["key"], b["town"]) for b in benches] == [(bench["key"], "Town02"), ("by-folder", "Town02")]


def test_datasets_show_counts_estimation_drops_their_recording_and_models(client, ablation, runs) -> None:
    listed = client.get("/api/datasets").json()
    assert listed["count"] == 2
    data = next(d for d in listed["data"] if d["model_count"] == 4)
    val = next(d for d in listed["data"] if d["model_count"] == 0)  # the validation drive
    assert (data["town"], data["minutes"], data["seed"], data["held_out"]) == ("Town01", 0.1, 0, False)
    assert data["counts"]["ego_samples"] == 600 and data["counts"]["tracks_watched"] == 15
    assert data["estimation"]["bev_iou_occluded"] == 0.28 and data["dropped_total"] == 500 + 150
    assert data["ablations"] == val["ablations"] == [ablation["id"]]
    assert client.get("/api/datasets", params={"minutes": 0.1}).json()["data"] == [data]
    assert client.get("/api/datasets", params={"town": "Town03"}).json()["count"] == 0
    assert client.get("/api/datasets", params={"ablation": ablation["id"], "limit": 1}).json()["count"] == 2
    page = client.get("/api/datasets", params={"offset": 1}).json()
    assert page["count"] == 2 and [d["id"] for d in page["data"]] == [listed["data"][1]["id"]]
    one = client.get(f"/api/datasets/{data['id']}").json()
    assert one["meta_error"] is None and one["recording_url"] is None
    assert one["dropped"] == {"future_not_tracked": 500, "too_short": 150}
    assert one["estimation"]["command_accuracy"] == 0.93 and one["estimation"]["heading_error_deg"] == 0.54
    assert (
        one["causes"]["lbw_hidden_true_cause_kind.vehicle"] == 1.0 and one["wall_s_by_stage"]["drive"] == 4.3
    )
    assert one["config"]["drive"]["town"] == "Town01" and one["code"]["dirty"] is False
    assert sorted(m["variant"] for m in one["models"]) == ["ego", "ego", "lbw", "lbw"]
    models = {m["id"] for m in client.get("/api/models", params={"dataset": data["key"]}).json()["data"]}
    assert {m["id"] for m in one["models"]} == models
    (runs / "datasets" / data["key"] / "drive.rrd").write_bytes(b"RRF2")  # lbw collect --record
    url = client.get(f"/api/datasets/{data['id']}").json()["recording_url"]
    assert url == f"/api/artifacts/datasets/{data['key']}/drive.rrd" and client.get(url).content == b"RRF2"


def test_unknown_ids_are_404s_and_bad_filters_422s_naming_the_field(client, ablation) -> None:
    for url, says in (
        ("/api/models/999", "model 999 not found"),
        ("/api/datasets/999", "dataset 999 not found"),
        ("/api/models?ablation=999", "ablation 999 not found"),
        ("/api/datasets?ablation=999", "ablation 999 not found"),
    ):
        r = client.get(url)
        assert r.status_code == 404 and ErrorMessage.model_validate(r.json()).detail == says, url
    for url, field in (
        ("/api/models?variant=teleport", "variant"),
        ("/api/models?budget=lots", "budget"),
        ("/api/models?budget=-1", "budget"),
        ("/api/models?budget=1e9", "budget"),
        ("/api/models?seed=0.5", "seed"),
        ("/api/models?seed=99999999999999999999", "seed"),
        ("/api/models?dataset=", "dataset"),
        ("/api/models?ablation=-1", "ablation"),
        ("/api/models?limit=0", "limit"),
        ("/api/models?offset=-1", "offset"),
        ("/api/models/99999999999999999999", "model_id"),
        ("/api/models/x", "model_id"),
        ("/api/datasets?minutes=nan", "minutes"),
        ("/api/datasets?town=", "town"),
        ("/api/datasets?limit=1001", "limit"),
        ("/api/datasets/-1", "dataset_id"),
    ):
        r = client.get(url)
        assert r.status_code == 422, (url, r.text)
        assert r.json()["detail"][0]["loc"][-1] == field and r.json()["message"].startswith(field), url


def test_a_missing_or_damaged_meta_answers_with_the_database_and_says_why(client, ablation, runs) -> None:
    model = client.get("/api/models").json()["data"][0]
    meta = runs / "models" / model["key"] / "meta.json"
    whole = client.get(f"/api/models/{model['id']}").json()
    meta.write_text('{"history": [1, 2,')  # cut short
    cut = client.get(f"/api/models/{model['id']}").json()
    assert cut["meta_error"].startswith("meta.json is not JSON (") and '"history"' not in cut["meta_error"]
    assert cut["history"] == [] and cut["validation"] is None and cut["meta_url"] == whole["meta_url"]
    same = ("variant", "budget", "seed", "dataset", "epochs", "val_l1", "val_ade", "parameters", "benches")
    assert {k: cut[k] for k in same} == {k: whole[k] for k in same}  # what the database has
    meta.write_text("[1, 2]")
    assert client.get(f"/api/models/{model['id']}").json()["meta_error"] == "meta.json is not a JSON object"
    meta.write_bytes(b"\xff\xfe\x00garbage")
    assert client.get(f"/api/models/{model['id']}").json()["meta_error"] is not None
    meta.write_text(
        json.dumps({"history": "long", "val": {"l1": "small", "ade": 1.0}, "loss_curve": [1, None]})
    )
    odd = client.get(f"/api/models/{model['id']}").json()
    assert odd["validation"]["ade"] == 1.0 and odd["validation"]["l1"] is None and odd["history"] == []
    for named in ("history is not a list", "val: l1 of another shape", "loss_curve is not a list of numbers"):
        assert named in odd["meta_error"]
    meta.write_text(json.dumps({"history": [{"epoch": 1, "train_l1": float("nan")}, {"train_l1": 1}]}))
    rows = client.get(f"/api/models/{model['id']}").json()
    assert rows["history"] == [{"epoch": 1, "train_l1": None, "val_l1": None}]  # NaN: null, not invalid JSON
    assert rows["meta_error"] == "history: 1 of 2 rows of another shape left out"
    meta.unlink()
    gone = client.get(f"/api/models/{model['id']}").json()
    assert gone["meta_error"] == "meta.json is missing" and gone["meta_url"] is None
    assert gone["epochs"] == 5 and gone["dataset"] == whole["dataset"] and gone["validation"] is None
    assert gone["val_dataset"] == whole["val_dataset"] and gone["val_dataset"]["id"] is not None

    data = client.get("/api/datasets").json()["data"][0]
    (runs / "datasets" / data["key"] / "meta.json").write_text("{")
    broken = client.get(f"/api/datasets/{data['id']}").json()
    assert broken["meta_error"].startswith("meta.json is not JSON") and broken["counts"] == data["counts"]
    (runs / "datasets" / data["key"] / "meta.json").write_text(json.dumps({"counts": {"frames": "many"}}))
    odd = client.get(f"/api/datasets/{data['id']}").json()
    assert odd["meta_error"] == "counts: frames of another shape" and odd["counts"]["frames"] is None


def test_a_meta_json_is_read_again_only_when_it_changes(tmp_path, monkeypatch) -> None:
    cache, reads = crud.MetaCache(), []
    read = crud.read_meta
    monkeypatch.setattr(crud, "read_meta", lambda folder: reads.append(folder) or read(folder))
    folder = write_meta(tmp_path / "m", {"epochs": 1})
    assert cache.read(folder) == ({"epochs": 1}, None) and cache.read(folder)[0] == {"epochs": 1}
    assert len(reads) == 1
    write_meta(folder, {"epochs": 12})  # another size (and mtime)
    assert cache.read(folder) == ({"epochs": 12}, None) and len(reads) == 2
    (folder / "meta.json").unlink()
    assert cache.read(folder) == (None, "meta.json is missing")


def test_rows_recorded_before_the_registry_are_described_from_their_jobs(client, ablation, engine) -> None:
    before = client.get("/api/models").json()
    datasets = client.get("/api/datasets").json()
    with Session(engine) as s:  # as an earlier version recorded them: the step's result alone
        for row in [*s.exec(select(Model)).all(), *s.exec(select(Dataset)).all()]:
            row.summary = {k: v for k, v in row.summary.items() if k != "registry"}
            row.path = None
        s.commit()
    legacy = client.get("/api/models").json()
    for old, new in zip(before["data"], legacy["data"], strict=True):
        kept = ("variant", "budget", "seed", "town", "dataset", "epochs", "val_l1", "ablations")
        assert {k: new[k] for k in kept} == {k: old[k] for k in kept}
        assert new["val_ade"] is None  # only meta.json knows it: the list reads no file
    data_key = before["data"][0]["dataset"]["key"]
    assert client.get("/api/models", params={"dataset": data_key}).json()["count"] == 4
    one = client.get(f"/api/models/{before['data'][0]['id']}").json()  # the page reads runs/models/<key>
    assert one["val_ade"] == 1.2 and one["meta_error"] is None and one["path"] is None
    old = client.get("/api/datasets").json()["data"]
    assert [d["model_count"] for d in old] == [d["model_count"] for d in datasets["data"]]
    assert old[0]["counts"]["ego_samples"] == 600 and old[0]["counts"]["tracks_watched"] is None


def test_the_worker_records_the_artifact_folders_and_what_the_lists_need(engine, ablation, runs) -> None:
    with Session(engine) as s:
        dataset = s.exec(select(Dataset).order_by(col(Dataset.id))).first()
        model = s.exec(select(Model).order_by(col(Model.id))).first()
    assert dataset.path == str(runs / "datasets" / dataset.key)  # the result calls it "dataset"
    assert model.path == str(runs / "models" / model.key)  # the result's "model" is its model.pt
    assert dataset.summary["registry"]["counts"]["tracks_watched"] == 15
    facts = model.summary["registry"]
    assert facts["dataset_key"] and facts["val_ade"] == 1.2 and facts["budget"] == 0.1


def test_the_lists_read_no_file_and_stay_fast_at_the_scale_of_a_long_project(tmp_path, monkeypatch) -> None:
    url, runs = f"sqlite:///{tmp_path / 'scale.db'}", tmp_path / "runs"
    seed_scale(url, results=1000, jobs=10, finished_only=True, models=200, datasets=50, runs_dir=runs)
    app = create_app(Settings(runs_dir=runs, workers=0), engine=make_engine(url))  # uncached
    with TestClient(app) as c:
        assert c.get("/api/models/1").json()["meta_error"] is None  # the files are there
        monkeypatch.setattr(crud, "read_meta", lambda folder: pytest.fail(f"a list read {folder}"))
        for path, count in (("/api/models", 200), ("/api/datasets", 50)):
            c.get(path)
            t0 = time.perf_counter()
            page = c.get(path).json()
            took = time.perf_counter() - t0
            assert page["count"] == count and took < 1.0, (path, took)  # ~20 ms here, on busy cores
        model = c.get("/api/models", params={"variant": "lbw", "budget": 5, "seed": 2}).json()["data"]
        assert len(model) == 1 and model[0]["dataset"]["key"] == "scale-d2"
        dataset = c.get("/api/datasets", params={"minutes": 5, "seed": 0}).json()["data"]
        assert len(dataset) == 1 and dataset[0]["model_count"] == 20
        monkeypatch.undo()
        benches = c.get(f"/api/models/{model[0]['id']}").json()["benches"]
        assert len(benches) == 5 and {b["suite"] for b in benches} == {
            "nc-regular",
            "nc-dense",
            "ob",
            "nc-empty",
            "t3-ob",
        }


def test_the_lists_are_kept_by_the_read_cache_and_guarded_by_the_token(tmp_path, monkeypatch) -> None:
    url = f"sqlite:///{tmp_path / 'lbw.db'}"
    seed_scale(url, results=10, jobs=10, finished_only=True, models=4, datasets=2)
    settings = Settings(runs_dir=tmp_path / "runs", database_url=url, workers=0, api_token="s3cret")
    computed: list[str] = []
    for name in ("list_models", "list_datasets"):
        real = getattr(crud, name)
        monkeypatch.setattr(
            crud, name, lambda *a, _real=real, _name=name, **kw: computed.append(_name) or _real(*a, **kw)
        )
    token = {"Authorization": "Bearer s3cret"}
    with TestClient(create_app(settings)) as c:
        for path in ("/api/models", "/api/datasets", "/api/models/1", "/api/datasets/1"):
            assert c.get(path).status_code == 401, path
        first = c.get("/api/models", headers=token)
        assert first.json()["count"] == 4 and first.headers["vary"] == "Accept-Encoding"
        assert c.get("/api/models", headers=token).content == first.content
        assert c.get("/api/models", headers={}).status_code == 401  # a kept answer needs the token too
        assert c.get("/api/datasets", headers=token).json()["count"] == 2
        assert c.get("/api/datasets", headers=token).json()["count"] == 2
        assert computed == ["list_models", "list_datasets"]
        with write_session(make_engine(url)) as s:
            s.add(Model(key="scale-new", variant="ego"))
        assert c.get("/api/models", headers=token).json()["count"] == 5  # the commit: computed again
        assert computed[-1] == "list_models" and len(computed) == 3


def test_the_schema_types_every_answer_and_declares_the_errors_each_route_gives(client) -> None:
    schema = client.get("/openapi.json").json()
    paths, components = schema["paths"], schema["components"]["schemas"]
    for path, model in (
        ("/api/models", "ModelsPublic"),
        ("/api/models/{model_id}", "ModelPublic"),
        ("/api/datasets", "DatasetsPublic"),
        ("/api/datasets/{dataset_id}", "DatasetPublic"),
    ):
        op = paths[path]["get"]
        assert op["responses"]["200"]["content"]["application/json"]["schema"] == {
            "$ref": f"#/components/schemas/{model}"
        }
        assert {"401", "404", "422"} <= set(op["responses"]), path
        assert (
            client.get(
                path.replace("{model_id}", "999").replace("{dataset_id}", "999") + "?ablation=999"
            ).status_code
            == 404
        )
    typed = components["ModelPublic"]["properties"]
    assert typed["validation"]["anyOf"][0] == {"$ref": "#/components/schemas/ValidationMetrics"}
    assert typed["history"]["items"] == {"$ref": "#/components/schemas/EpochMetrics"}
    assert typed["benches"]["items"] == {"$ref": "#/components/schemas/BenchRef"}
    assert components["DatasetSummary"]["properties"]["estimation"] == {
        "$ref": "#/components/schemas/EstimationQuality"
    }
    variant = next(p for p in paths["/api/models"]["get"]["parameters"] if p["name"] == "variant")
    assert variant["schema"]["anyOf"][0] == {"$ref": "#/components/schemas/Variant"}
