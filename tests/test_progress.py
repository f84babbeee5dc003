"""The live view: the panel's text from known snapshots, and `evo run` on a terminal, in a pipe
and with --quiet."""

from __future__ import annotations

import fcntl
import os
import select
import struct
import subprocess
import termios
import time

import pytest
from cli_runner import command, evo
from evo_iupg.common.core.evaluator import evaluate
from evo_iupg.master.progress import (
    PANEL_WIDTH,
    Snapshot,
    binding_limit,
    budget_text,
    eta_s,
    panel_rows,
    plain_line,
    render_panel,
    saved_percents,
    snapshot,
)
from evo_iupg.master.run import build, resolve_spec

REDRAW = b"\r\x1b[2K\x1b[1A"  # rich Live: back to the top of the panel before drawing it again
TITLE = "quadruped [tiny] seed 0 stopping both"


def snap(**kw) -> Snapshot:
    base = {
        "title": TITLE,
        "wall_s": 90.0,
        "evaluations": 40,
        "stopped": 10,
        "steps_simulated": 600,
        "steps_by_variant": {"ws0bs0": 1000, "ws1bs0": 900, "ws0bs1": 700, "ws1bs1": 600},
        "limits": {"evaluations": (40.0, 80.0), "cpu": (90.0, 100.0)},
        "conquered": (3, 12),
        "training_set": 4,
        "front_size": 5,
    }
    return Snapshot(**{**base, **kw})


def rows(s: Snapshot) -> dict[str, str]:
    return dict(panel_rows(s))


# ------------------------------------------------------------------- the pure part
def test_the_binding_budget_is_the_limit_with_the_largest_fraction_used():
    # evaluations 50% used, CPU 90%: the CPU budget binds, 10 s left at the rate so far
    s = snap()
    assert binding_limit(s) == ("cpu", 90.0, 100.0)
    assert eta_s(0.9, 90.0) == pytest.approx(10.0)
    assert rows(s)["budget"] == "cpu 0:01:30/0:01:40 90%  ETA 0:00:10"
    # evaluations 75% used, CPU 10%: now the evaluations bind; 30 s for 75%: 10 s to go
    s = snap(wall_s=30.0, limits={"evaluations": (60.0, 80.0), "cpu": (10.0, 100.0)})
    assert binding_limit(s) == ("evaluations", 60.0, 80.0)
    assert rows(s)["budget"] == "evaluations 60/80 75%  ETA 0:00:10"
    # nothing used yet: no ETA to extrapolate; no limit at all: said so
    assert rows(snap(wall_s=0.0, limits={"steps": (0.0, 500.0)}))["budget"] == (
        "steps 0/500 0%  ETA ?"
    )
    # start-up CPU before the first evaluation is in: extrapolating it would say hundreds of hours
    assert rows(snap(evaluations=0, limits={"cpu": (0.3, 108000.0)}))["budget"] == (
        "cpu 0:00:00/30:00:00 0%  ETA ?"
    )
    assert rows(snap(limits={}))["budget"] == "no limit set"


def test_conquered_shows_k_of_12_environments_and_the_training_set():
    assert rows(snap())["conquered"] == "3/12 environments (training set 4)"
    assert "generation" not in rows(snap())
    crowding = snap(conquered=None, training_set=None, generations=(2, 6), front_size=None)
    assert rows(crowding)["generation"] == "2/6 completed"
    assert "conquered" not in rows(crowding) and "front" not in rows(crowding)


def test_saved_percentages_of_each_stopping_kind_against_no_stopping():
    s = snap()
    assert saved_percents(s) == pytest.approx(
        {"within": 10.0, "between": 30.0, "both": 40.0, "this run": 40.0}
    )
    assert rows(s)["steps saved"] == "within 10.0%  between 30.0%  both 40.0%  this run 40.0%"
    empty = snap(steps_by_variant=dict.fromkeys(("ws0bs0", "ws1bs0", "ws0bs1", "ws1bs1"), 0))
    assert rows(empty)["steps saved"] == "within -  between -  both -  this run -"


