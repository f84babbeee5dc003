"""deploy/smoke.sh's checks of the run directories it copied out of the runs volume (the
standard library only: it runs on the host, outside the project's venv).

    python3 deploy/smoke_checks.py complete RUN_DIR EVALUATIONS WORKERS
    python3 deploy/smoke_checks.py stopped RUN_DIR BUDGET KILLED_WORKER_ID
    python3 deploy/smoke_checks.py resumed STOPPED_RUN_DIR RUN_DIR BUDGET

Each prints one line of what it saw, or exits 1 with one line of what is wrong.
"""

from __future__ import annotations

import json
import sys
from pathlib import Path


def summary(run: str) -> dict:
    return json.loads((Path(run) / "summary.json").read_text())


def evaluations(run: str) -> list[dict]:
    lines = (Path(run) / "events.jsonl").read_text().splitlines()
    return [e for e in map(json.loads, lines) if e["type"] == "evaluation"]


def need(ok: bool, what: str) -> None:
    if not ok:
        sys.exit(f"smoke: {what}")


def complete(run: str, n: str, workers: str) -> str:
    """A run of ``n`` evaluations by ``workers`` workers, all of one hostname (host networking)."""
    s, evs = summary(run), evaluations(run)
    need(s["evaluations"] == len(evs) == int(n), f"{run}: {len(evs)} evaluations, not {n}")
    ids = sorted({e["worker"] for e in evs})
    need(
        s["workers_seen"] == len(ids) == int(workers),
        f"{run}: evaluated by {ids}, workers_seen {s['workers_seen']}, not {workers} workers",
    )
    hosts = {i.rsplit("-", 2)[0] for i in ids}  # <hostname>-<pid>-<suffix>
    need(len(hosts) == 1, f"{run}: the workers did not share a hostname: {ids}")
    return f"{n} evaluations by {workers} workers on one hostname: {', '.join(ids)}"


def stopped(run: str, budget: str, killed: str) -> str:
    """A run stopped mid-way: its summary written, a worker lost and its job requeued."""
    s, evs = summary(run), evaluations(run)
    need((Path(run) / "checkpoint.pkl").exists(), f"{run}: no checkpoint")
    need(
        0 < s["evaluations"] == len(evs) < int(budget),
        f"{run}: summary {s['evaluations']} evaluations, {len(evs)} logged (budget {budget})",
    )
    need(killed in {e["worker"] for e in evs}, f"{run}: the killed worker {killed} did nothing")
    need(
        s["workers_lost"] >= 1 and s["requeued_jobs"] >= 1,
        f"{run}: workers_lost {s['workers_lost']}, requeued_jobs {s['requeued_jobs']}",
    )
    return (
        f"stopped at {s['evaluations']} evaluations, summary and checkpoint written; "
        f"workers lost {s['workers_lost']}, jobs requeued {s['requeued_jobs']}"
    )


def resumed(before_run: str, run: str, budget: str) -> str:
    """The resumed run complete: evaluations 1..budget once each, the first ones unchanged."""
    before, after, s = evaluations(before_run), evaluations(run), summary(run)
    n = int(budget)
    need(
        s["evaluations"] == len(after) == n,
        f"{run}: summary {s['evaluations']} evaluations, {len(after)} logged, not {n}",
    )
    numbers = [e["evaluations"] for e in after]
    need(numbers == list(range(1, n + 1)), f"{run}: evaluations not numbered 1..{n} once each")
    need(after[: len(before)] == before, f"{run}: the evaluations before the stop changed")
    need(
        s["workers_lost"] >= 1 and s["requeued_jobs"] >= 1,
        f"{run}: the resumed summary lost the counts: workers_lost {s['workers_lost']}, "
        f"requeued_jobs {s['requeued_jobs']}",
    )
    return (
        f"resumed from {len(before)} evaluations (kept) to {n} ({s['stop_reason']}), "
        f"workers lost {s['workers_lost']}, jobs requeued {s['requeued_jobs']}"
    )


if __name__ == "__main__":
    checks = {"complete": complete, "stopped": stopped, "resumed": resumed}
    print(f"smoke: {checks[sys.argv[1]](*sys.argv[2:])}")
