"""The report of the last `make mutate` run, checked against the verdicts kept in the repository.

mutmut stores each mutant's exit code in ``mutants/<module>.py.meta``; this script reads them for
the modules of pyproject's ``[tool.mutmut] only_mutate``, prints a markdown table (mutants, killed,
survived, unreached, score per module) and checks that every mutant that survived or that no
selected test reaches has a verdict in ``docs/mutation/<dotted module>.tsv``:

    <mutant name> TAB <verdict> TAB <why>

with verdict one of

- ``equivalent``: no input can tell the mutant from the original (the reason says why);
- ``cosmetic``: it changes only the wording of a log line or of an error message whose wording no
  test pins on purpose (the error type and the state still are);
- ``covered``: killed by a test outside the fast selection (the test is named; it starts
  processes or runs episodes, so mutmut does not run it).

Exit status 1 when a survivor has no verdict or a verdict names a mutant that no longer survives
(a stale line: delete it), so the verdicts stay in step with the code. ``--json`` prints the
counts instead of the table.
"""

from __future__ import annotations

import argparse
import json
import sys
import tomllib
from collections import Counter
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
VERDICTS = ROOT / "docs" / "mutation"
KINDS = ("equivalent", "cosmetic", "covered")
SURVIVED, NO_TESTS = 0, 33
KILLED = {1, 3}
TIMEOUT = {-24, 24, 152, 36}


def modules() -> list[str]:
    cfg = tomllib.loads((ROOT / "pyproject.toml").read_text())["tool"]["mutmut"]
    return list(cfg["only_mutate"])


def exit_codes(module: str) -> dict[str, int | None]:
    meta = ROOT / "mutants" / f"{module}.meta"
    if not meta.exists():
        raise SystemExit(f"{meta.relative_to(ROOT)} is missing: run `make mutate` first")
    return dict(json.loads(meta.read_text())["exit_code_by_key"])


def verdicts(dotted: str) -> dict[str, tuple[str, str]]:
    path = VERDICTS / f"{dotted}.tsv"
    out: dict[str, tuple[str, str]] = {}
    if not path.exists():
        return out
    for n, line in enumerate(path.read_text().splitlines(), 1):
        if not line.strip() or line.startswith("#"):
            continue
        parts = line.split("\t")
        if len(parts) != 3 or parts[1] not in KINDS or not parts[2].strip():
            raise SystemExit(f"{path.relative_to(ROOT)}:{n}: expected 'mutant<TAB>{'|'.join(KINDS)}<TAB>why'")
        out[parts[0]] = (parts[1], parts[2])
    return out


def report() -> tuple[list[dict], list[str]]:
    rows, problems = [], []
    for module in modules():
        dotted = module.removesuffix(".py").replace("/", ".")
        codes = exit_codes(module)
        judged = verdicts(dotted)
        open_ = [m for m, c in codes.items() if c in (SURVIVED, NO_TESTS)]
        missing = [m for m in open_ if m not in judged]
        stale = [m for m in judged if m not in open_]
        problems += [
            f"{m}: {'survived' if codes[m] == SURVIVED else 'no test reaches it'}, no verdict in "
            f"docs/mutation/{dotted}.tsv"
            for m in missing
        ]
        problems += [f"{m}: has a verdict but did not survive (delete the line)" for m in stale]
        unrun = sum(c is None for c in codes.values())
        if unrun:
            problems.append(f"{module}: {unrun} mutant(s) not run (run `make mutate` to the end)")
        kinds = Counter(judged[m][0] for m in open_ if m in judged)
        rows.append(
            {
                "module": module,
                "mutants": len(codes),
                "killed": sum(c in KILLED for c in codes.values()),
                "timeout": sum(c in TIMEOUT for c in codes.values()),
                "survived": sum(c == SURVIVED for c in codes.values()),
                "no_tests": sum(c == NO_TESTS for c in codes.values()),
                "not_run": sum(c is None for c in codes.values()),
                **{k: kinds.get(k, 0) for k in KINDS},
                "missing_verdicts": len(missing),
            }
        )
    return rows, problems


def score(r: dict) -> float:
    return 100.0 * (r["killed"] + r["timeout"]) / max(r["mutants"], 1)


def markdown(rows: list[dict]) -> str:
    head = "| module | mutants | killed | survived | unreached | score | equivalent | cosmetic | covered |"
    lines = [head, "|---|" + "---|" * 8]
    total = Counter()
    for r in rows:
        total.update({k: v for k, v in r.items() if k != "module"})
        lines.append(
            f"| `{r['module']}` | {r['mutants']:,} | {r['killed'] + r['timeout']:,} | {r['survived']} | "
            f"{r['no_tests']} | {score(r):.1f} % | {r['equivalent']} | {r['cosmetic']} | {r['covered']} |"
        )
    t = dict(total)
    lines.append(
        f"| **all** | {t['mutants']:,} | {t['killed'] + t['timeout']:,} | {t['survived']} | "
        f"{t['no_tests']} | **{score(t):.1f} %** | {t['equivalent']} | {t['cosmetic']} | {t['covered']} |"
    )
    return "\n".join(lines)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--json", action="store_true", help="print the counts as JSON")
    args = ap.parse_args()
    rows, problems = report()
    print(json.dumps(rows, indent=2) if args.json else markdown(rows))
    for p in problems:
        print(p, file=sys.stderr)
    if problems:
        print(f"{len(problems)} mutant(s) without a verdict or with a stale one", file=sys.stderr)
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
