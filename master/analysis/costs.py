"""The compact cost file of every finished run, ``cost.json`` (:func:`write_cost_table`):
all the across-run report needs of a run besides summary.json, so a campaign's evidence is its
summaries and cost files, not its event logs. Making one from a run directory, checking,
writing and reading it, and loading Fig. 7's cost sources (table files, directories of them,
symreg run directories).

- Pareto-GA runs (the robots): per conquest k the cumulative steps of all four WS x BS
  variants (exact counterfactuals: runs with and without stopping take the same decisions, and
  every evaluation records where its bound first became dominated), the cumulative CPU seconds
  and evaluations; per training-set size the init/child evaluations and the environments they
  started, both as the run ran and as each variant would have (``accounting.envs_by_variant``
  over each evaluation's ``first_dominated``); per epoch the rows of the cost model
  (``epochs``: :func:`~evo_iupg.master.analysis.epochs.epoch_rows`).
- Crowding runs (symreg): the Fig. 7 table of :func:`cost_table` (the format of
  bench/symreg_paper.py).

A run directory without cost.json gets one from its events when the report reads it
(:func:`load_run_costs`)."""

from __future__ import annotations

import contextlib
import math
from pathlib import Path
from typing import Any

from evo_iupg.common.core.accounting import VARIANTS, envs_by_variant
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.jobs import STOPPING_NAMES, Stopping
from evo_iupg.common.core.task import load_task_class
from evo_iupg.master.analysis.epochs import LATER_KEYS, checked_epochs, epoch_rows
from evo_iupg.master.pruners import outcomes_from_json, outcomes_to_json, run_pruner_table
from evo_iupg.master.rundir import BEST, CONFIG, EVENTS, SUMMARY, atomic_write_json, read_json

COST_FILE = "cost.json"

# ------------------------------------------------- Fig. 7's table: one per symreg run
TABLE_KEYS = (
    "task",
    "preset",
    "target_depth",
    "seed",
    "stopping",
    "config",
    "generation",
    "steps",
    "cpu_s",
    "best_error",
    "front_history_sha256",
    "wall_s",
)
#: what a run directory's table adds to bench/symreg_paper.py's: every variant's whole cost
RUN_TABLE_KEYS = ("steps_by_variant",)
SERIES_KEYS = ("generation", "steps", "cpu_s", "best_error")
MODES = ("none", "both")

# ------------------------------------------- the shaping table: one per Pareto-GA run
COST_FORMAT = 1
SHAPING_KEYS = (
    "format",
    "kind",
    "task",
    "preset",
    "objectives",
    "seed",
    "stopping",
    "variant",
    "config",
    "success",
    "stop_reason",
    "evaluations",
    "steps_simulated",
    "cpu_s",
    "front_history_sha256",
    "conquered",
    "envs_per_genome",
)
ENVS_KEYS = ("training_set_size", "genomes", "envs_started", "envs_by_variant")
#: the whole run's steps and environments started per variant, and the best value of each
#: objective on its final front (tables written before these keys existed lack them; the
#: report then leaves those cells empty)
RUN_TOTAL_KEYS = ("steps_by_variant", "envs_by_variant")
FRONT_KEYS = ("objective_names", "front_best")
#: what a run without stopping says of what was saveable (None in other runs, and absent from
#: tables written before these keys existed): the steps ws1bs1 would have simulated under each
#: environment order, hindsight and the floor; and the unsafe pruners replayed on its traces
SAVEABLE_KEYS = ("steps_by_order", "pruners")
#: the per-epoch rows of the cost model (``epochs.epoch_rows``; None when the events lack what
#: they need, and absent from tables written before the key existed: the cost model then
#: works from envs_per_genome)
EPOCH_KEYS = ("epochs",)


def _objective_names(spec: dict[str, Any]) -> list[str] | None:
    """The task's objective names, for a summary written before it recorded them (None when
    the task cannot be built here, e.g. a missing extra)."""
    try:
        task = load_task_class(str(spec["task"]))(spec["config"])
        return [o.name for o in task.objectives]
    except Exception:  # a report must not fail on a label
        return None


def front_best(run_dir: Path) -> list[float] | None:
    """The best value of each objective over the final front (best.json), or None."""
    members = read_json(Path(run_dir) / BEST) if (Path(run_dir) / BEST).is_file() else None
    rows = [m["fitness"] for m in members or [] if isinstance(m, dict) and m.get("fitness")]
    return [max(col) for col in zip(*rows, strict=True)] if rows else None