def test_rate_front_and_workers_rows():
    r = rows(snap(workers_alive=3))
    assert r["evaluations"] == "40 at 0.4/s, 10 stopped (25%), 600 steps, elapsed 0:01:30"
    assert r["front"] == "5"
    assert r["workers"] == "3 alive"
    assert "workers" not in rows(snap())  # a serial run has no workers to count


@pytest.mark.parametrize("width", [60, 80, 110])
def test_the_budget_row_keeps_its_text_on_one_line_on_a_narrow_terminal(width):
    from rich.console import Console

    console = Console(width=width, force_terminal=False, color_system=None)
    with console.capture() as capture:
        console.print(render_panel(snap(), min(width, PANEL_WIDTH)))
    lines = capture.get().splitlines()
    budget = next(line for line in lines if "budget" in line)
    assert budget_text(snap()) in budget  # the ETA not wrapped onto the next line
    assert "━" in budget and all(len(line) <= width for line in lines)  # the bar is there


def test_the_plain_line_is_one_line_with_the_same_facts():
    line = plain_line(snap(workers_alive=2))
    assert "\n" not in line and "\x1b" not in line
    assert line == (
        "cpu 0:01:30/0:01:40 90%  ETA 0:00:10 | conquered 3/12 | 40 evals 0.4/s 10 stopped | "
        "front 5 | saved within 10.0%  between 30.0%  both 40.0%  this run 40.0% | workers 2"
    )


