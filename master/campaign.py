"""``evo campaign PLAN.toml``: many runs from one plan, resumable, served run after run.

A plan names tasks, presets, seeds, stopping variants and ``--set`` overrides::

    seeds = [1, 2, 3]            # every entry's seeds, unless it names its own
    stopping = ["both"]          # default ["both"]
    preset = "tiny"              # default "paper", as for evo run
    set = { checkpoint_s = 30 }  # overrides of every entry (an entry's own `set` wins)
    [[runs]]
    task = "quadruped"
    preset = "medium"
    [[runs]]
    task = "arm"
    set = { objectives = "111" }
    seeds = [4]

Each ``[[runs]]`` entry is run once per seed and per stopping variant. The whole plan is
validated before anything runs (every run's config goes through the task's validation, as
``evo run --set`` does): a bad plan is :class:`BadInput`, one line naming the problem.

The campaign directory holds ``plan.toml`` (a copy), ``campaign.json`` (the index, rewritten
atomically after every change of a run's status), ``runs/<name>/`` (one run directory per run:
``<task>-<preset>-s<seed>-<stopping>``, with ``-<hash>`` of the ``set`` overrides when there are
any) and, with local workers, ``workers.log``. Running the same command again resumes: finished
runs are skipped, a run with a checkpoint resumes from it, a run directory without one is
started afresh, a failed run is tried again. A plan that only adds runs after the ones the
directory has grows the campaign; any other plan against the same directory is refused.

Runs are serial in-process (``--workers 0``), or served over Zenoh: the campaign master opens one
session, declares ``evo/campaign/<id>/current`` (which run is being served, ``current`` messages)
and serves each run with a :class:`~evo_iupg.master.service.MasterService` on that session under
the run id ``<id>-<k>``. ``evo-worker --campaign <id>`` follows it from run to run; the local
workers of ``--workers N`` are such followers too, started once for the whole campaign.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
import subprocess
import sys
import time
import tomllib
import traceback
import uuid
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import zenoh
from evo_iupg.common.core.config import flatten
from evo_iupg.common.core.errors import BadInput, RunFailed, debugging, one_line
from evo_iupg.common.core.jobs import STOPPING_NAMES
from evo_iupg.common.transport.membership import Members
from evo_iupg.common.transport.session import CampaignKeys, open_session, session_config
from evo_iupg.common.transport.wire import CampaignState, pack
from evo_iupg.master.analysis.costs import write_cost_table
from evo_iupg.master.analysis.formatting import counted
from evo_iupg.master.embedded import child_command, free_loopback_port, stop_workers
from evo_iupg.master.run import (
    RunSpec,
    checked_task,
    resolve_spec,
    run_serial,
    spec_from_run_dir,
)
from evo_iupg.master.rundir import (
    CHECKPOINT,
    CONFIG,
    LOCK,
    PREVIOUS_CHECKPOINT,
    SUMMARY,
    DirLock,
    RunDir,
    RunDirBusy,
    atomic_write_json,
    clear_directory,
    holder_of,
    path_safe,
    read_json,
)
from evo_iupg.master.service import MasterService

PLAN_KEYS = ("preset", "runs", "seeds", "set", "stopping")
ENTRY_KEYS = ("preset", "seeds", "set", "stopping", "task")
DEFAULT_STOPPING = ("both",)
DEFAULT_PRESET = "paper"  # as for evo run

INDEX = "campaign.json"
PLAN_COPY = "plan.toml"
RUNS_DIR = "runs"
WORKERS_LOG = "workers.log"  # the local workers' stderr

PENDING, RUNNING, DONE, FAILED = "pending", "running", "done", "failed"
INTERRUPTED = "interrupted"  # stopped with its checkpoint: the same command resumes it

FINISHED_MIN_S = 0.5  # after the last run, answer "finished" at least this long ...
FINISHED_WAIT_S = 30.0  # ... and until every follower has left, at most this long


# --------------------------------------------------------------------------- the plan
@dataclass(frozen=True)
class PlannedRun:
    index: int  # its number in the campaign, 1-based (its run id is <campaign id>-<index>)
    entry: int  # the [[runs]] table it comes from, 1-based
    name: str
    spec: RunSpec
    overrides: dict[str, Any]  # the entry's `set`, flattened and validated

    @property
    def dir(self) -> str:
        """The run directory, relative to the campaign directory."""
        return f"{RUNS_DIR}/{self.name}"


@dataclass(frozen=True)
class Plan:
    path: Path
    data: dict[str, Any]  # the parsed plan, as JSON has it (what the index stores)
    sha256: str  # of its canonical JSON: comments and layout do not count
    runs: list[PlannedRun]


def canonical_json(data: Any) -> str:
    return json.dumps(data, sort_keys=True, separators=(",", ":"), default=str)


def read_plan(path: Path) -> Plan:
    """Read and validate a plan file; BadInput (one line) names the first problem."""
    path = Path(path)
    try:
        raw = path.read_bytes()
    except FileNotFoundError:
        raise BadInput(f"{path}: no such plan file") from None
    except OSError as exc:
        raise BadInput(f"{path}: cannot read the plan ({exc.strerror or exc})") from None
    try:
        data = tomllib.loads(raw.decode("utf-8"))
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, RecursionError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BadInput(f"{path}: malformed plan: {first}") from None
    runs = expand_plan(data, str(path))
    text = canonical_json(data)
    return Plan(path, json.loads(text), hashlib.sha256(text.encode()).hexdigest(), runs)


def overrides_hash(overrides: Mapping[str, Any]) -> str:
    """A short stable hash of validated overrides (their typed values, not their spelling)."""
    return hashlib.sha256(canonical_json(dict(overrides)).encode()).hexdigest()[:8]


def expand_plan(data: Mapping[str, Any], where: str) -> list[PlannedRun]:
    """Every run of a parsed plan, validated; BadInput ``"<where>: <problem>"`` otherwise."""

    def bad(message: str) -> BadInput:
        return BadInput(f"{where}: {message}")

    _check_keys(data, PLAN_KEYS, "", bad)
    entries = data.get("runs")
    if not entries:
        raise bad('no [[runs]] entries (each names a task: [[runs]] task = "quadruped")')
    if not isinstance(entries, list) or not all(isinstance(e, dict) for e in entries):
        raise bad("runs must be [[runs]] tables")
    seeds_all = _seeds(data["seeds"], "", bad) if "seeds" in data else None
    stopping_all = _stopping(data["stopping"], "", bad) if "stopping" in data else None
    preset_all = _string(data.get("preset", DEFAULT_PRESET), "", "preset", bad)
    set_all = _overrides(data.get("set", {}), "", bad)
    runs: list[PlannedRun] = []
    names: dict[str, str] = {}  # name -> the entry that made it
    configs: dict[str, str] = {}  # canonical resolved spec -> name
    for number, entry in enumerate(entries, 1):
        task = entry.get("task")
        label = f"[[runs]] #{number}" + (f" ({task})" if isinstance(task, str) else "")
        prefix = f"{label}: "
        _check_keys(entry, ENTRY_KEYS, prefix, bad)
        if "task" not in entry:
            raise bad(f'{prefix}no task (task = "quadruped", "arm", "symreg" or module:Class)')
        task = _string(task, prefix, "task", bad)
        preset = _string(entry.get("preset", preset_all), prefix, "preset", bad)
        seeds = _seeds(entry["seeds"], prefix, bad) if "seeds" in entry else seeds_all
        if seeds is None:
            raise bad(f"{prefix}no seeds (seeds = [1, 2, 3] at the top or in the entry)")
        stoppings = (
            _stopping(entry["stopping"], prefix, bad)
            if "stopping" in entry
            else (stopping_all or list(DEFAULT_STOPPING))
        )
        overrides = {**set_all, **_overrides(entry.get("set", {}), prefix, bad)}
        for seed in seeds:
            for stopping in stoppings:
                try:
                    spec = resolve_spec(task, preset, stopping, None, overrides, seed)
                    checked_task(spec).close()  # what only the task and its search refuse
                except BadInput as exc:
                    raise bad(f"{prefix}{exc}") from None
                valid = {key: spec.config[key] for key in sorted(overrides)}
                name = f"{path_safe(task)}-{path_safe(preset)}-s{seed}-{stopping}"
                if valid:
                    name += f"-{overrides_hash(valid)}"
                if name in names:
                    raise bad(f"{prefix}run {name} is already in the plan ({names[name]})")
                same = configs.get(canonical_json(spec.to_json()))
                if same is not None:
                    raise bad(f"{prefix}run {name} is the same run as {same} (identical config)")
                names[name] = label
                configs[canonical_json(spec.to_json())] = name
                runs.append(PlannedRun(len(runs) + 1, number, name, spec, valid))
    return runs


def _check_keys(
    table: Mapping[str, Any], known: tuple[str, ...], prefix: str, bad: Callable
) -> None:
    for key in table:
        if key not in known:
            raise bad(f"{prefix}unknown key '{key}' (known: {', '.join(known)})")


def _string(value: Any, prefix: str, key: str, bad: Callable) -> str:
    if not isinstance(value, str) or not value:
        raise bad(f"{prefix}{key} must be a non-empty string, not {value!r}")
    return value


def _seeds(value: Any, prefix: str, bad: Callable) -> list[int]:
    if not isinstance(value, list):
        raise bad(f"{prefix}seeds must be a list of integers (seeds = [1, 2, 3]), not {value!r}")
    if not value:
        raise bad(f"{prefix}seeds is empty: give at least one seed")
    seen: set[int] = set()
    for seed in value:
        if isinstance(seed, bool) or not isinstance(seed, int) or seed < 0:
            raise bad(f"{prefix}seeds: {seed!r} is not a non-negative integer")
        if seed in seen:
            raise bad(f"{prefix}seeds: {seed} is given twice")
        seen.add(seed)
    return list(value)


def _stopping(value: Any, prefix: str, bad: Callable) -> list[str]:
    if not isinstance(value, list):
        raise bad(f'{prefix}stopping must be a list (stopping = ["both", "none"]), not {value!r}')
    if not value:
        raise bad(f"{prefix}stopping is empty: give at least one of {', '.join(STOPPING_NAMES)}")
    for name in value:
        if name not in STOPPING_NAMES:
            raise bad(f"{prefix}stopping: {name!r} is not one of {', '.join(STOPPING_NAMES)}")
    if len(set(value)) < len(value):
        raise bad(f"{prefix}stopping: a variant is given twice")
    return list(value)


def _overrides(value: Any, prefix: str, bad: Callable) -> dict[str, Any]:
    if not isinstance(value, dict):
        raise bad(f'{prefix}set must be a table (set = {{ objectives = "111" }}), not {value!r}')
    flat = flatten(value)
    if "seed" in flat:
        raise bad(f"{prefix}set: the seed is chosen by seeds, not by set")
    return flat


def plan_difference(old: Any, new: Any, path: str = "plan") -> str | None:
    """The first place two parsed plans differ, in words; None when they are equal."""
    if isinstance(old, dict) and isinstance(new, dict):
        for key in sorted(set(old) | set(new)):
            where = f"{path}.{key}" if path else key
            if key not in old:
                return f"{where} is new"
            if key not in new:
                return f"{where} is gone"
            found = plan_difference(old[key], new[key], where)
            if found:
                return found
        return None
    if isinstance(old, list) and isinstance(new, list):
        for i, (a, b) in enumerate(zip(old, new, strict=False)):
            found = plan_difference(a, b, f"{path} #{i + 1}")
            if found:
                return found
        if len(old) != len(new):
            return f"{path} has {len(new)} entries, it had {len(old)}"
        return None
    if old != new or type(old) is not type(new):
        return f"{path} is {new!r}, it was {old!r}"
    return None


# --------------------------------------------------------------------------- the index
def default_out_dir(plan_path: Path) -> Path:
    return Path(f"campaign-{path_safe(Path(plan_path).stem)}")


def has_checkpoint(run_dir: Path) -> bool:
    return (run_dir / CONFIG).is_file() and (
        (run_dir / CHECKPOINT).exists() or (run_dir / PREVIOUS_CHECKPOINT).exists()
    )


class CampaignIndex:
    """``campaign.json``: the plan, its hash, and every run with its status and summary."""

    def __init__(self, out: Path, plan: Plan, campaign_id: str | None) -> None:
        self.out = Path(out)
        self.path = self.out / INDEX
        self.plan = plan
        self.added: list[str] = []  # runs a grown plan added to an existing campaign
        if self.path.exists():
            self.data = self._existing(campaign_id)
        else:
            self.data = self._create(campaign_id)

    def _existing(self, campaign_id: str | None) -> dict[str, Any]:
        data = read_json(self.path)
        try:
            stored_sha, stored_plan = data["plan_sha256"], data["plan"]
            stored_id, runs = str(data["campaign_id"]), data["runs"]
            names = [r["name"] for r in runs]
        except (KeyError, TypeError) as exc:
            raise BadInput(f"{self.path}: not a campaign index ({exc!r} missing)") from None
        if campaign_id is not None and campaign_id != stored_id:
            raise BadInput(
                f"{self.out}: its campaign id is {stored_id!r}, not {campaign_id!r} "
                "(drop --campaign-id to keep it)"
            )
        planned = [r.name for r in self.plan.runs]
        if stored_sha != self.plan.sha256:
            if len(planned) > len(names) and planned[: len(names)] == names:
                return self._grown(data)
            diff = plan_difference(stored_plan, self.plan.data) or "it hashes differently"
            raise BadInput(
                f"{self.out}: holds a campaign of another plan ({diff}); run the plan it was "
                f"started with ({self.out / PLAN_COPY}), give another --out, or only add runs "
                "after the ones it has (seeds at the end of the last [[runs]]'s own seeds, or "
                "new [[runs]] at the end)"
            )
        if names != planned:
            raise BadInput(
                f"{self.path}: lists runs {', '.join(names)}, but the plan now makes "
                f"{', '.join(planned)} (the task's presets changed?)"
            )
        return data

    def _grown(self, data: dict[str, Any]) -> dict[str, Any]:
        """The index of a campaign whose plan now adds runs after every run it had: those
        keep their entries, status and directories (a run's name holds its whole config, so
        equal names are equal runs); the new ones are pending. Written by :meth:`grow`, once
        the command has nothing left to refuse."""
        cid = str(data["campaign_id"])
        new = self.plan.runs[len(data["runs"]) :]
        self.added = [r.name for r in new]
        data["runs"].extend(_index_entry(cid, r) for r in new)
        data["plan"], data["plan_sha256"] = self.plan.data, self.plan.sha256
        data["plan_file"] = str(self.plan.path)
        return data

    def grow(self) -> None:
        """Write the grown index and replace the plan copy (nothing to do if none grew)."""
        if self.added:
            self._copy_plan()
            atomic_write_json(self.path, self.data)

    def _copy_plan(self) -> None:
        copy = self.out / PLAN_COPY
        if not (copy.exists() and copy.samefile(self.plan.path)):
            shutil.copyfile(self.plan.path, copy)

    def _create(self, campaign_id: str | None) -> dict[str, Any]:
        if self.out.exists() and not self.out.is_dir():
            raise BadInput(f"--out {self.out}: exists and is not a directory")
        # a directory holding nothing but the plan itself may become its campaign directory
        if self.out.is_dir() and any(
            not p.samefile(self.plan.path)
            for p in self.out.iterdir()
            if p.exists() and p.name != LOCK
        ):
            raise BadInput(f"--out {self.out}: holds something else (no {INDEX} there)")
        cid = path_safe(self.out.resolve().name) if campaign_id is None else campaign_id
        CampaignKeys(cid)  # BadInput for an unusable id
        try:
            self.out.mkdir(parents=True, exist_ok=True)
        except OSError as exc:
            raise BadInput(f"--out {self.out}: cannot create it ({exc.strerror or exc})") from None
        self._copy_plan()
        data = {
            "campaign_id": cid,
            "plan": self.plan.data,
            "plan_sha256": self.plan.sha256,
            "plan_file": str(self.plan.path),
            "runs": [_index_entry(cid, r) for r in self.plan.runs],
        }
        atomic_write_json(self.path, data)
        return data

    @property
    def campaign_id(self) -> str:
        return str(self.data["campaign_id"])

    @property
    def runs(self) -> list[dict[str, Any]]:
        return self.data["runs"]

    def count(self, status: str) -> int:
        return sum(1 for r in self.runs if r["status"] == status)

    def rerun_indices(self, names: Sequence[str]) -> list[int]:
        """The runs named to be run again from scratch (``--rerun``); BadInput for a name that
        is not a run of this campaign."""
        where = {r["name"]: i for i, r in enumerate(self.runs)}
        unknown = [n for n in names if n not in where]
        if unknown:
            raise BadInput(
                f"--rerun {unknown[0]}: not a run of this campaign (its runs: "
                f"{', '.join(r['name'] for r in self.runs)})"
            )
        return sorted({where[n] for n in names})

    def set_status(
        self,
        i: int,
        status: str,
        summary: dict[str, Any] | None = None,
        error: str | None = None,
    ) -> None:
        entry = self.runs[i]
        entry["status"], entry["summary"], entry["error"] = status, summary, error
        atomic_write_json(self.path, self.data)


def _index_entry(campaign_id: str, r: PlannedRun) -> dict[str, Any]:
    """A planned run as the index lists it, not yet run."""
    return {
        "name": r.name,
        "run_id": f"{campaign_id}-{r.index}",
        "task": r.spec.task_name,
        "preset": r.spec.preset,
        "seed": r.spec.seed,
        "stopping": r.spec.stopping.name,
        "set": r.overrides,
        "dir": r.dir,
        "status": PENDING,
        "summary": None,
        "error": None,
    }


# --------------------------------------------------------------------------- runners
class SerialRunner:
    """Every run in this process, synchronously (``--workers 0``)."""

    def __init__(self, show_progress: bool) -> None:
        self.show_progress = show_progress

    def run(self, index: int, spec: RunSpec, out: Path, resume: bool) -> None:
        run_serial(spec, out, show_progress=self.show_progress, resume=resume)

    def finish(self) -> None:
        pass

    def close(self) -> None:
        pass


@dataclass(frozen=True)
class Serving:
    """How a campaign is served over Zenoh: endpoints as for evo-master, and local workers."""

    listen: tuple[str, ...] = ()
    connect: tuple[str, ...] = ()
    zenoh_config: Path | None = None
    mode: str = "peer"
    lease_ms: int | None = None
    local_workers: int = 0


def local_worker_command(campaign_id: str, endpoint: str, index: int) -> list[str]:
    """A local follower of the campaign that ends when this process does."""
    args = ["worker", "--campaign", campaign_id, "--connect", endpoint]
    return child_command([*args, "--id", f"local{index}-{os.getpid()}"])


class ServiceRunner:
    """One Zenoh session for the whole campaign: the ``current`` queryable, and each run's
    :class:`MasterService` on it in turn. Local workers (``--workers N``) are followers of
    the campaign started once, on a loopback endpoint of their own."""

    def __init__(self, campaign_id: str, total: int, serving: Serving, out: Path, show: bool):
        self.keys = CampaignKeys(campaign_id)
        self.total = total
        self.show_progress = show
        self.incarnation = uuid.uuid4().hex[:12]
        listen = list(serving.listen)
        local = None
        if serving.local_workers:
            local = f"tcp/127.0.0.1:{free_loopback_port()}"
            listen.append(local)
        config = session_config(
            serving.mode, listen, list(serving.connect), serving.zenoh_config, serving.lease_ms
        )
        self._followers = Members()
        self._answer = b""
        self.set_current(None)
        self.session = open_session(config)
        self._entities = [
            self.session.declare_queryable(self.keys.current, self._on_current),
            self.session.liveliness().declare_subscriber(
                self.keys.workers, self._on_liveliness, history=True
            ),
        ]
        self.procs: list[subprocess.Popen] = []
        self._log = None
        if local is not None:
            self._log = open(Path(out) / WORKERS_LOG, "ab")  # noqa: SIM115 - closed in close()
            for i in range(serving.local_workers):
                self.procs.append(
                    subprocess.Popen(
                        local_worker_command(campaign_id, local, i),
                        stdout=subprocess.DEVNULL,
                        stderr=self._log,
                        start_new_session=True,  # Ctrl-C is the master's to handle
                    )
                )
        self._finished = False

    def set_current(self, run_id: str | None, position: int = 0, finished: bool = False) -> None:
        state = CampaignState(run_id, finished, self.incarnation, position, self.total)
        # one immutable bytes object, swapped whole: the callback thread reads it as is
        self._answer = pack(state, self.keys.campaign_id)

    def _on_current(self, query: Any) -> None:
        with query:
            query.reply(query.key_expr, self._answer)

    def _on_liveliness(self, sample: Any) -> None:
        self._followers.update(str(sample.key_expr), sample.kind != zenoh.SampleKind.DELETE)

    def followers(self) -> int:
        return len(self._followers)

    def run(self, index: int, spec: RunSpec, out: Path, resume: bool) -> None:
        keys = self.keys.run_keys(index)
        service = MasterService(
            spec,
            out,
            keys,
            None,
            resume=resume,
            show_progress=self.show_progress,
            session=self.session,
        )
        try:
            self.set_current(keys.run_id, index)
            service.run()
        finally:
            self.set_current(None)
            service.close()

    def finish(self) -> None:
        """Tell followers the campaign is finished, until they have all left (bounded)."""
        self.set_current(None, finished=True)
        self._finished = True
        start = time.monotonic()
        while time.monotonic() - start < FINISHED_WAIT_S:
            if time.monotonic() - start >= FINISHED_MIN_S and self.followers() == 0:
                break
            time.sleep(0.05)

    def close(self) -> None:
        try:
            # told "finished", the local workers exit by themselves; else stop them now
            stop_workers(self.procs, grace_s=5.0 if self._finished else 0.0)
        finally:
            try:
                self.session.close()
            finally:
                if self._log is not None:
                    self._log.close()


# --------------------------------------------------------------------------- the loop
@dataclass
class Outcome:
    index_path: Path
    total: int
    done: int
    failed: list[tuple[str, str]]  # (run name, error)


def _say(show: bool, text: str) -> None:
    if show:
        print(text, file=sys.stderr, flush=True)


def run_campaign(
    plan: Plan,
    out: Path,
    campaign_id: str | None = None,
    serving: Serving | None = None,
    show_progress: bool = True,
    rerun: Sequence[str] = (),
) -> Outcome:
    """Run (or resume) every run of ``plan`` not done yet in the campaign directory ``out``.
    ``serving`` None: serially in this process; else over Zenoh as it says. The campaign
    directory is this process's alone (its lock) from before anything in it is read."""
    out = Path(out)
    lock = DirLock.acquire(out, "campaign directory")
    try:
        return _run_campaign(plan, out, campaign_id, serving, show_progress, rerun)
    finally:
        lock.release()