def cost_table(run_dir: Path) -> dict[str, Any]:
    """The compact cost table of a finished symreg run directory (bench/symreg_paper.py's
    format): cumulative point evaluations and CPU seconds after every generation, from the
    ``generation`` events of events.jsonl, and the history hash from summary.json."""
    from evo_iupg.master.report import load_run

    run = load_run(Path(run_dir))
    if run.summary is None:
        raise BadInput(f"{run.run_dir}: no {SUMMARY} (the run did not finish: no history hash)")
    # a run whose budget ended before its first generation has none: its table is empty
    gens = [e for e in run.events if e.get("type") == "generation"]
    config = run.spec.get("config", {})
    table = {
        "task": run.spec.get("task"),
        "preset": run.spec.get("preset"),
        "target_depth": config.get("target_depth"),
        "seed": config.get("seed", run.summary.get("seed")),
        "stopping": run.spec.get("stopping"),
        "config": config,
        "generation": [e.get("generation") for e in gens],
        "steps": [e.get("steps") for e in gens],
        "cpu_s": [round(float(e.get("cpu_s", math.nan)), 3) for e in gens],
        "best_error": [e.get("best_error") for e in gens],
        "front_history_sha256": run.summary.get("front_history_sha256"),
        "wall_s": round(float(run.summary.get("wall_s", math.nan)), 1),
        # every variant's whole cost (exact counterfactuals): a run's savings without its pair
        "steps_by_variant": run.summary.get("steps_by_variant"),
    }
    return checked_table(table, str(run.run_dir))


def checked_table(table: Any, where: str) -> dict[str, Any]:
    """``table`` if it is a usable cost table, else BadInput naming ``where`` and the problem."""
    if not isinstance(table, dict):
        raise BadInput(f"{where}: not a cost table (not a JSON object)")
    missing = [k for k in TABLE_KEYS if k not in table]
    if missing:
        raise BadInput(f"{where}: not a cost table (missing {', '.join(missing)})")
    if table["stopping"] not in STOPPING_NAMES:  # Fig. 7 leaves out all but none and both
        raise BadInput(f"{where}: stopping {table['stopping']!r} is not a stopping variant")
    if not isinstance(table["config"], dict):
        raise BadInput(f"{where}: config is not a JSON object")
    if not isinstance(table["front_history_sha256"], str):
        raise BadInput(f"{where}: front_history_sha256 is missing")
    n = len(table["generation"]) if isinstance(table["generation"], list) else -1
    for key in SERIES_KEYS:
        series = table[key]
        if not isinstance(series, list) or len(series) != n:
            raise BadInput(f"{where}: {key} is not a list as long as generation")
        if not all(isinstance(v, int | float) and not isinstance(v, bool) for v in series):
            raise BadInput(f"{where}: {key} holds a value that is not a number")
    if any(b <= a for a, b in zip(table["generation"], table["generation"][1:], strict=False)):
        raise BadInput(f"{where}: generation is not increasing")
    return table


def _is_table_like(data: Any) -> bool:
    return isinstance(data, dict) and "front_history_sha256" in data and "steps" in data


def _read_table_file(path: Path) -> dict[str, Any]:
    return checked_table(read_json(path), str(path))


def is_run_dir(path: Path) -> bool:
    return Path(path).is_dir() and (Path(path) / CONFIG).is_file()


def is_cost_source(path: Path) -> bool:
    """Whether ``path`` belongs to Fig. 7: a cost table (.json), a directory of them, or a
    symreg run directory. Robot runs, damaged run directories and missing paths are not."""
    path = Path(path)
    if path.is_file():
        return path.suffix == ".json"
    if is_run_dir(path):
        spec = read_json(path / CONFIG)
        return isinstance(spec, dict) and spec.get("task") == "symreg"
    # a directory that is no run directory at all is taken for a directory of tables
    return path.is_dir() and not (path / EVENTS).exists()


def load_cost_tables(paths: list[Path]) -> list[tuple[str, dict[str, Any]]]:
    """(label, table) for every run among ``paths``: table files, directories of them and
    symreg run directories. Non-table JSON files inside a directory of tables are skipped."""
    out: list[tuple[str, dict[str, Any]]] = []
    for path in map(Path, paths):
        if path.is_file():
            out.append((path.name, _read_table_file(path)))
        elif is_run_dir(path):
            out.append((path.name, cost_table(path)))
        elif path.is_dir():
            found = []
            for file in sorted(path.glob("*.json")):
                data = read_json(file)
                if _is_table_like(data):
                    found.append((file.name, checked_table(data, str(file))))
            if not found:
                raise BadInput(
                    f"{path}: no cost tables (*.json) and not a run directory (no {CONFIG})"
                )
            out += found
        else:
            raise BadInput(f"{path}: no such file or directory")
    if not out:
        raise BadInput("no runs given")
    return out


