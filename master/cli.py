"""The command line: ``evo``, ``evo-master`` and ``evo-worker`` (typer).

Bad input: one line on stderr, exit code 2; no traceback.
"""

from __future__ import annotations

import os
import re
import shutil
import sys
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer
from evo_iupg.common.core.config import parse_assignments
from evo_iupg.common.core.errors import (
    DEBUG_ENV,
    BadInput,
    RunFailed,
    debugging,
    one_line,
)
from evo_iupg.master.analysis.formatting import counted


def _cli_errors() -> tuple[type[Exception], ...]:
    """The usage errors the command line raises: typer < 0.20 raises click's; later releases
    vendor click and raise their own, whether or not click is installed too (uvicorn needs it)."""
    errors: list[type[Exception]] = []
    try:
        from typer import TyperException

        errors.append(TyperException)
    except ImportError:  # pragma: no cover - depends on the installed typer
        pass
    try:
        from click.exceptions import ClickException

        errors.append(ClickException)
    except ImportError:  # pragma: no cover - depends on what is installed
        pass
    return tuple(errors)


_CliError = _cli_errors()


EXIT_INTERNAL = 1
EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def _stop_signals_interrupt() -> None:
    from evo_iupg.master.run import StopRequest

    StopRequest.interrupt_on_stop_signals()


def _interrupted() -> int:
    """130 after Ctrl-C, 143 after SIGTERM, 129 after SIGHUP: 128 + the signal, as a shell
    would report it."""
    run = sys.modules.get("evo_iupg.master.run")
    received = getattr(getattr(run, "StopRequest", None), "received", None)
    return 128 + received if received else EXIT_INTERRUPTED


FORCED = "interrupted again: stopped at once"


def _interrupted_line() -> str:
    """What an interrupted command says after its name: for a command that keeps a run, what
    it left in the run directory and how the run resumes (``rundir.interrupted_note``); "again:
    stopped at once" after a second Ctrl-C or SIGTERM (ForcedStop)."""
    run = sys.modules.get("evo_iupg.master.run")
    forced = getattr(getattr(run, "StopRequest", None), "forced", False)
    how = _RESUMED_BY["how"]
    if how is None:
        return FORCED if forced else "interrupted"
    from evo_iupg.master.rundir import interrupted_note

    return f"interrupted{interrupted_note(how, forced)}"


def _resumed_spec(ctx: typer.Context, resume: Path, task: str | None) -> Any:
    """The spec of the run in ``resume``. --resume continues a run as configured: a flag that
    would configure it differently is refused rather than silently ignored (--preset and
    --stopping only when they differ from the run's own), and so is another task. Budgets
    alone may be --set: a run that ended on its budget goes on under a larger one."""
    from evo_iupg.master.run import BUDGET_KEYS, spec_from_run_dir

    spec = spec_from_run_dir(resume)
    p = ctx.params
    assignments = parse_assignments(p.get("set_") or [])
    others = sorted(set(assignments) - set(BUDGET_KEYS))
    if assignments and not others:
        from evo_iupg.common.core.task import load_task_class

        fields = load_task_class(spec.task_name).config_fields()
        for key, raw in assignments.items():
            spec.config[key] = fields[key].parse(key, raw)
    flags = {
        "--set": bool(others),
        "--config": p.get("config") is not None,
        "--seed": p.get("seed") is not None,
        "--out": p.get("out") is not None,
    }
    given = [flag for flag, present in flags.items() if present]
    for name, own in (("preset", spec.preset), ("stopping", spec.stopping.name)):
        source = ctx.get_parameter_source(name)
        if source is not None and source.name != "DEFAULT" and p[name] != own:
            given.append(f"--{name} (the run's is {own})")
    if given:
        budgets = ", ".join(BUDGET_KEYS)
        raise BadInput(
            f"--resume {resume} continues the run as configured: drop {', '.join(given)} "
            f"(--set may only give a budget: {budgets})"
        )
    if task is not None and task != spec.task_name:
        raise BadInput(f"--resume {resume}: that run is of task {spec.task_name}, not {task}")
    return spec


#: how the run of an interrupted command resumes (``{dir}``: its directory), for the commands
#: that keep a run (run, master, campaign); None: the command keeps none
_RESUMED_BY: dict[str, str | None] = {"how": None}


def _keeps_a_run(how: str) -> None:
    _RESUMED_BY["how"] = how


