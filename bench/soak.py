"""Soak: a long quadruped run with churn, then the invariants and the resource figures.

A real ``evo-master`` and ``--workers`` real ``evo-worker`` processes on loopback. Every
``--worker-kill-s`` a worker chosen by a seeded ``numpy.random.Generator`` is SIGKILLed and a new
one (a new id) started; every ``--master-kill-s`` the master is SIGKILLed and resumed
(``evo-master --resume RUN_DIR``, same run id and endpoint). At the end the master gets SIGINT
(it writes its checkpoint and summary) and the workers are stopped. Then, from the run
directory (events.jsonl, summary.json, the final checkpoint) and the samples taken along the
way (/proc/<pid>/status VmRSS and /proc/<pid>/fd of the master and every live worker, the sizes
of events.jsonl and checkpoint.pkl), it checks:

- every evaluation logged once: as many evaluation events as the summary's ``evaluations``,
  numbered 1..N, no job id (so no (job_id, attempt)) twice; no genome evaluated twice on one
  environment (at most one init/child evaluation per genome, one re-evaluation per genome and
  epoch); the resume events' counts match the log before them;
- no job lost: every genome the GA created is evaluated once or still out at the end (a job in
  flight, in the retry queue, or an initial genome not yet issued); every requeued job is
  finished (a later accepted evaluation of its genome with a higher attempt), still out at the
  end, or void (its epoch ended: a shaping event after the requeue, or its genome was made stale
  by one before); every requeue is logged (as many requeue events as ``requeued_jobs``, those
  a resumed master issues again included); with no shaping the attempts add up exactly
  (accepted attempts + those still out = requeued_jobs + void_stops);
- RSS flat after warm-up (growth < 10 % per process lineage, a replaced worker being a new
  lineage; the master also across its incarnations), open fds flat, the event log growing with
  the evaluations (bytes per evaluation constant) and the checkpoint not growing with them;
- no stall (evaluations keep coming while the master is up), every resume recovers, no process
  exits by itself.

It prints a compact table and writes the figures as JSON (``--out-json``); exit status 1 when
an invariant fails. Not part of the test suite (tests/test_soak.py runs a 60 s version):

    python bench/soak.py                            # 30 minutes, 3 workers
    python bench/soak.py --minutes 10 --out-json soak.json

Only the processes it started are ever signalled, by pid.
"""

from __future__ import annotations

import argparse
import contextlib
import io
import json
import os
import resource
import signal
import statistics
import subprocess
import sys
import tempfile
import time
import uuid
from collections import Counter, defaultdict
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.rundir import (
    CHECKPOINT,
    EVALUATION_MARK,
    EVENTS,
    SUMMARY,
    read_checkpoint,
    read_events,
)

CLK_TCK = os.sysconf("SC_CLK_TCK")
_FALLBACK = {
    "evo-master": [
        sys.executable,
        "-c",
        "import sys; from evo_iupg.master.cli import master_main; sys.exit(master_main())",
    ],
    "evo-worker": [sys.executable, "-m", "evo_iupg.master.cli", "worker"],
}


def command(name: str) -> list[str]:
    """The console script next to this interpreter (as a user calls it)."""
    script = Path(sys.executable).with_name(name)
    return [str(script)] if script.exists() else list(_FALLBACK[name])


# ------------------------------------------------------------------------------ /proc
def proc_sample(pid: int) -> tuple[int, int, int] | None:
    """(VmRSS in kB, open fds, CPU ticks) of a live process; None once it is gone."""
    try:
        rss = 0
        with open(f"/proc/{pid}/status") as fh:
            for line in fh:
                if line.startswith("VmRSS:"):
                    rss = int(line.split()[1])
                    break
        fds = len(os.listdir(f"/proc/{pid}/fd"))
        with open(f"/proc/{pid}/stat") as fh:
            rest = fh.read().rsplit(")", 1)[1].split()
        ticks = int(rest[11]) + int(rest[12])  # utime + stime
    except (OSError, IndexError, ValueError):
        return None
    if rss == 0:  # a zombie has no VmRSS line
        return None
    return rss, fds, ticks


def machine_ticks() -> tuple[int, int]:
    """(busy, total) CPU ticks of the whole machine."""
    with open("/proc/stat") as fh:
        parts = [int(x) for x in fh.readline().split()[1:9]]
    user, nice, system, idle, iowait, irq, softirq, steal = parts
    busy = user + nice + system + irq + softirq + steal
    return busy, busy + idle + iowait


def loadavg() -> float:
    with open("/proc/loadavg") as fh:
        return float(fh.read().split()[0])


def count_evaluations(path: Path, upto: int | None = None) -> int:
    """Evaluation events among the complete lines of ``path`` (its first ``upto`` bytes)."""
    try:
        with open(path, "rb") as fh:
            data = fh.read() if upto is None else fh.read(upto)
    except FileNotFoundError:
        return 0
    return data[: data.rfind(b"\n") + 1].count(EVALUATION_MARK)


def tail_evaluation_wall_s(path: Path, offset: int) -> float:
    """Worker seconds of the evaluations logged after ``offset`` (a resume cuts them)."""
    with open(path, "rb") as fh:
        fh.seek(offset)
        data = fh.read()
    total = 0.0
    for line in data.split(b"\n"):
        if EVALUATION_MARK in line:
            with contextlib.suppress(ValueError, KeyError):
                total += float(json.loads(line)["wall_s"])
    return total


def file_size(path: Path) -> int:
    try:
        return path.stat().st_size
    except FileNotFoundError:
        return 0