def _run_campaign(
    plan: Plan,
    out: Path,
    campaign_id: str | None,
    serving: Serving | None,
    show_progress: bool,
    rerun: Sequence[str],
) -> Outcome:
    index = CampaignIndex(out, plan, campaign_id)
    again = index.rerun_indices(rerun)  # all named runs checked before anything is written
    _refuse_runs_in_use(index, again)
    if index.added:
        index.grow()
        _say(
            show_progress,
            f"campaign {index.campaign_id}: the plan adds {counted(len(index.added), 'run')} "
            f"after the {len(index.runs) - len(index.added)} it had: {', '.join(index.added)}",
        )
    for i in again:  # all named runs checked before any is cleared
        _clear_run(index.out / index.runs[i]["dir"])
        index.set_status(i, PENDING)
        _say(show_progress, f"campaign {index.campaign_id}: {index.runs[i]['name']} runs again")
    cid = index.campaign_id
    total = len(plan.runs)
    todo = [i for i, r in enumerate(index.runs) if r["status"] != DONE]
    _say(
        show_progress,
        f"campaign {cid}: {counted(total, 'run')} in {out} ({total - len(todo)} done, "
        f"{len(todo)} to run)",
    )
    runner: SerialRunner | ServiceRunner
    if serving is None:
        runner = SerialRunner(show_progress)
    else:
        runner = ServiceRunner(cid, total, serving, out, show_progress)
        for endpoint in serving.listen:
            _say(
                show_progress,
                f"campaign {cid}: listening on {endpoint}; remote workers: "
                f"evo-worker --campaign {cid} --connect {endpoint}",
            )
    ok = False
    try:
        for i in todo:
            _run_one(index, plan.runs[i], i, runner, show_progress)
        runner.finish()
        ok = True
    finally:
        if not ok:
            _say(show_progress, f"campaign {cid}: stopped; run the same command to resume")
        runner.close()
    failed = [(r["name"], str(r["error"])) for r in index.runs if r["status"] == FAILED]
    return Outcome(index.path, total, index.count(DONE), failed)