def _keeps_no_run() -> None:
    _RESUMED_BY["how"] = None


def run_typer_app(app: typer.Typer, prog: str, argv: list[str] | None = None) -> int:
    """Run ``app``: bad input is one line on stderr and exit code 2, any other escaping
    exception one line and exit code 1; tracebacks only with ``EVO_DEBUG=1``."""
    args = sys.argv[1:] if argv is None else argv
    if not args:
        args = ["--help"]
    for stream in (sys.stdout, sys.stderr):
        # a path that is not UTF-8 (legal on Linux) is printed escaped, not an error
        if callable(reconfigure := getattr(stream, "reconfigure", None)):
            reconfigure(errors="backslashreplace")
    try:
        # without standalone mode typer returns the code of a typer.Exit (and 130 for Ctrl-C)
        code = app(args=args, standalone_mode=False, prog_name=prog)
    except BadInput as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except RunFailed as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_INTERNAL
    except _CliError as exc:
        message = " ".join(exc.format_message().split())
        print(f"{prog}: error: {message}", file=sys.stderr)
        return exc.exit_code
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        print(f"{prog}: interrupted", file=sys.stderr)
        return _interrupted()
    except KeyboardInterrupt:
        print(f"{prog}: {_interrupted_line()}", file=sys.stderr)
        return _interrupted()
    except OSError as exc:  # a path the user gave that the checks where it entered missed
        if debugging():
            raise
        where = f" {exc.filename}" if exc.filename else ""
        print(f"{prog}: error:{where} {exc.strerror or exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except Exception as exc:  # anything else is our bug: one line, the traceback on request
        if debugging():
            raise
        print(
            f"{prog}: internal error: {one_line(exc)} (set {DEBUG_ENV}=1 for the traceback)",
            file=sys.stderr,
        )
        return EXIT_INTERNAL
    if isinstance(code, int) and not isinstance(code, bool):
        if code == EXIT_INTERRUPTED:
            print(f"{prog}: {_interrupted_line()}", file=sys.stderr)
            return _interrupted()
        return code
    return 0


app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Evolution with provably safe early stopping (Bongard 2011).",
)


# The options `evo run`, `evo-master` (and partly `evo check`, `evo bench`) share.
TaskArg = Annotated[str, typer.Argument(help="quadruped, arm, symreg, gym, or module:Class")]
SeedOpt = Annotated[int | None, typer.Option(help="run seed (overrides config)")]
StoppingOpt = Annotated[str, typer.Option(help="both, within, between or none")]
PresetOpt = Annotated[str, typer.Option(help="paper, small, tiny (quadruped and arm: also medium)")]
ConfigOpt = Annotated[Path | None, typer.Option(help="TOML or JSON config file")]
SetOpt = Annotated[list[str] | None, typer.Option("--set", help="key=value (repeatable)")]
OutOpt = Annotated[Path | None, typer.Option(help="run directory")]
QuietOpt = Annotated[bool, typer.Option(help="no progress display")]
ZenohConfigOpt = Annotated[Path | None, typer.Option(help="zenoh config file (JSON5)")]
#: a day: a longer link lease would hide a dead peer for good (Zenoh clamped larger values)
MAX_LEASE_MS = 86_400_000
LeaseOpt = Annotated[
    int | None, typer.Option(min=1, max=MAX_LEASE_MS, help="zenoh link lease (ms), at most a day")
]


def _program_of(command: Any) -> typer.Typer:
    """``command`` alone, as a program of its own (evo-master, evo-worker, evo-router)."""
    program = typer.Typer(
        add_completion=False, pretty_exceptions_enable=False, rich_markup_mode=None
    )
    program.command()(command)
    return program


@app.callback()
def _root() -> None:
    """Evolution with provably safe early stopping (Bongard 2011)."""


