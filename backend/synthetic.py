"""Synthetic rows at the scale of a long project, for load measurements: the dashboard's scale
test (``tests/web/test_dashboard_scale.py``) and ``benchmarks/service_load.py``. Nothing in the service
calls this; the rows are labelled ``scale-*`` so they are never mistaken for real runs."""

from __future__ import annotations

import itertools

import numpy as np
from sqlalchemy import insert

from backend import queue
from backend.db import init_db, make_engine, write_session
from backend.models import Ablation, BenchResult, Episode, JobKind, JobStatus
from lbw.tables import table_of

VARIANTS = ("ego", "lbw", "lbw-early", "lbw-late")
SUITES = ("nc-regular", "nc-dense", "ob", "nc-empty", "t3-ob")
BUDGETS = (1, 2, 5, 10, 15, 20, 30, 40, 50, 60)
FINISHED = (JobStatus.SUCCEEDED, JobStatus.FAILED, JobStatus.CANCELLED)


def seed_scale(
    url: str, results: int = 1000, jobs: int = 500, finished_only: bool = False, episodes: int = 50
) -> None:
    """``results`` bench results (4 variants x 10 budgets x 5 suites x 5 seeds) of ``episodes``
    episodes each (the same episode ids per suite, as real runs of one suite have) and ``jobs``
    jobs (10 ablations of ``jobs // 10`` steps) into the database at ``url``. The steps take every
    status, or with ``finished_only`` only finished ones, so a running service's workers find
    nothing of them to claim or recover."""
    engine = make_engine(url)
    init_db(engine)
    rng = np.random.default_rng(0)
    grid = itertools.product(VARIANTS, BUDGETS, SUITES, range(5))
    with write_session(engine) as session:
        rows: list[dict] = []
        for i, (v, b, s, seed) in enumerate(itertools.islice(grid, results)):
            wins = int(rng.integers(0, episodes + 1))
            rate = wins / episodes
            result = BenchResult(
                key=f"scale-{i}",
                table=table_of({"variant": v, "suite": s}),
                variant=v,
                budget=float(b),
                seed=seed,
                suite=s,
                wp_noise=0.0,
                episodes=episodes,
                success_rate=rate,
                collision_rate=(1 - rate) / 2,
                timeout_rate=(1 - rate) / 2,
                route_completion=min(1.0, rate + 0.1),
            )
            session.add(result)
            session.flush()
            success = set(rng.permutation(episodes)[:wins].tolist())
            rows += [
                {
                    "result_id": result.id,
                    "episode": f"{s}-scale-r{k // 2:02d}-s{k % 2}",
                    "route": k // 2,
                    "traffic_seed": k % 2,
                    "outcome": "success" if k in success else ("collision", "timeout")[k % 2],
                    "collisions": {},
                    "collision_events": [],
                    "turn_deviation": {},
                    "extra": {},
                }
                for k in range(episodes)
            ]
        if rows:
            session.execute(insert(Episode), rows)
        statuses = list(FINISHED if finished_only else JobStatus)
        per = jobs // 10
        for a in range(10):
            parent = queue.enqueue(session, kind=JobKind.ABLATION, label=f"scale ablation {a}", params={})
            ablation = Ablation(name=f"scale {a}", spec={}, job_id=parent.id)
            session.add(ablation)
            session.flush()
            parent.ablation_id = ablation.id
            if finished_only:
                parent.status, parent.progress, parent.message = JobStatus.SUCCEEDED, 1.0, "done"
            else:
                parent.status, parent.progress = JobStatus.RUNNING, 0.5
                parent.message = f"{per // 2}/{per - 1} steps"
            for j in range(per - 1):
                kind = (JobKind.COLLECT, JobKind.TRAIN, JobKind.BENCH)[j % 3]
                job = queue.enqueue(
                    session,
                    kind=kind,
                    key=f"scale-{a}-{j}",
                    label=f"{kind} step {j}",
                    params={"j": j},
                    ablation_id=ablation.id,
                )
                job.status = statuses[(a + j) % len(statuses)]
                job.progress = 1.0 if job.status == JobStatus.SUCCEEDED else float(rng.random())
                job.message = f"step {j}: {job.status}"
    engine.dispose()