def _required(entry: dict[str, Any], key: str, where: str) -> Any:
    if key not in entry:
        raise BadInput(f"{where}: {key} is missing")
    return entry[key]


def envs_per_genome(events: list[dict[str, Any]]) -> dict[str, Any] | None:
    """Fig. 6's raw counts, per training-set size: the init/child evaluations (``genomes``),
    the environments they started (``envs_started``, totals: the run as it ran) and the
    environments every variant would have started (``envs_by_variant``, totals, from each
    evaluation's ``first_dominated``; exact for a run of any stopping, by the exactness
    invariant; None when an event lacks it). None when the events lack training-set sizes."""
    from evo_iupg.master.report import envs_started, evaluations

    genomes = [e for e in evaluations(events) if e.get("kind") in ("init", "child")]
    if not genomes or any(
        "training_set_size" not in e or not isinstance(e.get("envs"), list) for e in genomes
    ):
        return None
    counterfactual = all("first_dominated" in e for e in genomes)
    rows: dict[int, tuple[list[int], dict[str, int]]] = {}
    for e, started in zip(genomes, envs_started(genomes), strict=True):
        counts, by_variant = rows.setdefault(
            int(e["training_set_size"]), ([0, 0], dict.fromkeys(VARIANTS, 0))
        )
        counts[0] += 1
        counts[1] += int(started or 0)
        if counterfactual:
            fd = e["first_dominated"]
            where = None if fd is None else (int(fd[0]), int(fd[1]))
            for variant, n in envs_by_variant(len(e["envs"]), where).items():
                by_variant[variant] += n
    sizes = sorted(rows)
    return {
        "training_set_size": sizes,
        "genomes": [rows[n][0][0] for n in sizes],
        "envs_started": [rows[n][0][1] for n in sizes],
        "envs_by_variant": {v: [rows[n][1][v] for n in sizes] for v in VARIANTS}
        if counterfactual
        else None,
    }


def shaping_cost_table(run_dir: Path) -> dict[str, Any]:
    """The compact cost table of a finished Pareto-GA run (the robots) from its config.json,
    summary.json and events.jsonl: per conquest k the cumulative steps of every variant, CPU
    seconds and evaluations; per training-set size the environments evaluated per genome."""
    from evo_iupg.master.report import load_run

    run = load_run(Path(run_dir))
    where = str(run.run_dir / SUMMARY)
    s = run.summary
    if s is None:
        raise BadInput(f"{run.run_dir}: no {SUMMARY} (the run did not finish)")
    conquered = s.get("conquered")
    if not isinstance(conquered, list):
        raise BadInput(f"{where}: no conquered list (not a Pareto-GA run)")
    config = run.spec.get("config", {})
    stopping = s.get("stopping", run.spec.get("stopping"))
    steps = {v: [] for v in VARIANTS}
    for c in conquered:
        by_variant = _required(c, "steps_by_variant", where)
        for v in VARIANTS:
            steps[v].append(_required(by_variant, v, where))
    by_order = s.get("steps_by_order") or None
    # each order's steps when each environment was conquered: what was saveable at each
    # training-set size (an order not yet counted at a conquest had simulated nothing)
    at_conquest = (
        {"steps_by_order": {o: [c.get("steps_by_order", {}).get(o, 0) for c in conquered]
                            for o in by_order}}
        if by_order
        else {}
    )  # fmt: skip
    table = {
        "format": COST_FORMAT,
        "kind": "shaping",
        "task": s.get("task", run.spec.get("task")),
        "preset": s.get("preset", run.spec.get("preset")),
        "objectives": config.get("objectives"),
        "seed": s.get("seed", config.get("seed")),
        "stopping": stopping,
        "variant": _variant_of(stopping, where),
        "config": config,
        "success": bool(s.get("success")),
        "stop_reason": s.get("stop_reason"),
        "evaluations": _required(s, "evaluations", where),
        "steps_simulated": _required(s, "steps_simulated", where),
        "cpu_s": round(float(_required(s, "cpu_s", where)), 3),
        "front_history_sha256": s.get("front_history_sha256"),
        **{key: s.get(key) for key in RUN_TOTAL_KEYS},
        "objective_names": s.get("objective_names") or _objective_names(run.spec),
        "front_best": front_best(run.run_dir),
        "conquered": {
            "k": [_required(c, "k", where) for c in conquered],
            "evaluations": [_required(c, "evaluations", where) for c in conquered],
            "cpu_s": [round(float(_required(c, "cpu_s", where)), 3) for c in conquered],
            "steps": steps,
            **at_conquest,
        },
        "envs_per_genome": envs_per_genome(run.events),
        "steps_by_order": by_order,
        "pruners": _pruners(run.events, stopping, config),
        "epochs": _epochs(run.events, config),
    }
    return checked_shaping_table(table, str(run.run_dir))