@app.command()
def run(
    ctx: typer.Context,
    task: Annotated[
        str | None, typer.Argument(help="quadruped, arm, symreg, gym, or module:Class")
    ] = None,
    workers: Annotated[
        int | None, typer.Option(min=0, help="local worker processes (default 3); 0: serial")
    ] = None,
    seed: SeedOpt = None,
    stopping: StoppingOpt = "both",
    preset: Annotated[
        str,
        typer.Option(help="small (the default), paper, tiny (quadruped and arm: also medium)"),
    ] = "small",
    config: ConfigOpt = None,
    set_: SetOpt = None,
    out: OutOpt = None,
    resume: Annotated[
        Path | None, typer.Option(help="continue the run in this directory from its checkpoint")
    ] = None,
    deterministic: Annotated[
        bool,
        typer.Option(help="serial synchronous mode of the exactness invariant (= --workers 0)"),
    ] = False,
    quiet: QuietOpt = False,
) -> None:
    """Run one experiment on this machine (or continue one with --resume)."""
    _stop_signals_interrupt()
    _keeps_a_run("evo run --resume {dir}")
    from evo_iupg.master.run import default_out_dir, resolve_spec, run_serial

    if deterministic and workers:
        raise BadInput(
            f"--deterministic runs serially: it cannot be combined with --workers {workers}"
        )
    n_workers = 0 if deterministic else (3 if workers is None else workers)
    if resume is not None:
        spec = _resumed_spec(ctx, resume, task)
        if not set_ and _said_finished(resume):
            return
        out_dir = resume
    else:
        if task is None:
            raise BadInput("give a TASK to run (or --resume RUN_DIR)")
        spec = resolve_spec(task, preset, stopping, config, parse_assignments(set_ or []), seed)
        out_dir = out or default_out_dir(spec)
    if workers is not None:  # asked for by name: the default 3 is the README's, cores or not
        _warn_past_cores(workers)
    if n_workers > 0:
        from evo_iupg.master.embedded import run_embedded

        result = run_embedded(
            spec, out_dir, n_workers, show_progress=not quiet, resume=resume is not None
        )
    else:
        result = run_serial(spec, out_dir, show_progress=not quiet, resume=resume is not None)
    _print_result(out_dir, result)


def _warn_past_cores(workers: int) -> None:
    """One line when local workers outnumber the cores: they share them, so each job is
    slower and the run no faster."""
    cores = len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else os.cpu_count()
    if cores and workers > cores:
        print(
            f"evo: warning: --workers {workers} is more than the {cores} cores here: the "
            "workers share them, so the run gets no faster",
            file=sys.stderr,
        )


def _said_finished(run_dir: Path) -> bool:
    """Whether the run in ``run_dir`` has already ended for good, said with its result: resumed,
    it would run nothing, and its files stay as its end left them."""
    from evo_iupg.master.rundir import finished_summary

    result = finished_summary(run_dir)
    if result is None:
        return False
    reason = result["stop_reason"]
    print(f"{run_dir}: finished before ({reason}); nothing to resume", file=sys.stderr)
    _print_result(run_dir, result)
    return True


def _print_result(out_dir: Path, result: dict) -> None:
    sim = result.get("simulator_steps")
    simulated = (
        f"simulator_steps={sim} " if sim is not None and sim < result["steps_simulated"] else ""
    )
    print(
        f"{out_dir}: success={result['success']} ({result['stop_reason']}) "
        f"evaluations={result['evaluations']} steps={result['steps_simulated']} "
        f"(no stopping: {result['steps_by_variant']['ws0bs0']}) {simulated}"
        f"front_history_sha256={result['front_history_sha256'][:16]}"
    )