# ------------------------------------------------------------------------------ processes
@dataclass
class Proc:
    role: str  # "master" or "worker"
    name: str
    popen: subprocess.Popen
    started: float  # soak time
    log: Path
    killed_at: float | None = None
    exited_at: float | None = None
    returncode: int | None = None
    #: (soak time, age, rss kB, fds, cpu ticks)
    samples: list[tuple[float, float, int, int, int]] = field(default_factory=list)

    @property
    def pid(self) -> int:
        return self.popen.pid

    def alive(self) -> bool:
        return self.killed_at is None and self.popen.poll() is None


SOAK_BATCH = 2  # the workers' --max-batch


@dataclass
class Restart:
    index: int
    killed_at: float
    started_at: float = 0.0
    recovered_at: float | None = None
    evaluations_at_kill: int = 0  # in the log when the master died
    checkpoint_evaluations: int = 0  # what the resume restarts from
    log_bytes_at_kill: int = 0
    prefix_evaluations: int = 0  # evaluation events in the log before the checkpoint's offset
    stalled: bool = False  # no evaluation for stall_s after the resume
    cut_eval_wall_s: float = 0.0  # worker time of the evaluations after the offset (redone)


class Soak:
    def __init__(self, opts: argparse.Namespace) -> None:
        self.o = opts
        self.rng = np.random.default_rng(opts.seed)
        self.dir = Path(opts.out) if opts.out else Path(tempfile.mkdtemp(prefix="evo-soak-"))
        self.dir.mkdir(parents=True, exist_ok=True)
        self.run_dir = self.dir / "run"
        self.logs = self.dir / "logs"
        self.logs.mkdir(exist_ok=True)
        self.events_path = self.run_dir / EVENTS
        self.run_id = f"soak-{opts.seed}-{uuid.uuid4().hex[:6]}"
        self.endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
        self.procs: list[Proc] = []
        self.master: Proc | None = None
        self.workers: list[Proc] = []
        self.worker_kills: list[dict[str, Any]] = []
        self.restarts: list[Restart] = []
        self.unexpected: list[str] = []
        self.stalls: list[dict[str, float]] = []
        #: (soak time, evaluations in the log, log bytes, checkpoint bytes, load average)
        self.files: list[tuple[float, int, int, int, float]] = []
        self.t0 = 0.0
        self._n_workers = 0
        self._n_masters = 0

    def now(self) -> float:
        return time.monotonic() - self.t0

    def say(self, text: str) -> None:
        if not self.o.quiet:
            print(f"[{self.now():7.1f} s] {text}", flush=True)

    # ------------------------------------------------------------------ starting
    def _spawn(self, role: str, name: str, args: list[str]) -> Proc:
        log = self.logs / f"{name}.log"
        with open(log, "ab") as fh:
            popen = subprocess.Popen(
                args,
                stdout=fh,
                stderr=subprocess.STDOUT,
                stdin=subprocess.DEVNULL,
                start_new_session=True,  # a Ctrl-C of the soak is the soak's to handle
            )
        proc = Proc(role, name, popen, self.now(), log)
        self.procs.append(proc)
        return proc

    def start_master(self, resume: bool) -> Proc:
        self._n_masters += 1
        args = [*command("evo-master"), "quadruped", "--run-id", self.run_id]
        args += ["--listen", self.endpoint, "--quiet"]
        if resume:
            args += ["--resume", str(self.run_dir)]
        else:
            args += ["--preset", self.o.preset, "--seed", str(self.o.seed)]
            args += ["--out", str(self.run_dir)]
            sets = [
                f"budget.evaluations={self.o.budget_evaluations}",
                "budget.wall_s=0",
                "budget.cpu_s=0",
                f"checkpoint_s={self.o.checkpoint_s}",
                f"thresholds={self.o.thresholds}",
                *self.o.set,
            ]
            for s in sets:
                args += ["--set", s]
        self.master = self._spawn("master", f"master-{self._n_masters}", args)
        return self.master

    def start_worker(self) -> Proc:
        self._n_workers += 1
        name = f"w{self._n_workers}"
        args = [*command("evo-worker"), "--run-id", self.run_id, "--connect", self.endpoint]
        # batches of at most SOAK_BATCH: batching is exercised (a fast machine makes these
        # jobs cheaper than a worker's 10 ms batch) and "jobs held per worker" stays tight
        args += ["--id", name, "--max-batch", str(SOAK_BATCH)]
        proc = self._spawn("worker", name, args)
        self.workers.append(proc)
        return proc

    def _sigkill(self, proc: Proc) -> None:
        s = proc_sample(proc.pid)  # its last figures, just before it goes
        if s is not None:
            now = self.now()
            proc.samples.append((now, now - proc.started, *s))
        proc.killed_at = self.now()
        with contextlib.suppress(ProcessLookupError):
            os.kill(proc.pid, signal.SIGKILL)
        proc.returncode = proc.popen.wait(timeout=30)
        proc.exited_at = self.now()

    # ------------------------------------------------------------------ churn
    def kill_a_worker(self) -> None:
        live = [w for w in self.workers if w.alive()]
        if not live:
            return
        victim = live[int(self.rng.integers(len(live)))]
        self._sigkill(victim)
        fresh = self.start_worker()
        self.worker_kills.append(
            {"t": round(victim.killed_at or 0.0, 2), "killed": victim.name, "started": fresh.name}
        )
        self.say(f"SIGKILL worker {victim.name} (pid {victim.pid}), started {fresh.name}")

    def restart_master(self) -> None:
        assert self.master is not None
        r = Restart(index=len(self.restarts) + 1, killed_at=self.now())
        self._sigkill(self.master)
        r.killed_at = self.master.killed_at or r.killed_at
        r.log_bytes_at_kill = file_size(self.events_path)
        r.evaluations_at_kill = count_evaluations(self.events_path)
        # the checkpoint the resumed master will start from (the same choice it makes)
        with contextlib.redirect_stderr(io.StringIO()):
            state = read_checkpoint(self.run_dir)
        search = state["search"]
        r.checkpoint_evaluations = int(search.counters.evaluations)
        offset = int(state["events_offset"])
        r.prefix_evaluations = count_evaluations(self.events_path, offset)
        r.cut_eval_wall_s = tail_evaluation_wall_s(self.events_path, offset)
        time.sleep(self.o.master_down_s)
        r.started_at = self.now()
        self.start_master(resume=True)
        self.restarts.append(r)
        lost = r.evaluations_at_kill - r.checkpoint_evaluations
        self.say(
            f"SIGKILL master, resumed from the checkpoint at {r.checkpoint_evaluations} "
            f"evaluations ({lost} logged after it are redone)"
        )

    def _check_recovery(self) -> None:
        """A resumed master has recovered when its own evaluations appear in the log: the log
        changed since the kill (it was cut back to the checkpoint, then appended to) and holds
        more evaluations than before the checkpoint's offset."""
        r = self.restarts[-1] if self.restarts else None
        if r is None or r.recovered_at is not None:
            return
        if file_size(self.events_path) == r.log_bytes_at_kill:
            return
        if count_evaluations(self.events_path) > r.prefix_evaluations:
            r.recovered_at = self.now()
            self.say(f"resumed master evaluating again after {r.recovered_at - r.killed_at:.1f} s")

    def _recovering(self) -> bool:
        return bool(self.restarts) and self.restarts[-1].recovered_at is None

    # ------------------------------------------------------------------ sampling
    def sample(self) -> None:
        now = self.now()
        for proc in self.procs:
            if not proc.alive():
                continue
            s = proc_sample(proc.pid)
            if s is not None:
                proc.samples.append((now, now - proc.started, *s))
        evals = count_evaluations(self.events_path)
        self.files.append(
            (
                now,
                evals,
                file_size(self.events_path),
                file_size(self.run_dir / CHECKPOINT),
                loadavg(),
            )
        )

    def check_health(self) -> None:
        """Anything that exits without being killed is a failure (a worker is replaced)."""
        for proc in list(self.procs):
            if proc.killed_at is not None or proc.exited_at is not None:
                continue
            rc = proc.popen.poll()
            if rc is None:
                continue
            proc.returncode, proc.exited_at = rc, self.now()
            tail = proc.log.read_text(errors="replace")[-500:].strip().replace("\n", " | ")
            self.unexpected.append(f"{proc.name} exited by itself with {rc}: {tail}")
            self.say(f"!! {proc.name} exited by itself with {rc}")
            if proc.role == "worker" and not self._ending:
                self.start_worker()

    # ------------------------------------------------------------------ the soak
    _ending = False

    def run(self) -> dict[str, Any]:
        o = self.o
        duration = o.minutes * 60.0
        self.t0 = time.monotonic()
        busy0, total0 = machine_ticks()
        self.start_master(resume=False)
        for _ in range(o.workers):
            self.start_worker()
        self.say(
            f"run {self.run_id} on {self.endpoint}: {o.workers} workers, {o.minutes} min, "
            f"worker kill every {o.worker_kill_s} s, master kill every {o.master_kill_s} s"
        )
        next_worker_kill = o.worker_kill_s
        next_master_kill = o.master_kill_s
        next_sample = 0.0
        next_report = 60.0
        last_count, last_progress = 0, 0.0
        master_rc: int | None = None
        try:
            while True:
                now = self.now()
                self.check_health()
                if self.master is not None and self.master.exited_at is not None:
                    break  # the master ended by itself: nothing more to churn
                if self._recovering():
                    r = self.restarts[-1]
                    if now - r.started_at > o.stall_s and not r.stalled:
                        r.stalled = True
                        self.stalls.append({"t": now, "since": r.started_at})
                        self.say(f"!! the resumed master did not evaluate for {o.stall_s:.0f} s")
                if now >= duration and (not self._recovering() or self.restarts[-1].stalled):
                    break
                if now < duration - o.quiet_end_s:
                    if now >= next_worker_kill:
                        self.kill_a_worker()
                        next_worker_kill += o.worker_kill_s
                    # a master killed before its first checkpoint has nothing to resume from
                    resumable = (self.run_dir / CHECKPOINT).exists()
                    if now >= next_master_kill and resumable and not self._recovering():
                        self.restart_master()
                        next_master_kill += o.master_kill_s
                        last_progress = self.now()
                self._check_recovery()
                if now >= next_sample:
                    self.sample()
                    next_sample += o.sample_s
                    count = self.files[-1][1]
                    if count != last_count:
                        last_count, last_progress = count, now
                    elif (
                        not self._recovering()
                        and now - last_progress > o.stall_s
                        and not (self.stalls and self.stalls[-1]["since"] == last_progress)
                    ):
                        self.stalls.append({"t": now, "since": last_progress})
                        self.say(f"!! no new evaluation for {now - last_progress:.0f} s")
                if now >= next_report:
                    self._report_line()
                    next_report += 60.0
                time.sleep(0.25)
            # the end: SIGINT, the master writes its checkpoint and summary
            self._ending = True
            if self.master is not None and self.master.alive():
                self.sample()
                self.say("SIGINT to the master")
                os.kill(self.master.pid, signal.SIGINT)
                try:
                    master_rc = self.master.popen.wait(timeout=o.end_timeout_s)
                except subprocess.TimeoutExpired:
                    self.unexpected.append("the master did not exit within the timeout on SIGINT")
                    self._sigkill(self.master)
                    master_rc = self.master.returncode
                else:
                    self.master.returncode, self.master.exited_at = master_rc, self.now()
                    self.master.killed_at = self.master.exited_at  # ended by the soak
            elif self.master is not None:
                master_rc = self.master.returncode
        finally:
            self._stop_everything()
        busy1, total1 = machine_ticks()
        wall = self.now()
        children = resource.getrusage(resource.RUSAGE_CHILDREN)
        own = resource.getrusage(resource.RUSAGE_SELF)
        cpu = {
            "machine_busy_cores": (busy1 - busy0) / max(1, total1 - total0) * os.cpu_count(),
            "soak_processes_cores": (children.ru_utime + children.ru_stime) / wall,
            "soak_script_cores": (own.ru_utime + own.ru_stime) / wall,
        }
        cpu["other_processes_cores"] = (
            cpu["machine_busy_cores"] - cpu["soak_processes_cores"] - cpu["soak_script_cores"]
        )
        return analyse(self, master_rc, wall, cpu)

    def _report_line(self) -> None:
        if not self.files:
            return
        _, evals, log_b, ckpt_b, load = self.files[-1]
        m = self.master.samples[-1] if self.master and self.master.samples else None
        rss = f"master {m[2] / 1024:.0f} MB {m[3]} fds" if m else "master down"
        self.say(
            f"{evals} evaluations, log {log_b / 1e6:.2f} MB, checkpoint {ckpt_b / 1e3:.0f} kB, "
            f"{rss}, load {load:.2f}"
        )

    def _stop_everything(self) -> None:
        """Workers are told nothing after an interrupted master: stop them (ours, by pid)."""
        for proc in self.procs:
            if proc.popen.poll() is None:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGTERM)
        deadline = time.monotonic() + 10
        for proc in self.procs:
            try:
                proc.popen.wait(timeout=max(0.1, deadline - time.monotonic()))
            except subprocess.TimeoutExpired:
                with contextlib.suppress(ProcessLookupError):
                    os.kill(proc.pid, signal.SIGKILL)
                proc.popen.wait(timeout=10)
            if proc.exited_at is None:
                proc.exited_at = self.now()
                proc.returncode = proc.popen.returncode
            if proc.killed_at is None:
                proc.killed_at = proc.exited_at  # stopped at the end by the soak