def _refuse_runs_in_use(index: CampaignIndex, again: Sequence[int]) -> None:
    """RunDirBusy, before anything is written, if another process writes a run this
    campaign would run or clear (an ``evo run --resume`` of it, say)."""
    for i, entry in enumerate(index.runs):
        if entry["status"] == DONE and i not in again:
            continue
        run_dir = index.out / entry["dir"]
        holder = holder_of(run_dir)
        if holder is not None:
            raise RunDirBusy(
                f"{run_dir}: run {entry['name']} is in use by {holder}; one process writes a "
                "run at a time: wait for that one to end (or stop it), then run the campaign again"
            )


def _clear_run(run_dir: Path) -> None:
    """Empty ``run_dir`` (a run run again from scratch), holding its lock meanwhile."""
    if not run_dir.is_dir():
        return
    lock = DirLock.acquire(run_dir, "run directory", create=False)
    try:
        clear_directory(run_dir)
    finally:
        lock.release()


def _run_one(
    index: CampaignIndex,
    planned: PlannedRun,
    i: int,
    runner: SerialRunner | ServiceRunner,
    show: bool,
) -> None:
    """Run (or resume) one run of the campaign, holding its run directory (its lock: a run
    another process writes is refused) from before it is looked at until its cost table."""
    RunDir.latest = None  # an interrupt from now on is of this run, not of the one before
    lock = DirLock.acquire(index.out / index.runs[i]["dir"], "run directory")
    try:
        _run_held(index, planned, i, runner, show)
    finally:
        lock.release()