@app.command()
def campaign(
    plan: Annotated[Path, typer.Argument(help="the plan (TOML): tasks, presets, seeds, ...")],
    out: Annotated[
        Path | None, typer.Option(help="campaign directory (default campaign-<plan stem>)")
    ] = None,
    workers: Annotated[
        int | None,
        typer.Option(min=0, help="local worker processes (default 3, with --listen 0); 0: serial"),
    ] = None,
    deterministic: Annotated[
        bool,
        typer.Option(help="serial synchronous mode of the exactness invariant (= --workers 0)"),
    ] = False,
    listen: Annotated[
        list[str] | None,
        typer.Option(help="serve the runs to evo-worker --campaign processes on this endpoint"),
    ] = None,
    connect: Annotated[
        list[str] | None, typer.Option(help="endpoint to connect to (a router)")
    ] = None,
    zenoh_config: ZenohConfigOpt = None,
    mode: Annotated[str, typer.Option(help="zenoh mode: peer or router")] = "peer",
    lease_ms: LeaseOpt = None,
    campaign_id: Annotated[
        str | None,
        typer.Option(help="the id workers follow (default: the campaign directory's name)"),
    ] = None,
    rerun: Annotated[
        list[str] | None,
        typer.Option(help="run this run again from scratch, e.g. after a fix (repeatable)"),
    ] = None,
    quiet: QuietOpt = False,
) -> None:
    """Run every run of a plan into one campaign directory; run it again to resume."""
    _stop_signals_interrupt()
    _keeps_a_run("the same evo campaign command")
    from evo_iupg.master.campaign import Serving, default_out_dir, read_plan, run_campaign

    distributed = bool(listen or connect or zenoh_config is not None)
    if deterministic and (workers or distributed):
        raise BadInput(
            "--deterministic runs serially: it cannot be combined with --workers N > 0, "
            "--listen, --connect or --zenoh-config"
        )
    if mode not in ("peer", "router"):
        raise BadInput(f"--mode {mode!r}: must be peer or router")
    local = 0 if deterministic else (workers if workers is not None else (0 if distributed else 3))
    parsed = read_plan(plan)  # the whole plan is validated before anything runs
    serving = None
    if distributed or local > 0:
        serving = Serving(
            tuple(listen or ()), tuple(connect or ()), zenoh_config, mode, lease_ms, local
        )
    outcome = run_campaign(
        parsed,
        out or default_out_dir(plan),
        campaign_id,
        serving,
        show_progress=not quiet,
        rerun=tuple(rerun or ()),
    )
    for name, error in outcome.failed:
        print(f"evo: run {name} failed: {error}", file=sys.stderr)
    print(
        f"{outcome.index_path}: {counted(outcome.total, 'run')}: {outcome.done} done, "
        f"{len(outcome.failed)} failed"
    )
    if outcome.failed:
        raise typer.Exit(1)


def master(
    ctx: typer.Context,
    task: TaskArg,
    run_id: Annotated[str, typer.Option(help="run id: the key space evo/<run-id>/...")],
    listen: Annotated[
        list[str] | None,
        typer.Option(help="endpoint to listen on, e.g. tcp/0.0.0.0:7447 (repeatable)"),
    ] = None,
    connect: Annotated[
        list[str] | None, typer.Option(help="endpoint to connect to, a router (repeatable)")
    ] = None,
    zenoh_config: ZenohConfigOpt = None,
    resume: Annotated[Path | None, typer.Option(help="continue the run in this directory")] = None,
    seed: SeedOpt = None,
    stopping: StoppingOpt = "both",
    preset: PresetOpt = "paper",
    config: ConfigOpt = None,
    set_: SetOpt = None,
    out: OutOpt = None,
    mode: Annotated[str, typer.Option(help="zenoh mode: peer or router")] = "peer",
    lease_ms: LeaseOpt = None,
    quiet: QuietOpt = False,
) -> None:
    """Serve a run to evo-worker processes over Zenoh (waits for workers to connect)."""
    _stop_signals_interrupt()
    _keeps_a_run("evo-master ... --resume {dir}")
    from evo_iupg.common.transport.session import Keys, session_config
    from evo_iupg.master.run import default_out_dir, resolve_spec
    from evo_iupg.master.service import MasterService

    if mode not in ("peer", "router"):
        raise BadInput(f"--mode {mode!r}: must be peer or router")
    if not listen and not connect and zenoh_config is None:
        raise BadInput("give --listen ENDPOINT (or --connect, or --zenoh-config)")
    if resume is not None:
        spec = _resumed_spec(ctx, resume, task)
        if not set_ and _said_finished(resume):
            return
        out_dir = resume
    else:
        spec = resolve_spec(task, preset, stopping, config, parse_assignments(set_ or []), seed)
        out_dir = out or default_out_dir(spec)
    keys = Keys(run_id)
    zconfig = session_config(mode, listen or [], connect or [], zenoh_config, lease_ms)
    service = MasterService(
        spec, out_dir, keys, zconfig, resume=resume is not None, show_progress=not quiet
    )
    try:
        result = service.run()
    finally:
        service.close()
    _print_result(out_dir, result)


app.command("master")(master)
master_app = _program_of(master)