# ------------------------------------------------------------------------------ analysis
def _median(xs: list[float]) -> float:
    return float(statistics.median(xs)) if xs else float("nan")


def growth_window(
    samples: list[tuple[float, float, int, int, int]], warmup_s: float, min_span_s: float
) -> dict[str, Any] | None:
    """RSS and fd figures of one process after its warm-up: medians of the first and of the
    last three samples (a single sample can catch a transient); None when too short."""
    after = [s for s in samples if s[1] >= warmup_s]
    if len(after) < 3 or after[-1][0] - after[0][0] < min_span_s:
        return None
    first, last = after[:3], after[-3:]
    rss0, rss1 = _median([s[2] for s in first]), _median([s[2] for s in last])
    fd0, fd1 = _median([s[3] for s in first]), _median([s[3] for s in last])
    return {
        "from_s": round(after[0][0], 1),
        "to_s": round(after[-1][0], 1),
        "rss_kb": [rss0, rss1],
        "rss_growth": (rss1 - rss0) / rss0,
        "rss_max_kb": max(s[2] for s in after),
        "fds": [fd0, fd1],
        "fd_growth": fd1 - fd0,
        "fds_max": max(s[3] for s in after),
    }


def requeue_fates(
    events: list[dict[str, Any]], pending: list[Any], abandoned: set[int]
) -> tuple[Counter, list[dict[str, Any]]]:
    """What became of each requeue event (job_id, attempt, genome_id, worker, why):

    - ``finished``: a later accepted evaluation of the same genome with a higher attempt (a
      retry is the same job, attempt + 1; a void stop or a resume retries again, attempt + 1
      each time; an evaluation's ``attempt`` is its job's, also when the lost attempt's result
      answered it);
    - ``out at end``: the final checkpoint still holds a job of that genome with a higher
      attempt (in flight), or the job itself in the retry queue;
    - ``void``: its epoch ended: a new_environment event after the requeue (shaping clears the
      retry queue), or its genome was made stale by a shaping event before the requeue (the GA
      drops a requeued job of an older epoch);
    - otherwise ``unfinished``: a lost job.
    """
    later: dict[int, list[tuple[int, int]]] = defaultdict(list)  # genome -> (index, attempt)
    shaping = []
    for i, e in enumerate(events):
        if e["type"] == "evaluation":
            later[e["genome_id"]].append((i, e["attempt"]))
        elif e["type"] == "new_environment":
            shaping.append(i)
    in_flight: dict[int, int] = {}
    for job, queued in pending:
        a = job.attempt + (1 if queued else 0)  # a queued job's next attempt is one higher
        in_flight[job.genome_id] = max(in_flight.get(job.genome_id, -1), a)
    fates: Counter = Counter()
    bad = []
    for i, e in enumerate(events):
        if e["type"] != "requeue":
            continue
        g, a = e["genome_id"], e["attempt"]
        if any(j > i and att > a for j, att in later.get(g, ())):
            fates["finished"] += 1
        elif in_flight.get(g, -1) > a:
            fates["out at end"] += 1
        elif any(q > i for q in shaping) or g in abandoned:
            fates["void"] += 1
        else:
            fates["unfinished"] += 1
            bad.append(e)
    return fates, bad