def test_snapshot_of_real_searches_finds_their_limits_and_progress():
    sets = {"budget.evaluations": "80", "budget.steps": "0", "budget.wall_s": "0"}
    _, ga = build(resolve_spec("synthetic:SyntheticTask", "tiny", "both", None, sets, seed=1))
    s = snapshot(ga, "t", workers_alive=4)
    assert set(s.limits) == {"evaluations", "cpu"}  # the ones set
    assert s.limits["evaluations"] == (0.0, 80.0)
    assert s.conquered == (0, 4) and s.training_set == 1 and s.generations is None
    assert s.workers_alive == 4
    spec = resolve_spec("symreg", "tiny", "both", None, {"budget.cpu_s": "3600"}, seed=1)
    task, crowding = build(spec)
    c = snapshot(crowding, "t")
    assert c.generations == (0, 6) and c.conquered is None
    assert c.limits["generations"] == (0.0, 6.0)
    # the first generation under way: half its members evaluated is a quarter of it done,
    # and the generations, not the CPU budget (a few ms of 3600 s), are the binding limit
    population = len(crowding.population)
    for _ in range(population // 2):
        crowding.tell(evaluate(task, crowding.ask(), 1, spec.stopping))
    c = snapshot(crowding, "t")
    assert c.generations == (0, 6) and c.limits["generations"] == (0.25, 6.0)
    assert binding_limit(c)[0] == "generations"
    while len(crowding.milestones) < 1:  # its members, then its children
        crowding.tell(evaluate(task, crowding.ask(), 1, spec.stopping))
    assert snapshot(crowding, "t").limits["generations"] == (1.0, 6.0)
    assert crowding.counters.evaluations == 2 * population
    task.close()


# ------------------------------------------------------------------- evo run
def run_in_pty(args: list[str], timeout: float = 180.0) -> tuple[int, bytes]:
    """``evo ARGS`` with stdin, stdout and stderr on a pseudo-terminal; all it wrote."""
    master, slave = os.openpty()
    fcntl.ioctl(slave, termios.TIOCSWINSZ, struct.pack("HHHH", 40, 120, 0, 0))
    env = {
        k: v
        for k, v in os.environ.items()
        if k not in {"NO_COLOR", "FORCE_COLOR", "TTY_COMPATIBLE", "TTY_INTERACTIVE", "COLUMNS"}
    }
    env["TERM"] = "xterm-256color"
    proc = subprocess.Popen(
        [*command("evo"), *args], stdin=slave, stdout=slave, stderr=slave, env=env
    )
    os.close(slave)
    out = b""
    deadline = time.monotonic() + timeout
    try:
        while time.monotonic() < deadline:
            ready, _, _ = select.select([master], [], [], 0.2)
            if not ready:
                continue
            try:
                data = os.read(master, 65536)
            except OSError:  # EIO: every writer has closed the terminal
                break
            if not data:
                break
            out += data
        else:
            proc.kill()
            pytest.fail(f"evo {' '.join(args)} did not finish in {timeout} s:\n{out!r}")
        return proc.wait(timeout=30), out
    finally:
        os.close(master)
        if proc.poll() is None:
            proc.kill()
            proc.wait()


def test_on_a_terminal_the_panel_is_redrawn_in_place_then_the_summary(tmp_path):
    out_dir = tmp_path / "run"
    rc, out = run_in_pty(
        ["run", "symreg", "--preset", "tiny", "--workers", "0", "--set", "generations=20",
         "--out", str(out_dir)]
    )  # fmt: skip
    assert rc == 0, out
    # drawn more than once in place: the first drawing, at least one redraw during the run
    # (every 0.25 s, the run takes about a second) and the final state
    assert out.count(REDRAW) >= 3, out
    text = out.decode(errors="replace")
    assert "symreg [tiny] seed 0 stopping both" in text
    assert "generations 20/20 100%" in text  # the final state, drawn before the summary
    summary = f"{out_dir}: success=True (generations)"
    assert summary in text
    assert out.rindex(summary.encode()) > out.rindex(REDRAW)


def test_piped_it_prints_plain_lines_without_escape_sequences(tmp_path):
    out_dir = tmp_path / "run"
    result = evo("run", "symreg", "--preset", "tiny", "--workers", "0", "--out", str(out_dir))
    assert result.returncode == 0, result.stderr
    assert "\x1b" not in result.stderr and "\x1b" not in result.stdout
    lines = result.stderr.splitlines()
    assert lines[0] == "symreg [tiny] seed 0 stopping both"
    assert len(lines) >= 3 and all(" | " in line for line in lines[1:])
    assert lines[-1].startswith("generations 6/6 100%")  # the final state
    assert "generation 6/6 |" in lines[-1] and "saved within" in lines[-1]
    assert result.stdout.startswith(f"{out_dir}: success=True")


def test_quiet_prints_only_the_summary_even_on_a_terminal(tmp_path):
    out_dir = tmp_path / "run"
    rc, out = run_in_pty(
        ["run", "symreg", "--preset", "tiny", "--workers", "0", "--quiet", "--out", str(out_dir)]
    )
    assert rc == 0, out
    lines = out.decode().splitlines()
    assert len(lines) == 1 and lines[0].startswith(f"{out_dir}: success=True"), out
    assert b"\x1b" not in out


@pytest.mark.slow
def test_local_workers_print_nothing_on_the_masters_terminal(tmp_path):
    out_dir = tmp_path / "run"
    rc, out = run_in_pty(
        ["run", "quadruped", "--preset", "tiny", "--workers", "2", "--out", str(out_dir)]
    )
    assert rc == 0, out
    text = out.decode(errors="replace")
    assert "pybullet build time" not in text and "Warning" not in text, text
    assert "workers" in text and "alive" in text  # the master counts them in its panel
    # nothing but the panel (box lines, drawn in place) and the summary line
    plain = text.replace("\x1b[?25l", "").replace("\x1b[?25h", "")
    last = [line for line in plain.splitlines() if line.strip()][-1]
    assert last.startswith(f"{out_dir}: success="), text
    assert all(
        line.lstrip("\r").startswith(("\x1b", "│", "╭", "╰", f"{out_dir}:"))
        for line in plain.splitlines()
        if line.strip()
    ), text