def worker(
    connect: Annotated[
        list[str], typer.Option(help="master endpoint, e.g. tcp/127.0.0.1:7447 (repeatable)")
    ],
    run_id: Annotated[
        str | None, typer.Option(help="run id of the master (default: default)")
    ] = None,
    campaign: Annotated[
        str | None,
        typer.Option(help="follow this evo campaign's runs one after another, instead of one run"),
    ] = None,
    zenoh_config: ZenohConfigOpt = None,
    worker_id: Annotated[str | None, typer.Option("--id", help="worker id")] = None,
    max_idle_s: Annotated[
        float, typer.Option(min=0, help="exit after this long without work (0: never)")
    ] = 0.0,
    lease_ms: LeaseOpt = None,
    prefetch: Annotated[
        bool, typer.Option(help="ask for the next job while evaluating this one")
    ] = True,
    max_batch: Annotated[
        int | None,
        typer.Option(
            min=1,
            help="most jobs to ask for at once (default 16; a worker asks for about 10 ms of "
            "work, so jobs slower than that come one at a time)",
        ),
    ] = None,
    verbose: Annotated[bool, typer.Option(help="log each message problem")] = False,
) -> None:
    """Evaluate jobs of a running evo-master until it says the run is done (with --campaign:
    of each run of an evo campaign in turn, until the campaign is finished)."""
    import logging
    import time

    from evo_iupg.common.transport.session import CampaignKeys, Keys, session_config
    from evo_iupg.worker.service import CampaignFollower, Worker

    logging.basicConfig(
        level=logging.INFO if verbose else logging.WARNING, format="%(name)s: %(message)s"
    )
    _keeps_no_run()
    _stop_signals_interrupt()  # docker stop or systemd: the worker says what it did, as on Ctrl-C
    if campaign is not None and run_id is not None:
        raise BadInput("give --run-id (one run) or --campaign (its runs in turn), not both")
    config = session_config(
        "client", listen=[], connect=connect, config_file=zenoh_config, lease_ms=lease_ms
    )
    batching = {} if max_batch is None else {"max_batch": max_batch}
    if campaign is not None:
        campaign_keys = CampaignKeys(campaign)
        with CampaignFollower(
            campaign_keys, config, worker_id, max_idle_s=max_idle_s, prefetch=prefetch, **batching
        ) as f:
            try:
                f.run()
            finally:  # on Ctrl-C and SIGTERM too
                wall = time.perf_counter() - f.stats.started
                print(
                    f"worker {f.worker_id}: campaign {campaign}: {f.stats.jobs} jobs in "
                    f"{counted(len(f.served), 'run')} ({', '.join(f.served) or 'none'}), busy "
                    f"{f.stats.busy_s:.3f} s ({wall:.1f} s up), dropped messages "
                    f"{f.stats.dropped_messages}",
                    flush=True,
                )
        return
    keys = Keys("default" if run_id is None else run_id)  # an empty one is refused
    with Worker(keys, config, worker_id, max_idle_s=max_idle_s, prefetch=prefetch, **batching) as w:
        try:
            w.run()
        finally:  # on Ctrl-C and SIGTERM too: what it did is its only record
            wall = time.perf_counter() - w.stats.started
            p50, p99 = w.stats.wait_percentiles()
            print(
                f"worker {w.worker_id}: {w.stats.jobs} jobs, busy {w.stats.busy_s:.3f} s of "
                f"{w.stats.active_s:.3f} s between first and last job ({wall:.1f} s up), "
                f"waited for a job p50 {1e3 * p50:.3f} ms p99 {1e3 * p99:.3f} ms, "
                f"dropped messages {w.stats.dropped_messages}, "
                f"result messages {w.stats.result_messages}, "
                f"CPU {time.process_time():.3f} s ({w.stats.cpu_before_first_job:.3f} s before "
                "its first job)",
                flush=True,
            )
        if w.ended == "idle" and not w.joined:  # reached the network, never a master
            raise BadInput(
                f"no master answered for run {keys.run_id!r} within --max-idle-s "
                f"{max_idle_s:g} s (is it started, and is that its --run-id?)"
            )


app.command("worker")(worker)
worker_app = _program_of(worker)


def master_main() -> int:
    """Entry point of ``evo-master``."""
    return run_typer_app(master_app, "evo-master")


def worker_main() -> int:
    """Entry point of ``evo-worker``."""
    return run_typer_app(worker_app, "evo-worker")