def analyse(soak: Soak, master_rc: int | None, wall: float, cpu: dict[str, float]) -> dict:
    o = soak.o
    inv: dict[str, dict[str, Any]] = {}

    def check(name: str, ok: bool, detail: str, enforced: bool = True) -> None:
        inv[name] = {"ok": bool(ok), "detail": detail, "enforced": enforced}

    run_dir = soak.run_dir
    summary_path = run_dir / SUMMARY
    summary = json.loads(summary_path.read_text()) if summary_path.exists() else {}
    events = read_events(run_dir) if (run_dir / EVENTS).exists() else []
    with contextlib.redirect_stderr(io.StringIO()):
        state = read_checkpoint(run_dir) if (run_dir / CHECKPOINT).exists() else None
    search = state["search"] if state else None
    evals = [e for e in events if e["type"] == "evaluation"]
    kinds = Counter(e["type"] for e in events)
    shaped = kinds["new_environment"] > 0

    # ---------------------------------------------------------------- the run ended well
    check(
        "run stopped cleanly",
        master_rc == 130 and summary.get("stop_reason") == "interrupted",
        f"master exit {master_rc}, stop_reason {summary.get('stop_reason')!r}",
    )
    check(
        "no process exited by itself",
        not soak.unexpected,
        "; ".join(soak.unexpected) or "every exit was a kill of the soak",
    )
    recovered = [r for r in soak.restarts if r.recovered_at is not None]
    check(
        "every resume recovered, no stall",
        len(recovered) == len(soak.restarts) and not soak.stalls,
        f"{len(recovered)}/{len(soak.restarts)} resumes evaluating again; stalls {soak.stalls}",
    )

    # ---------------------------------------------------------------- evaluations once
    n = len(evals)
    numbered = [e["evaluations"] for e in evals] == list(range(1, n + 1))
    twice_job = [k for k, c in Counter(e["job_id"] for e in evals).items() if c > 1]
    twice_ja = [k for k, c in Counter((e["job_id"], e["attempt"]) for e in evals).items() if c > 1]
    check(
        "every evaluation logged once",
        bool(summary)
        and n == summary.get("evaluations")
        and numbered
        and not twice_job
        and not twice_ja
        and (search is None or search.counters.evaluations == n),
        f"{n} evaluation events, summary {summary.get('evaluations')}, numbered 1..N "
        f"{numbered}, job ids twice {twice_job[:5]}, (job_id, attempt) twice {twice_ja[:5]}",
    )
    first = Counter(e["genome_id"] for e in evals if e["kind"] != "reeval")
    reeval = Counter((e["genome_id"], e["epoch"]) for e in evals if e["kind"] == "reeval")
    envs_of: dict[int, list[int]] = defaultdict(list)
    for e in evals:
        envs_of[e["genome_id"]].extend(e["envs"])
    same_env = [g for g, envs in envs_of.items() if len(envs) != len(set(envs))]
    twice_first = [g for g, c in first.items() if c > 1]
    twice_reeval = [k for k, c in reeval.items() if c > 1]
    check(
        "no genome evaluated twice",
        not twice_first and not twice_reeval and not same_env,
        f"{len(first)} genomes evaluated (init/child), {len(reeval)} re-evaluations; twice as "
        f"init/child {twice_first[:5]}, re-evaluated twice in an epoch {twice_reeval[:5]}, "
        f"on one environment twice {same_env[:5]}",
    )
    before = 0
    resume_bad = []
    for e in events:
        if e["type"] == "evaluation":
            before += 1
        elif e["type"] == "resume" and e["evaluations"] != before:
            resume_bad.append((e["evaluations"], before))
    check(
        "resumes continue the log exactly",
        not resume_bad and kinds["resume"] <= len(soak.restarts),
        f"{kinds['resume']} resume events for {len(soak.restarts)} restarts (a resume whose "
        f"master died before its first checkpoint is cut from the log); mismatches {resume_bad}",
    )

    # ---------------------------------------------------------------- no job lost
    pending: list[tuple[Any, bool]] = []
    fates: Counter = Counter()
    figures_jobs: dict[str, Any] = {}
    if search is not None:
        pending = [(j, False) for j in search.jobs.values()]
        pending += [(j, True) for j in getattr(search, "_retry_queue", ())]
        unissued = {search.population[s].genome_id for s in getattr(search, "_unissued_init", ())}
        out_first = {j.genome_id for j, _ in pending if j.kind != "reeval"} | unissued
        accepted = set(first)
        created = set(range(search._next_genome_id))
        missing = created - accepted - out_first
        abandoned: set[int] = set()
        if shaped:
            # a genome out when an epoch ended is made stale and never evaluated: it was
            # created before that shaping event, so before the first child created after it,
            # whose id is at most that of every child accepted after it
            idx = [i for i, e in enumerate(events) if e["type"] == "new_environment"]
            for q in idx:
                later_children = [e["genome_id"] for e in events[q:] if e.get("kind") == "child"]
                bound = min(later_children) if later_children else search._next_genome_id
                abandoned |= {g for g in missing if g < bound}
            missing -= abandoned
        stuck = [
            m.genome_id
            for m in search.population
            if m.state == "pending" and m.genome_id not in out_first
        ]
        reeval_out = {j.genome_id for j, _ in pending if j.kind == "reeval"}
        stuck_reeval = [
            search.population[s].genome_id
            for s in getattr(search, "_reeval_outstanding", ())
            if s not in set(getattr(search, "_reeval_queue", ()))
            and search.population[s].genome_id not in reeval_out
        ]
        holders = Counter((state.get("holders") or {}).values())
        crowded = {w: n for w, n in holders.items() if n > 2 * SOAK_BATCH}
        # a job the search counts as out but no lease covers would never be requeued
        unleased = sorted(set(search.jobs) - set(state.get("holders") or {}))
        table = set(getattr(search, "_slot_of_job", {}))
        expected_table = {j.job_id for j, _ in pending}
        check(
            "no job lost",
            not missing
            and not (accepted & out_first)
            and not stuck
            and not stuck_reeval
            and table == expected_table
            and not crowded
            and not unleased,
            f"{len(created)} genomes created: {len(accepted)} evaluated, {len(out_first)} out at "
            f"the end, {len(abandoned)} dropped by shaping, lost {sorted(missing)[:10]}; "
            f"evaluated and still out {sorted(accepted & out_first)[:5]}; pending slots without "
            f"a job {stuck[:5]}, re-evaluations without a job {stuck_reeval[:5]}; job table "
            f"{len(table)} entries for {len(expected_table)} jobs out; {len(search.jobs)} in "
            f"flight, held by {len(holders)} workers, most by one "
            f"{max(holders.values(), default=0)}"
            f" (allowed {2 * SOAK_BATCH}: a running and a prefetched batch)"
            f"{f'; crowded {crowded}' if crowded else ''}; "
            f"out without a lease {unleased[:5]}",
        )
        fates, unfinished = requeue_fates(events, pending, abandoned)
        check(
            "requeued jobs all finished",
            not unfinished,
            f"{kinds['requeue']} requeue events: "
            + ", ".join(f"{k} {v}" for k, v in sorted(fates.items()))
            + (f"; unfinished {unfinished[:3]}" if unfinished else ""),
        )
        attempts = sum(e["attempt"] for e in evals)
        out_attempts = sum(j.attempt + (1 if q else 0) for j, q in pending)
        retries = summary.get("requeued_jobs", 0) + summary.get("void_stops", 0)
        check(
            "attempts add up",
            shaped or attempts + out_attempts == retries,
            f"accepted attempts {attempts} + out at the end {out_attempts} = "
            f"{attempts + out_attempts}; requeued_jobs {summary.get('requeued_jobs')} + "
            f"void_stops {summary.get('void_stops')} = {retries}"
            + (" (not exact with shaping: a shaping event drops jobs)" if shaped else ""),
        )
        check(
            "every requeue logged",
            kinds["requeue"] == summary.get("requeued_jobs"),
            f"{kinds['requeue']} requeue events; requeued_jobs {summary.get('requeued_jobs')} "
            "(a resumed master logs the jobs it issues again, why 'resumed')",
        )
        figures_jobs = {
            "genomes_created": len(created),
            "out_at_end": len(out_first),
            "in_flight_at_end": len(search.jobs),
            "requeue_events": kinds["requeue"],
            "requeue_why": dict(Counter(e["why"] for e in events if e["type"] == "requeue")),
            "requeue_fates": dict(fates),
        }
    else:
        check("no job lost", False, "no final checkpoint")
        check("requeued jobs all finished", False, "no final checkpoint")
    check(
        "counters match the log",
        bool(summary)
        and summary.get("void_stops") == kinds["void_stop"]
        and summary.get("dropped_results") == kinds["dropped_result"],
        f"void_stops {summary.get('void_stops')} = events {kinds['void_stop']}, "
        f"dropped_results {summary.get('dropped_results')} = events {kinds['dropped_result']}",
    )

    # ---------------------------------------------------------------- resources
    procs = []
    rss_bad, fd_bad = [], []
    judged = {"master": 0, "worker": 0}
    for p in soak.procs:
        warm = o.master_warmup_s if p.role == "master" else o.warmup_s
        w = growth_window(p.samples, warm, o.min_span_s)
        life = (p.exited_at or wall) - p.started
        procs.append(
            {
                "name": p.name,
                "role": p.role,
                "pid": p.pid,
                "started_s": round(p.started, 1),
                "life_s": round(life, 1),
                "returncode": p.returncode,
                "cpu_s": round(p.samples[-1][4] / CLK_TCK, 1) if p.samples else None,
                "samples": len(p.samples),
                "window": w,
            }
        )
        if w is None:
            continue
        judged[p.role] += 1
        if w["rss_growth"] >= o.rss_growth:
            rss_bad.append(f"{p.name} {w['rss_growth']:+.1%}")
        if w["fd_growth"] > o.fd_slack:
            fd_bad.append(f"{p.name} {w['fds'][0]:.0f}->{w['fds'][1]:.0f}")
    # the master across its incarnations: from the first incarnation after the first restart
    masters = [p for p in soak.procs if p.role == "master"]
    role = None
    if len(masters) >= 2:
        after = [s for s in masters[1].samples if s[1] >= o.master_warmup_s]
        last = masters[-1].samples
        if len(after) >= 3 and len(last) >= 3:
            r0 = _median([s[2] for s in after[:3]])
            r1 = _median([s[2] for s in last[-3:]])
            role = {"rss_kb": [r0, r1], "rss_growth": (r1 - r0) / r0}
            if role["rss_growth"] >= o.rss_growth:
                rss_bad.append(f"master across incarnations {role['rss_growth']:+.1%}")
    worker_after = [
        s[2] for p in soak.procs if p.role == "worker" for s in p.samples if s[1] >= o.warmup_s
    ]
    check(
        "RSS flat after warm-up",
        not rss_bad and judged["master"] + judged["worker"] > 0,
        f"growth < {o.rss_growth:.0%} judged for {judged['master']} master and "
        f"{judged['worker']} worker lineages (those with >= {o.min_span_s:.0f} s after a warm-up "
        f"of {o.master_warmup_s:.0f} s / {o.warmup_s:.0f} s)"
        + (f", master across incarnations {role['rss_growth']:+.1%}" if role else "")
        + (f"; over: {', '.join(rss_bad)}" if rss_bad else ""),
        enforced=not o.skip_rss,
    )
    check(
        "open fds flat",
        not fd_bad and judged["master"] + judged["worker"] > 0,
        f"growth <= {o.fd_slack} fds for every judged lineage"
        + (f"; over: {', '.join(fd_bad)}" if fd_bad else ""),
    )

    # ---------------------------------------------------------------- file sizes
    window_start = min(180.0, wall / 3)
    later = [f for f in soak.files if f[0] >= window_start and f[1] > 0]
    final_bytes = file_size(soak.events_path)
    per_eval_final = final_bytes / n if n else float("nan")
    ratios = [f[2] / f[1] for f in later]
    spread = max(abs(r / per_eval_final - 1) for r in ratios) if ratios else float("nan")
    check(
        "event log grows with the evaluations",
        bool(ratios) and spread <= o.log_spread,
        f"bytes per evaluation {per_eval_final:.0f} at the end, within {spread:.1%} of it at "
        f"every sample after {window_start:.0f} s (allowed {o.log_spread:.0%})",
    )
    ckpts = [f[3] for f in later if f[3] > 0]
    ckpt_final = file_size(run_dir / CHECKPOINT)
    if ckpts:
        c0 = _median(ckpts[:3])
        ckpt_growth = (ckpt_final - c0) / c0
    else:
        c0, ckpt_growth = float("nan"), float("nan")
    check(
        "checkpoint does not grow with the evaluations",
        bool(ckpts) and ckpt_growth <= o.checkpoint_growth,
        f"checkpoint {c0 / 1e3:.1f} kB after {window_start:.0f} s -> {ckpt_final / 1e3:.1f} kB at "
        f"the end ({ckpt_growth:+.1%}, allowed {o.checkpoint_growth:+.0%}); "
        f"range {min(ckpts, default=0) / 1e3:.1f}-{max(ckpts, default=0) / 1e3:.1f} kB",
    )

    # ---------------------------------------------------------------- figures
    busy = sum(e["wall_s"] for e in evals)
    loads = [f[4] for f in soak.files]
    figures = {
        "wall_s": round(wall, 1),
        "evaluations": n,
        "evaluations_per_s": n / wall if wall else 0.0,
        "stopped_evaluations": summary.get("stopped_evaluations"),
        "training_set_size": len(summary.get("training_set", [])),
        "worker_kills": len(soak.worker_kills),
        "workers_started": sum(1 for p in soak.procs if p.role == "worker"),
        "master_restarts": len(soak.restarts),
        "recovery_s": [
            round(r.recovered_at - r.killed_at, 1) for r in soak.restarts if r.recovered_at
        ],
        "redone_after_resume": [
            r.evaluations_at_kill - r.checkpoint_evaluations for r in soak.restarts
        ],
        # worker time inside evaluations the master accepted: those in the final log, and
        # those a resume cut back (redone); the rest is start-up, master downtime and work
        # lost with killed workers
        "worker_busy_fraction": busy / (o.workers * wall) if wall else 0.0,
        "worker_busy_fraction_incl_redone": (
            (busy + sum(r.cut_eval_wall_s for r in soak.restarts)) / (o.workers * wall)
            if wall
            else 0.0
        ),
        "events_bytes": final_bytes,
        "events_bytes_per_evaluation": per_eval_final,
        "checkpoint_bytes": ckpt_final,
        "event_types": dict(kinds),
        "summary": {
            k: summary.get(k)
            for k in (
                "evaluations",
                "requeued_jobs",
                "void_stops",
                "dropped_results",
                "workers_lost",
                "workers_left",
                "lease_expired",
                "workers_seen",
                "jobs_sent",
                "stop_reason",
            )
        },
        "load_1min": {
            "mean": round(sum(loads) / len(loads), 2) if loads else None,
            "min": min(loads, default=0.0),
            "max": max(loads, default=0.0),
        },
        "cpu_cores": {k: round(v, 2) for k, v in cpu.items()},
        "master_rss_mb_across_incarnations": role,
        "worker_rss_mb_after_warmup": {
            "min": min(worker_after, default=0) / 1024,
            "median": _median(worker_after) / 1024,
            "max": max(worker_after, default=0) / 1024,
        },
        **figures_jobs,
    }
    failed = [k for k, v in inv.items() if not v["ok"] and v["enforced"]]
    return {
        "ok": not failed,
        "failed": failed,
        "options": {k: v for k, v in vars(o).items()},
        "run_dir": str(run_dir),
        "run_id": soak.run_id,
        "endpoint": soak.endpoint,
        "commit": _commit(),
        "invariants": inv,
        "figures": figures,
        "timeline": [
            {
                "t": round(t, 1),
                "evaluations": ev,
                "events_bytes": lb,
                "checkpoint_bytes": cb,
                "load": ld,
            }
            for t, ev, lb, cb, ld in soak.files
        ],
        "processes": procs,
        "master_samples": [
            {"name": p.name, "samples": [[round(s[0], 1), s[2], s[3]] for s in p.samples]}
            for p in masters
        ],
        "worker_kills": soak.worker_kills,
        "restarts": [vars(r) for r in soak.restarts],
    }