def _run_held(
    index: CampaignIndex,
    planned: PlannedRun,
    i: int,
    runner: SerialRunner | ServiceRunner,
    show: bool,
) -> None:
    entry = index.runs[i]
    run_dir = index.out / entry["dir"]
    resume = has_checkpoint(run_dir)
    if not resume:  # started, but killed before its first checkpoint (or not yet started)
        clear_directory(run_dir)
    done, failed = index.count(DONE), index.count(FAILED)
    index.set_status(i, RUNNING)
    _say(
        show,
        f"campaign {index.campaign_id}: run {planned.index}/{len(index.runs)} {planned.name} "
        f"({'resuming' if resume else 'starting'}; {done} done, {failed} failed so far)",
    )
    try:
        # a resumed run continues as it was configured (its config.json)
        spec = spec_from_run_dir(run_dir) if resume else planned.spec
        runner.run(planned.index, spec, run_dir, resume)
    except KeyboardInterrupt:  # what a monitor reads in campaign.json is then the truth
        index.set_status(i, INTERRUPTED)
        raise
    except (BadInput, RunFailed) as exc:
        _failed(index, i, run_dir, str(exc))
    except Exception as exc:  # a bug or a task that raises: this run fails, the campaign goes on
        if debugging():
            traceback.print_exc()
        _failed(index, i, run_dir, f"internal error: {one_line(exc)}")
    else:
        summary = read_json(run_dir / SUMMARY)
        try:  # the compact table the campaign report reads (no events)
            write_cost_table(run_dir)
        except BadInput as exc:  # the run is done whatever its table: the report rebuilds it
            print(f"{run_dir}: no cost table written ({exc})", flush=True)
        _store_hypervolume(run_dir)
        index.set_status(i, DONE, summary=summary)
        print(
            f"{run_dir}: done, success={summary['success']} ({summary['stop_reason']}) "
            f"evaluations={summary['evaluations']} steps={summary['steps_simulated']} "
            f"(no stopping: {summary['steps_by_variant']['ws0bs0']})",
            flush=True,
        )


def _store_hypervolume(run_dir: Path) -> None:
    """The front's hypervolume after every change (hypervolume.json, a few numbers per change):
    kept with the compact data, which holds no events to replay it from."""
    from evo_iupg.master.api import open_run
    from evo_iupg.master.report import write_hypervolume

    try:
        run = open_run(run_dir)
        if run.hmax is not None and run.front_history:
            write_hypervolume(run)
    except BadInput as exc:  # the run is done whatever its figures: the report redraws them
        print(f"{run_dir}: no hypervolume written ({exc})", flush=True)


def _failed(index: CampaignIndex, i: int, run_dir: Path, error: str) -> None:
    index.set_status(i, FAILED, error=error)
    print(f"{run_dir}: failed: {error}", flush=True)