@app.command()
def replay(
    run_dir: Annotated[Path, typer.Argument(help="a run directory")],
    genome: Annotated[int | None, typer.Option(help="genome id (default: the best)")] = None,
    env: Annotated[int | None, typer.Option(help="one environment (default: all logged)")] = None,
    gif: Annotated[
        Path | None, typer.Option(help="render headless to this .gif (or .mp4 with ffmpeg)")
    ] = None,
    gui: Annotated[
        bool | None, typer.Option(help="pybullet GUI (default: when a display exists, no --gif)")
    ] = None,
) -> None:
    """Re-simulate a stored genome; check it reproduces its logged values."""
    from evo_iupg.master.replay import replay as do_replay

    result = do_replay(run_dir, genome, env, gif, gui=gui)
    for e, v in sorted(result.values.items()):
        logged = result.logged.get(e)
        status = (
            "" if logged is None else ("  = logged" if logged == v else f"  != logged {logged}")
        )
        print(f"genome {result.genome_id} env {e}: {[round(float(x), 6) for x in v]}{status}")
    if gif is not None:
        print(f"{gif}: {result.frames} frames")
    if not result.reproduced:
        print("evo: replay did not reproduce the logged values", file=sys.stderr)
        raise typer.Exit(1)


@app.command()
def report(
    run_dirs: Annotated[
        list[Path],
        typer.Argument(help="run directories, campaign directories, or symreg cost tables"),
    ],
    out: Annotated[
        Path | None,
        typer.Option(help="output directory (default RUN_DIR/report, CAMPAIGN_DIR/report)"),
    ] = None,
    depth: Annotated[
        int | None, typer.Option(help="symreg target depth of fig7.png (default 7, else deepest)")
    ] = None,
    min_runs: Annotated[
        int | None,
        typer.Option(
            help="Table II and Fig. 5 end at the last k this many runs conquered (the mean at "
            "k is over the runs that got there; default 2)"
        ),
    ] = None,
    successful_only: Annotated[
        bool,
        typer.Option(
            "--successful-only",
            help="Table II and Fig. 5 over the runs that conquered every environment only, as "
            "the paper averages (every k then over the same runs)",
        ),
    ] = False,
) -> None:
    """Figures (PNG, SVG) and a text summary of each run; with several robot runs, or
    campaign directories (campaign.json), the cost of shaping per task and stopping variant
    across them: report.md with Table II and the success rates, Fig. 5 per task, Fig. 6 and
    the cost model (cost_model.json: slopes of environments per genome against k,
    Kaplan-Meier medians of the cost to conquer k), from each run's summary.json and
    cost.json, or its events (a missing cost.json is written).
    Symreg runs and cost tables (bench/symreg_paper.py's, or a directory of them) get Fig. 7:
    the cost per generation with and without stopping over seeds, fits, intervals, hashes."""
    import shlex

    from evo_iupg.master.analysis.shaping import MIN_RUNS_AT_K, CurveRuns

    if min_runs is not None and min_runs < 1:
        raise BadInput(f"--min-runs {min_runs}: expected a whole number >= 1")
    command = shlex.join(
        ["evo", "report", *map(str, run_dirs)]
        + (["--depth", str(depth)] if depth is not None else [])
        + (["--min-runs", str(min_runs)] if min_runs is not None else [])
        + (["--successful-only"] if successful_only else [])
        + (["--out", str(out)] if out is not None else [])
    )
    curve_runs = CurveRuns(MIN_RUNS_AT_K if min_runs is None else min_runs, successful_only)
    try:
        fig7_results = _write_reports(run_dirs, out, command, depth, curve_runs)
    except BadInput:
        raise
    except (KeyError, TypeError, ValueError, AttributeError) as exc:
        # the report reads nothing but these files: a field of the wrong type or missing
        if debugging():
            raise
        where = ", ".join(map(str, run_dirs))
        raise BadInput(f"{where}: malformed run data ({one_line(exc)})") from None
    bad = [f"depth {r.depth} seed {p.seed}" for r in fig7_results for p in r.mismatches]
    if bad:
        print(
            f"evo: exactness check failed: front_history_sha256 differs with and without "
            f"stopping for {', '.join(bad)}",
            file=sys.stderr,
        )
        raise typer.Exit(1)