def _git(*args: str) -> str:
    here = Path(__file__).resolve().parent.parent
    out = subprocess.run(
        ["git", "-C", str(here), *args], capture_output=True, text=True, check=True
    )
    return out.stdout.strip()


def _commit() -> str:
    try:
        sha = _git("rev-parse", "--short", "HEAD")
        dirty = _git("status", "--porcelain", "--untracked-files=no")
    except (OSError, subprocess.CalledProcessError):
        return "unknown"
    return sha + ("+dirty" if dirty else "")


# ------------------------------------------------------------------------------ output
def render(report: dict[str, Any], rows: int = 12) -> str:
    f = report["figures"]
    out = []
    tl = report["timeline"]
    master_points = sorted(s for m in report["master_samples"] for s in m["samples"])
    if tl:
        step = max(1, len(tl) // rows)
        picked = tl[step - 1 :: step]
        if picked[-1] is not tl[-1]:
            picked.append(tl[-1])
        out.append(
            f"{'t (s)':>7} {'evals':>7} {'log MB':>7} {'B/eval':>7} {'ckpt kB':>8} "
            f"{'master MB':>9} {'m fds':>5} {'load':>5}"
        )
        for row in picked:
            near = [s for s in master_points if abs(s[0] - row["t"]) <= 10]
            m = min(near, key=lambda s: abs(s[0] - row["t"])) if near else None
            per = row["events_bytes"] / row["evaluations"] if row["evaluations"] else 0
            out.append(
                f"{row['t']:7.0f} {row['evaluations']:7d} {row['events_bytes'] / 1e6:7.2f} "
                f"{per:7.0f} {row['checkpoint_bytes'] / 1e3:8.1f} "
                f"{(m[1] / 1024 if m else float('nan')):9.1f} {(m[2] if m else 0):5d} "
                f"{row['load']:5.2f}"
            )
    out.append("")
    out.append(
        f"{'process':>10} {'life s':>7} {'judged from-to s':>17} {'RSS MB':>13} {'growth':>7} "
        f"{'fds':>7} {'cpu s':>6}"
    )
    for p in report["processes"]:
        w = p["window"]
        if p["role"] == "worker" and w is None:
            continue
        if w is None:
            out.append(f"{p['name']:>10} {p['life_s']:7.0f} {'(too short)':>17}")
            continue
        out.append(
            f"{p['name']:>10} {p['life_s']:7.0f} {w['from_s']:8.0f}-{w['to_s']:<8.0f} "
            f"{w['rss_kb'][0] / 1024:6.1f}->{w['rss_kb'][1] / 1024:<6.1f} "
            f"{w['rss_growth']:+7.1%} {w['fds'][0]:3.0f}->{w['fds'][1]:<3.0f} "
            f"{p['cpu_s'] or 0:6.0f}"
        )
    short = sum(1 for p in report["processes"] if p["role"] == "worker" and not p["window"])
    out.append(f"({short} worker lineages too short to judge)")
    out.append("")
    out.append(
        f"{f['evaluations']} evaluations in {f['wall_s']:.0f} s ({f['evaluations_per_s']:.2f}/s), "
        f"{f['worker_kills']} worker kills, {f['master_restarts']} master restarts (recovered "
        f"after {f['recovery_s']} s, redone {f['redone_after_resume']} evaluations), workers "
        f"busy {f['worker_busy_fraction_incl_redone']:.0%} (in accepted evaluations, "
        f"{f['worker_busy_fraction']:.0%} without the redone); load {f['load_1min']['mean']} "
        f"({f['load_1min']['min']}-{f['load_1min']['max']}); CPU cores: machine "
        f"{f['cpu_cores']['machine_busy_cores']}, soak {f['cpu_cores']['soak_processes_cores']}, "
        f"others {f['cpu_cores']['other_processes_cores']}"
    )
    for name, v in report["invariants"].items():
        mark = "PASS" if v["ok"] else ("FAIL" if v["enforced"] else "fail (not enforced)")
        out.append(f"{mark:>4}  {name}: {v['detail']}")
    return "\n".join(out)


def parser() -> argparse.ArgumentParser:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--minutes", type=float, default=30.0)
    ap.add_argument("--workers", type=int, default=3)
    ap.add_argument("--worker-kill-s", type=float, default=30.0)
    ap.add_argument("--master-kill-s", type=float, default=300.0)
    ap.add_argument("--seed", type=int, default=1, help="the run's seed and the kill choices'")
    ap.add_argument("--preset", default="small")
    ap.add_argument(
        "--thresholds",
        default="0.95,0.95,0.95",
        help="out of reach by default: no shaping, so the run lasts and every check is exact",
    )
    ap.add_argument("--budget-evaluations", type=int, default=1_000_000)
    ap.add_argument("--checkpoint-s", type=float, default=20.0)
    ap.add_argument("--set", action="append", default=[], help="more config (key=value)")
    ap.add_argument("--master-down-s", type=float, default=1.0, help="pause before a resume")
    ap.add_argument("--quiet-end-s", type=float, default=5.0, help="no kills this close to the end")
    ap.add_argument("--sample-s", type=float, default=5.0)
    ap.add_argument("--warmup-s", type=float, default=60.0, help="worker RSS/fd warm-up")
    ap.add_argument("--master-warmup-s", type=float, default=60.0)
    ap.add_argument(
        "--min-span-s", type=float, default=60.0, help="judge lineages sampled this long"
    )
    ap.add_argument("--rss-growth", type=float, default=0.10)
    ap.add_argument("--fd-slack", type=int, default=2)
    ap.add_argument("--log-spread", type=float, default=0.20)
    ap.add_argument("--checkpoint-growth", type=float, default=0.25)
    ap.add_argument("--stall-s", type=float, default=120.0)
    ap.add_argument("--end-timeout-s", type=float, default=120.0)
    ap.add_argument("--skip-rss", action="store_true", help="report RSS, do not enforce it")
    ap.add_argument("--out", help="soak directory (run/ and logs/); default a new temp dir")
    ap.add_argument("--out-json")
    ap.add_argument("--quiet", action="store_true")
    return ap


def run(argv: list[str] | None = None) -> dict[str, Any]:
    opts = parser().parse_args(argv)
    report = Soak(opts).run()
    if opts.out_json:
        Path(opts.out_json).write_text(json.dumps(report, indent=1, default=str))
    return report


def main(argv: list[str] | None = None) -> int:
    report = run(argv)
    print(render(report))
    print(f"run directory {report['run_dir']}")
    return 0 if report["ok"] else 1


if __name__ == "__main__":
    sys.exit(main())