def _epochs(events: list[dict[str, Any]], config: dict[str, Any]) -> dict[str, Any] | None:
    from evo_iupg.master.report import evaluations, steps_per_env_of

    steps_per_env = config.get("steps_per_env")
    if not isinstance(steps_per_env, int):
        steps_per_env = steps_per_env_of(evaluations(events))
    return epoch_rows(events, steps_per_env, str(config.get("dominance", "strict")))


def _pruners(events: list[dict[str, Any]], stopping: Any, config: dict[str, Any]) -> Any:
    steps_per_env = config.get("steps_per_env")
    if not isinstance(steps_per_env, int):
        return None
    rows = run_pruner_table(events, stopping, steps_per_env)
    return outcomes_to_json(rows) if rows else None


def _variant_of(stopping: Any, where: str) -> str:
    try:
        return Stopping.parse(str(stopping)).variant
    except ValueError:
        raise BadInput(f"{where}: unknown stopping {stopping!r}") from None


def _numbers(series: Any, n: int) -> bool:
    return (
        isinstance(series, list)
        and len(series) == n
        and all(isinstance(v, int | float) and not isinstance(v, bool) for v in series)
    )


def checked_shaping_table(table: Any, where: str) -> dict[str, Any]:
    """``table`` if it is a usable cost table of a Pareto-GA run, else BadInput naming
    ``where`` and the problem."""
    if not isinstance(table, dict):
        raise BadInput(f"{where}: not a cost table (not a JSON object)")
    missing = [k for k in SHAPING_KEYS if k not in table]
    if missing:
        raise BadInput(f"{where}: not a cost table (missing {', '.join(missing)})")
    if table["format"] != COST_FORMAT:
        raise BadInput(f"{where}: cost table format {table['format']!r}, not {COST_FORMAT}")
    if table["variant"] != _variant_of(table["stopping"], where):
        raise BadInput(f"{where}: variant {table['variant']!r} is not stopping {table['stopping']}")
    if not isinstance(table["config"], dict):
        raise BadInput(f"{where}: config is not a JSON object")
    if not isinstance(table["front_history_sha256"], str):
        raise BadInput(f"{where}: front_history_sha256 is missing")
    for key in RUN_TOTAL_KEYS:
        totals = table.get(key)
        if totals is not None and not (
            isinstance(totals, dict) and _numbers([totals.get(v) for v in VARIANTS], 4)
        ):
            raise BadInput(f"{where}: {key} is not a number for each of {', '.join(VARIANTS)}")
    by_order = table.get("steps_by_order")
    if by_order is not None and not (
        isinstance(by_order, dict) and by_order and _numbers(list(by_order.values()), len(by_order))
    ):
        raise BadInput(f"{where}: steps_by_order is not a number for each order")
    if table.get("pruners") is not None:
        try:
            outcomes_from_json(table["pruners"])
        except ValueError as exc:
            raise BadInput(f"{where}: pruners: {exc}") from None
    checked_epochs(table.get("epochs"), where)
    best, names = table.get("front_best"), table.get("objective_names")
    if best is not None and not _numbers(best, len(best)):
        raise BadInput(f"{where}: front_best is not a list of numbers")
    if names is not None and not (
        isinstance(names, list)
        and all(isinstance(n, str) for n in names)
        and (best is None or len(names) == len(best))
    ):
        raise BadInput(f"{where}: objective_names is not one name per objective")
    conquered = table["conquered"]
    if not isinstance(conquered, dict) or not isinstance(conquered.get("k"), list):
        raise BadInput(f"{where}: conquered is not an object with a k list")
    n = len(conquered["k"])
    if conquered["k"] != list(range(1, n + 1)):
        raise BadInput(f"{where}: conquered k is not 1, 2, ..., {n}")
    for key in ("evaluations", "cpu_s"):
        if not _numbers(conquered.get(key), n):
            raise BadInput(f"{where}: conquered {key} is not {n} numbers")
    steps = conquered.get("steps")
    if not isinstance(steps, dict) or not all(_numbers(steps.get(v), n) for v in VARIANTS):
        raise BadInput(f"{where}: conquered steps lacks {n} numbers for a variant")
    orders = conquered.get("steps_by_order")
    if orders is not None and not (
        isinstance(orders, dict) and all(_numbers(series, n) for series in orders.values())
    ):
        raise BadInput(f"{where}: conquered steps_by_order lacks {n} numbers for an order")
    envs = table["envs_per_genome"]
    if envs is not None:
        if not isinstance(envs, dict) or not isinstance(envs.get("training_set_size"), list):
            raise BadInput(f"{where}: envs_per_genome is not an object of lists")
        m = len(envs["training_set_size"])
        by_variant = envs.get("envs_by_variant")
        series = [envs.get(k) for k in ENVS_KEYS[:3]]
        if by_variant is not None:
            if not isinstance(by_variant, dict):
                raise BadInput(f"{where}: envs_by_variant is not an object")
            series += [by_variant.get(v) for v in VARIANTS]
        if not all(_numbers(s, m) for s in series):
            raise BadInput(f"{where}: envs_per_genome's lists are not {m} numbers each")
    return table