def _write_reports(
    run_dirs: list[Path], out: Path | None, command: str, depth: int | None, curve_runs: Any
) -> list[Any]:
    """Write what ``evo report`` writes for ``run_dirs``; the Fig. 7 results it checked."""
    from evo_iupg.master.analysis.costs import is_cost_source, is_run_dir
    from evo_iupg.master.analysis.generations import write_fig7
    from evo_iupg.master.analysis.shaping import (
        write_campaign_report,
        write_campaigns_report,
        write_runs_report,
    )
    from evo_iupg.master.analysis.sources import is_campaign_dir
    from evo_iupg.master.report import write_report
    from evo_iupg.master.rundir import EVENTS

    campaigns = [p for p in run_dirs if is_campaign_dir(p)]
    fig7_results = []
    if campaigns:
        if len(campaigns) < len(run_dirs):
            raise BadInput(
                f"{campaigns[0]}: a campaign directory is reported on its own or with other "
                "campaign directories, not with run directories"
            )
        if len(campaigns) == 1:
            text, paths, fig7_results = write_campaign_report(
                campaigns[0], out, command, depth, curve_runs
            )
        else:
            text, paths, fig7_results = write_campaigns_report(
                campaigns, out or Path("report"), command, depth, curve_runs
            )
        from evo_iupg.master.report import campaign_attainment

        paths = [*paths, *campaign_attainment(campaigns, out)]
        print(text, end="")
        for path in paths:
            print(path)
    else:
        fig7 = [is_cost_source(p) for p in run_dirs]
        if any(fig7) and not all(fig7):
            other = next(p for p, f in zip(run_dirs, fig7, strict=True) if not f)
            if not other.exists():
                raise BadInput(f"{other}: no such file or directory")
            raise BadInput(
                f"{other}: not a symreg run or cost table; Fig. 7 cannot pool it with the others"
            )
        runs = [p for p in run_dirs if not any(fig7) or is_run_dir(p)]
        # Fig. 7 needs pairs: several symreg runs, or cost tables; one symreg run gets its report
        do_fig7 = any(fig7) and (len(run_dirs) > 1 or len(runs) < len(run_dirs))
        if depth is not None and not do_fig7:
            raise BadInput("--depth applies to Fig. 7: give several symreg runs or cost tables")
        for run_dir in runs:
            if len(run_dirs) > 1 and run_dir.is_dir() and not (run_dir / EVENTS).exists():
                print(f"{run_dir}: no {EVENTS}, no figures of its own (its cost.json is used)")
                continue
            target = out / run_dir.name if out is not None and len(run_dirs) > 1 else out
            for path in write_report(run_dir, target):
                print(path)
        if do_fig7:
            text, paths, fig7_results = write_fig7(run_dirs, out or Path("report"), command, depth)
        elif len(run_dirs) > 1:
            text, paths, _ = write_runs_report(run_dirs, out or Path("report"), command, curve_runs)
        else:
            return []
        print(text, end="")
        for path in paths:
            print(path)
    return fig7_results


@app.command("config")
def config_(
    task: Annotated[str, typer.Argument(help="a registered task or module:Class")],
    preset: Annotated[str | None, typer.Option(help="show this preset's values")] = None,
) -> None:
    """List every config key of a task: default (or the preset's value), range and help."""
    from evo_iupg.common.core.config import describe_fields
    from evo_iupg.common.core.task import load_task_class

    cls = load_task_class(task)
    width = shutil.get_terminal_size((100, 24)).columns
    for line in describe_fields(cls.config_fields(), cls.presets, preset, width):
        print(line)


@app.command()
def check(
    task: Annotated[str, typer.Argument(help="a registered task or module:Class")],
    preset: PresetOpt = "tiny",
    config: ConfigOpt = None,
    set_: SetOpt = None,
    genomes: Annotated[
        int, typer.Option(min=1, max=10_000, help="random genomes, each in every environment")
    ] = 2,
    seed: Annotated[int, typer.Option(min=0, help="seed of the random genomes")] = 0,
) -> None:
    """Check a task keeps the contract early stopping relies on (H <= hmax, determinism), at
    --preset (default tiny, quick: give the preset you run to check its steps and sizes)."""
    from evo_iupg.common.core.task_check import check_task
    from evo_iupg.master.run import build, resolve_spec

    spec = resolve_spec(task, preset, "none", config, parse_assignments(set_ or []), None)
    built = build(spec)[0]
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        problems = check_task(built, genomes=genomes, seed=seed)
    # what the task's own checker advises (gymnasium's check_env): shown, not a failure
    for note in dict.fromkeys(_plain(str(w.message)) for w in caught):
        print(f"{task}: warning: {note}")
    for problem in problems:
        print(f"{task}: {problem}")
    if problems:
        raise typer.Exit(1)
    print(
        f"{task}: contract holds at preset {spec.preset} (hmax bounds, determinism, steps, "
        "genome encoding)"
    )


