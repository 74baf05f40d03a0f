"""``/api/results``: bench results as the paper's grouped table, and single runs."""

from __future__ import annotations

from typing import Annotated

from fastapi import APIRouter, Query, Response
from pydantic import Field

from backend import crud
from backend.api.deps import SQL_INT_MAX, IdPath, IdQuery, SessionDep, json_response
from backend.api.responses import errors
from backend.db import get_row
from backend.errors import InvalidRequest
from backend.models import BenchResult, BenchResultPublic, PairedRunsPublic, ResultsPublic

router = APIRouter(prefix="/results", tags=["results"])
SeedValue = Annotated[int, Field(ge=-SQL_INT_MAX, le=SQL_INT_MAX)]


def _beta(value: str | None) -> tuple[float | None, bool]:
    if value is None:
        return None, False
    if value.lower() in ("none", "null"):
        return None, True
    try:
        return float(value), False
    except ValueError:
        raise InvalidRequest("refurbish", f"expected a number or 'none', got {value!r}") from None


# what the schema lets through is what _beta reads: "none" / "null" in any case, or a number >= 0
BETA_PATTERN = r"^([Nn][Oo][Nn][Ee]|[Nn][Uu][Ll][Ll]|[0-9]*\.?[0-9]+([eE][-+]?[0-9]+)?)$"


@router.get("", response_model=ResultsPublic, responses=errors(404))
def results_table(
    session: SessionDep,
    variant: str | None = None,
    budget: float | None = None,
    seed: Annotated[int | None, Query(ge=-SQL_INT_MAX, le=SQL_INT_MAX)] = None,
    suite: str | None = None,
    refurbish: Annotated[
        str | None,
        Query(
            pattern=BETA_PATTERN, description="a beta (0..1), or 'none' for the rows without refurbishment"
        ),
    ] = None,
    wp_noise: float | None = None,
    table: str | None = None,
    ablation: IdQuery = None,
    exclude_seed: Annotated[list[SeedValue] | None, Query()] = None,
) -> Response:
    """Cells of variant x budget x suite (and Table 3's refurbish x wp_noise), with the runs behind
    each: the mean and population std of the success % over the training seeds (``n``), and its
    95 % bootstrap CI over episodes and seeds (``ci95``). The runs of one seed are one sample set
    whose episodes are merged by id: no episode counts twice. ``comparisons``: the paper's paired
    differences between cells (each LbW variant vs Ego at its budget and vs Ego on the most data,
    late vs early fusion, refurbished vs not) over the episodes both ran, with their CIs.
    ``refurbish=none`` keeps the rows without refurbishment; ``exclude_seed`` (repeatable) leaves
    training seeds out (the expert and oracle rows have none and stay)."""
    beta, no_beta = _beta(refurbish)
    filters = crud.ResultFilter(
        variant=variant,
        budget=budget,
        seed=seed,
        suite=suite,
        refurbish=beta,
        no_refurbish=no_beta,
        wp_noise=wp_noise,
        table=table,
        ablation=ablation,
        exclude_seeds=tuple(sorted(set(exclude_seed or ()))),
    )
    return json_response(crud.results_table(session, filters))


@router.get("/{a_id}/paired/{b_id}", responses=errors(404))
def paired_runs(a_id: IdPath, b_id: IdPath, session: SessionDep) -> PairedRunsPublic:
    """Run A's success % minus run B's over the episodes both ran, with its paired bootstrap 95 %
    CI: two models' benches of one suite, side by side (the dashboard's Compare page)."""
    a = get_row(session, BenchResult, a_id, "result")
    b = get_row(session, BenchResult, b_id, "result")
    return crud.paired_runs(session, a, b)


@router.get("/{result_id}", responses=errors(404))
def get_result(result_id: IdPath, session: SessionDep) -> BenchResultPublic:
    return BenchResultPublic.model_validate(get_row(session, BenchResult, result_id, "result"))
