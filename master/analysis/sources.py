"""The runs one across-run report covers: the done runs of a campaign directory (its index,
campaign.json) or a set of finished run directories, each as its cost table."""

from __future__ import annotations

from collections import Counter
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.analysis.costs import load_run_costs
from evo_iupg.master.rundir import SUMMARY, finished_summary, read_json

CAMPAIGN_FILE = "campaign.json"


@dataclass(frozen=True)
class RunCosts:
    name: str
    table: dict[str, Any]

    @property
    def shaping(self) -> bool:
        return self.table.get("kind") == "shaping"


@dataclass(frozen=True)
class Sources:
    """The runs a report covers: ``description`` names them without paths."""

    description: str
    runs: list[RunCosts]
    left_out: dict[str, int]  # status -> runs of the campaign not done (not reported)
    total: int


def is_campaign_dir(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / CAMPAIGN_FILE).is_file()


def load_campaign(campaign_dir: Path) -> Sources:
    """The done runs of a campaign directory (campaign.json's ``runs``: name, dir, status),
    each as its cost table; the runs not done yet are counted by status and left out."""
    campaign_dir = Path(campaign_dir)
    where = campaign_dir / CAMPAIGN_FILE
    data = read_json(where)
    if not isinstance(data, dict) or not isinstance(data.get("runs"), list):
        raise BadInput(f"{where}: not a campaign index (no runs list)")
    runs: list[RunCosts] = []
    left_out: Counter[str] = Counter()
    names: set[str] = set()
    for i, entry in enumerate(data["runs"], 1):
        if not (
            isinstance(entry, dict)
            and isinstance(entry.get("name"), str)
            and isinstance(entry.get("dir"), str)
        ):
            raise BadInput(f"{where}: run {i} is not an object with a name and a dir")
        name = entry["name"]
        if name in names:
            raise BadInput(f"{where}: run {name!r} is listed twice")
        names.add(name)
        if entry.get("status") != "done":
            left_out[str(entry.get("status"))] += 1
            continue
        run_dir = campaign_dir / entry["dir"]
        if not run_dir.is_dir():
            raise BadInput(f"{run_dir}: run directory missing (run {name} is done in {where})")
        runs.append(RunCosts(name, load_run_costs(run_dir)))
    if not runs:
        raise BadInput(f"{where}: no run is done yet ({status_text(dict(left_out)) or 'none'})")
    plan = data.get("plan_sha256")
    description = f"campaign {CAMPAIGN_FILE}" + (
        f" (plan_sha256 {plan[:16]})" if isinstance(plan, str) else ""
    )
    return Sources(description, runs, dict(left_out), len(data["runs"]))


def load_campaigns(campaign_dirs: list[Path]) -> Sources:
    """The done runs of several campaign directories as the runs of one report; a run name
    that two campaigns share is labelled by its campaign directory too."""
    loaded = [(Path(d), load_campaign(d)) for d in campaign_dirs]
    if len({d.resolve() for d, _ in loaded}) < len(loaded):
        raise BadInput("a campaign directory is given twice")
    names = Counter(r.name for _, c in loaded for r in c.runs)
    runs = [
        RunCosts(f"{d.name}/{r.name}" if names[r.name] > 1 else r.name, r.table)
        for d, c in loaded
        for r in c.runs
    ]
    left_out: Counter[str] = Counter()
    for _, c in loaded:
        left_out.update(c.left_out)
    description = f"{len(loaded)} campaigns ({', '.join(d.name for d, _ in loaded)})"
    return Sources(description, runs, dict(left_out), sum(c.total for _, c in loaded))


def load_run_dirs(run_dirs: list[Path]) -> Sources:
    """Finished run directories as the runs of one report (labelled by directory name); a
    run directory that has not ended for good (still going, killed, or interrupted or failed
    with its summary so far: ``--resume`` continues it) is left out and counted, as a
    campaign's runs that are not done are."""
    names = [Path(d).name for d in run_dirs]
    if len(set(names)) < len(names):
        names = [str(d) for d in run_dirs]
    runs: list[RunCosts] = []
    left_out: Counter[str] = Counter()
    for name, run_dir in zip(names, map(Path, run_dirs), strict=True):
        if run_dir.is_dir() and finished_summary(run_dir) is None:
            left_out["unfinished"] += 1
            continue
        runs.append(RunCosts(name, load_run_costs(run_dir)))
    if not runs:
        raise BadInput(
            f"none of the {len(names)} run directories holds a run that has ended (no "
            f"{SUMMARY}, or one that says interrupted or failed)"
        )
    return Sources(f"{len(names)} run directories", runs, dict(left_out), len(names))


def status_text(counts: dict[str, int]) -> str:
    return ", ".join(f"{status} {n}" for status, n in sorted(counts.items()))