def _plain(message: str) -> str:
    """A warning's text on one line, without terminal colours or a ``WARN:`` tag."""
    text = " ".join(re.sub(r"\x1b\[[0-9;]*m", "", message).split())
    return text.removeprefix("WARN: ")


@app.command()
def bench(
    task: Annotated[str, typer.Argument(help="quadruped or arm")],
    episodes: Annotated[int, typer.Option(min=1, help="episodes per measurement")] = 9,
    preset: PresetOpt = "paper",
    json_: Annotated[bool, typer.Option("--json", help="print JSON only")] = False,
) -> None:
    """Evaluator steps/s against raw physics stepping of the same robot."""
    import json as json_module

    from evo_iupg.master.run import build, resolve_spec
    from evo_iupg.worker.bench import bench as measure

    spec = resolve_spec(task, preset, "both", None, {}, None)
    sim_task, _ = build(spec)
    from evo_iupg.common.tasks.sim import SimulatedTask

    if not isinstance(sim_task, SimulatedTask):
        raise BadInput(f"task {task} has no physics to benchmark")
    try:
        figures = measure(sim_task, episodes)
    finally:
        sim_task.close()
    if json_:
        print(json_module.dumps(figures))
    else:
        print(
            f"{task}: raw {figures['raw_steps_per_s']:.0f} steps/s, evaluator "
            f"{figures['evaluator_steps_per_s']:.0f} steps/s, "
            f"cost ratio {figures['cost_ratio']:.2f}"
        )


@app.command()
def dashboard(
    directory: Annotated[Path, typer.Argument(help="a run directory or a campaign directory")],
    port: Annotated[
        int, typer.Option(min=0, max=65535, help="port to serve on (0: any free one)")
    ] = 8765,
    host: Annotated[
        str, typer.Option(help="address to listen on (another than 127.0.0.1 opens it to others)")
    ] = "127.0.0.1",
) -> None:
    """A live web page of a run or a campaign (it only reads the directory); Ctrl-C stops it."""
    from evo_iupg.master.dashboard import serve

    _keeps_no_run()
    serve(directory, host, port)


def router(
    listen: Annotated[
        list[str], typer.Option(help="endpoint this site's workers connect to (repeatable)")
    ],
    connect: Annotated[
        list[str] | None,
        typer.Option(
            help="the master's (or its site's router's) endpoint (repeatable; none: a hub that "
            "master and workers connect to)"
        ),
    ] = None,
    zenoh_config: ZenohConfigOpt = None,
    lease_ms: LeaseOpt = None,
) -> None:
    """Route a second site's workers to the master: a Zenoh router, stateless (Ctrl-C stops it)."""
    import logging

    from evo_iupg.common.transport.router import serve
    from evo_iupg.common.transport.session import session_config

    _keeps_no_run()
    logging.basicConfig(level=logging.INFO, format="%(name)s: %(message)s")
    # no --connect: the config file's endpoints, if it names any; else a hub
    served = serve(session_config("router", listen, connect, zenoh_config, lease_ms))
    print(f"router: served {served:.1f} s")


app.command("router")(router)
router_app = _program_of(router)


def router_main() -> int:
    """Entry point of ``evo-router``."""
    return run_typer_app(router_app, "evo-router")


#: what ``evo --help`` lists for each command: whole, within 80 columns (click cuts a
#: command's first docstring sentence to the terminal's width, mid-word)
SHORT_HELP = {
    "run": "Run one experiment here, or continue one (--resume).",
    "campaign": "Run every run of a plan; run it again to resume.",
    "master": "Serve a run to evo-worker processes over Zenoh.",
    "worker": "Evaluate the jobs of an evo-master's run.",
    "replay": "Re-simulate a stored genome and check its fitness.",
    "report": "Figures and tables of runs or campaigns.",
    "config": "List a task's config keys, values, ranges and help.",
    "check": "Check a task keeps the contract stopping relies on.",
    "bench": "Evaluator steps/s against raw physics stepping.",
    "dashboard": "A live web page of a run or a campaign.",
    "router": "Join a second site's workers to the master.",
}
for _info in app.registered_commands:
    _name = _info.name or _info.callback.__name__.replace("_", "-")
    _info.short_help = SHORT_HELP.get(_name, _info.short_help)


def main(argv: list[str] | None = None) -> int:
    """Entry point of ``evo``."""
    return run_typer_app(app, "evo", argv)


if __name__ == "__main__":
    sys.exit(main())