# ------------------------------------------------------- the cost file of any run
def run_cost_table(run_dir: Path) -> dict[str, Any]:
    """The compact cost table of a finished run directory, from its events: Fig. 7's table
    (:func:`cost_table`) for a crowding run, :func:`shaping_cost_table` for a Pareto-GA run."""
    summary = read_json(Path(run_dir) / SUMMARY)
    if isinstance(summary, dict) and "generations" in summary:
        return cost_table(Path(run_dir))
    return shaping_cost_table(Path(run_dir))


def write_cost_table(run_dir: Path) -> Path:
    """Write ``run_dir/cost.json``, the run's compact cost table: what ``evo report`` needs
    of the run besides summary.json, so the event log need not be kept. Returns its path."""
    path = Path(run_dir) / COST_FILE
    atomic_write_json(path, run_cost_table(run_dir))
    return path


def checked_cost_file(data: Any, where: str) -> dict[str, Any]:
    """A cost file of either kind, checked."""
    if isinstance(data, dict) and data.get("kind") == "shaping":
        return checked_shaping_table(data, where)
    if _is_table_like(data):
        return checked_table(data, where)
    raise BadInput(f"{where}: not a cost table")


def load_run_costs(run_dir: Path, cache: bool = True) -> dict[str, Any]:
    """The cost table of a finished run directory: its cost.json when that belongs to its
    summary.json (same front_history_sha256) and is whole, else rebuilt from events.jsonl (and,
    with ``cache``, written as cost.json if the directory is writable). BadInput when neither.
    A Pareto-GA table written before SAVEABLE_KEYS or EPOCH_KEYS existed is whole enough
    without its events (the report leaves those cells out) and is rebuilt where they are
    kept."""
    run_dir = Path(run_dir)
    if not run_dir.is_dir():
        raise BadInput(f"{run_dir}: run directory does not exist")
    summary = read_json(run_dir / SUMMARY)
    if not isinstance(summary, dict):
        raise BadInput(f"{run_dir / SUMMARY}: not a JSON object")
    path = run_dir / COST_FILE
    has_events = (run_dir / EVENTS).is_file()
    if path.is_file():
        table = checked_cost_file(read_json(path), str(path))
        epochs = table.get("epochs") or {}
        if table.get("kind") == "shaping":
            outdated = (
                not set(SAVEABLE_KEYS + EPOCH_KEYS) <= table.keys()
                or (bool(table["steps_by_order"]) and "steps_by_order" not in table["conquered"])
                or (bool(epochs) and not set(LATER_KEYS) <= epochs.keys())
            )
        else:  # a symreg table from before it carried every variant's cost
            outdated = "steps_by_variant" not in table
        if table["front_history_sha256"] == summary.get("front_history_sha256") and not (
            outdated and has_events
        ):
            return table
        if not has_events:
            raise BadInput(
                f"{path}: its front_history_sha256 is not {SUMMARY}'s (another run's cost "
                f"file?) and there is no {EVENTS} to rebuild it from"
            )
    elif not has_events:
        raise BadInput(f"{run_dir}: neither {COST_FILE} nor {EVENTS}: no costs to report")
    table = run_cost_table(run_dir)
    if cache:
        with contextlib.suppress(OSError):  # a read-only copy needs the table, not the file
            atomic_write_json(path, table)
    return table
