"""`evo run --resume`: a killed serial run continues from its checkpoint to the very history
an uninterrupted run has; run directories hold one run; corrupted checkpoints fall back."""

from __future__ import annotations

import json
import signal
import subprocess
import time
from pathlib import Path

import pytest
from cli_runner import command, evo

SETS = [
    "--set", "population=100", "--set", "generations=20", "--set", "points=10",
    "--set", "vector_length=2000", "--set", "checkpoint_s=0.2",
]  # fmt: skip
RUN = ["run", "symreg", "--preset", "tiny", "--workers", "0", "--quiet", "--seed", "3", *SETS]


def summary(run_dir: Path) -> dict:
    return json.loads((run_dir / "summary.json").read_text())


def evaluation_events(run_dir: Path) -> list[dict]:
    rows = [json.loads(line) for line in (run_dir / "events.jsonl").read_text().splitlines()]
    return [r for r in rows if r["type"] == "evaluation"]


def kill_after_checkpoints(args: list[str], run_dir: Path) -> None:
    """SIGKILL the run once it has written two checkpoints (the newest and the one before)."""
    proc = subprocess.Popen(args, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    deadline = time.monotonic() + 60
    try:
        while time.monotonic() < deadline and proc.poll() is None:
            if (run_dir / "checkpoint.prev.pkl").exists():
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the run ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=10)


@pytest.mark.slow
def test_a_killed_serial_run_resumes_to_the_uninterrupted_history(tmp_path):
    whole, cut = tmp_path / "whole", tmp_path / "cut"
    assert evo(*RUN, "--out", str(whole)).returncode == 0
    kill_after_checkpoints([*command("evo"), *RUN, "--out", str(cut)], cut)
    assert not (cut / "summary.json").exists()
    resumed = evo("run", "--resume", str(cut), "--workers", "0", "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    a, b = summary(whole), summary(cut)
    assert a["front_history_sha256"] == b["front_history_sha256"]
    assert a["evaluations"] == b["evaluations"] == len(evaluation_events(cut))
    assert a["steps_simulated"] == b["steps_simulated"]
    # the log holds every evaluation exactly once: each job's answer appears once
    jobs = [
        (e["genome_id"], e["generation"], e["training_set_size"]) for e in evaluation_events(cut)
    ]
    assert len(jobs) == len(set(jobs))
    # the per-point outputs (100 x 20 x 2000 floats, 32 MB) are recomputed, not stored
    assert (cut / "checkpoint.pkl").stat().st_size < 2_000_000
    # resumed once more, the finished run runs nothing and leaves its files as its end did,
    # whether resumed by evo run or by evo master (which then opens no session)
    files = {p.name: p.read_bytes() for p in cut.iterdir()}
    again = evo("run", "--resume", str(cut), "--workers", "0", "--quiet")
    served = evo("master", "symreg", "--run-id", "again", "--resume", str(cut),
                 "--listen", "tcp/127.0.0.1:9", "--quiet")  # fmt: skip
    for answer in (again, served):
        assert answer.returncode == 0, answer.stderr
        assert "finished before (generations); nothing to resume" in answer.stderr
        assert f"evaluations={b['evaluations']}" in answer.stdout
    assert {p.name: p.read_bytes() for p in cut.iterdir()} == files


def test_a_second_run_into_a_run_directory_is_refused_and_leaves_it_untouched(tmp_path):
    out = tmp_path / "run"
    first = ["run", "symreg", "--preset", "tiny", "--workers", "0", "--quiet", "--out", str(out)]
    assert evo(*first, "--seed", "1").returncode == 0
    before = {p.name: p.read_bytes() for p in out.iterdir()}
    second = evo(*first, "--seed", "2")
    assert second.returncode == 2
    assert second.stderr.strip().count("\n") == 0 and "--resume" in second.stderr
    assert {p.name: p.read_bytes() for p in out.iterdir()} == before


def test_a_corrupted_checkpoint_falls_back_to_the_previous_one(tmp_path):
    cut = tmp_path / "cut"
    kill_after_checkpoints([*command("evo"), *RUN, "--out", str(cut)], cut)
    latest = cut / "checkpoint.pkl"
    latest.write_bytes(latest.read_bytes()[:100] + b"garbage" * 50)
    resumed = evo("run", "--resume", str(cut), "--workers", "0", "--quiet")
    assert resumed.returncode == 0, resumed.stderr
    assert "checksum mismatch" in resumed.stderr and "checkpoint.prev.pkl" in resumed.stderr
    assert summary(cut)["evaluations"] == len(evaluation_events(cut))


def test_checkpoints_that_are_both_unusable_give_one_line_and_exit_2(tmp_path):
    cut = tmp_path / "cut"
    kill_after_checkpoints([*command("evo"), *RUN, "--out", str(cut)], cut)
    (cut / "checkpoint.pkl").write_bytes(b"nonsense")
    (cut / "checkpoint.prev.pkl").write_bytes(b"")
    resumed = evo("run", "--resume", str(cut), "--workers", "0", "--quiet")
    assert resumed.returncode == 2
    assert resumed.stderr.count("\n") == 1 and "not a checkpoint" in resumed.stderr


@pytest.fixture
def small_filesystem(tmp_path):
    """A 1 MiB tmpfs of our own (root only): a disk that fills up."""
    import os
    import shutil

    mount = tmp_path / "disk"
    mount.mkdir()
    if os.geteuid() != 0 or shutil.which("mount") is None:
        pytest.skip("needs root and mount for a small tmpfs")
    made = subprocess.run(
        ["mount", "-t", "tmpfs", "-o", "size=1m", "tmpfs", str(mount)],
        capture_output=True, text=True, check=False,
    )  # fmt: skip
    if made.returncode != 0:
        pytest.skip(f"cannot mount a tmpfs here: {made.stderr.strip()}")
    try:
        yield mount
    finally:
        subprocess.run(["umount", "-l", str(mount)], check=False)


def test_full_disk_stops_the_run_in_one_line_and_it_resumes_after_room_is_made(
    small_filesystem,
):
    filler = small_filesystem / "filler"
    # 64 KiB left: the config, the log of the first 0.1 s and a checkpoint (about 18 kB, in 4
    # KiB pages, plus its temporary copy) fit however fast the machine; the whole run does not
    filler.write_bytes(b"\0" * (1024 - 64) * 1024)
    run_dir = small_filesystem / "run"
    # quadruped: small checkpoints, often, so some are written before the disk fills
    quad = ["run", "quadruped", "--preset", "tiny", "--workers", "0", "--quiet", "--seed", "2"]
    quad += ["--set", "budget.evaluations=150", "--set", "checkpoint_s=0.1"]
    res = evo(*quad, "--out", str(run_dir), timeout=120)
    assert res.returncode == 1, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert "No space left on device" in lines[0] and f"--resume {run_dir}" in lines[0]
    assert not list(run_dir.glob(".*.tmp"))  # no half-written file left taking the room
    filler.unlink()  # make room, then continue
    again = evo("run", "--resume", str(run_dir), "--workers", "0", "--quiet", timeout=120)
    assert again.returncode == 0, again.stderr
    done = summary(run_dir)
    assert done["stop_reason"] != "failed" and done["evaluations"] > 0
    assert len(evaluation_events(run_dir)) == done["evaluations"]  # every evaluation once


def test_a_log_shorter_than_its_checkpoint_counted_is_said_and_not_padded(tmp_path, capsys):
    from evo_iupg.master.rundir import RunDir

    rundir = RunDir(tmp_path / "run")
    rundir.write_config({"task": "synthetic"})
    rundir.log([{"type": "start"}, {"type": "evaluation", "evaluations": 1}])
    offset = rundir.events_size()
    rundir.close()
    log = tmp_path / "run" / "events.jsonl"
    log.write_bytes(log.read_bytes()[:10])  # a machine's crash took the end
    again = RunDir(tmp_path / "run", resume=True)
    again.truncate_events(offset)
    again.log([{"type": "resume"}])
    again.close()
    assert b"\0" not in log.read_bytes()
    assert log.read_bytes().endswith(b'{"type":"resume"}\n')
    assert f"before the {offset} its checkpoint counted" in capsys.readouterr().err


def test_a_run_made_before_a_config_key_existed_resumes_with_its_default(tmp_path):
    """config.json holds the keys of its day: a key added since (on_failure) takes its
    default, the behaviour the run had, instead of failing the resume on a missing key."""
    import sys

    from evo_iupg.common.core.config import PARETO_FIELDS
    from evo_iupg.master.run import discards_failed_genomes, resolve_spec, spec_from_run_dir

    sys.path.insert(0, str(Path(__file__).parent))  # the synthetic task
    spec = resolve_spec("synthetic:SyntheticTask", "tiny", "both", None, {}, seed=1)
    old = {k: v for k, v in spec.config.items() if k != "on_failure"}
    (tmp_path / "config.json").write_text(
        json.dumps({"task": spec.task_name, "preset": "tiny", "stopping": "both", "config": old})
    )
    again = spec_from_run_dir(tmp_path)
    assert again.config["on_failure"] == PARETO_FIELDS["on_failure"].default == "stop"
    assert not discards_failed_genomes(again)
    assert {k: again.config[k] for k in old} == old


@pytest.fixture
def hang_up_restored():
    """This process's SIGHUP disposition and the stop record, as they were before the test."""
    from evo_iupg.master.run import StopRequest

    before = signal.getsignal(signal.SIGHUP)
    yield
    signal.signal(signal.SIGHUP, before)
    StopRequest.received, StopRequest.forced = None, False


def test_a_hang_up_asks_a_run_to_stop_as_ctrl_c_does(hang_up_restored):
    # a dropped ssh session: the master checkpoints and stops instead of dying mid-write
    import os

    from evo_iupg.master.run import StopRequest

    signal.signal(signal.SIGHUP, signal.SIG_DFL)
    with StopRequest() as stop:
        os.kill(os.getpid(), signal.SIGHUP)
        deadline = time.monotonic() + 5
        while not stop.requested and time.monotonic() < deadline:
            time.sleep(0.01)
        assert stop.requested and StopRequest.received == signal.SIGHUP
    assert signal.getsignal(signal.SIGHUP) == signal.SIG_DFL  # given back on the way out


def test_under_nohup_a_hang_up_is_still_ignored(hang_up_restored):
    import os

    from evo_iupg.master.run import StopRequest

    signal.signal(signal.SIGHUP, signal.SIG_IGN)  # what nohup leaves a process
    with StopRequest() as stop:
        assert signal.getsignal(signal.SIGHUP) == signal.SIG_IGN
        os.kill(os.getpid(), signal.SIGHUP)  # would end this test process if not ignored
        time.sleep(0.2)
        assert not stop.requested and StopRequest.received is None


def test_a_checkpoint_copied_in_from_another_run_is_refused_in_one_line(tmp_path):
    """Another run's checkpoint (another seed here) would go on with that run's population
    under this directory's config and name."""
    cut, other = tmp_path / "cut", tmp_path / "other"
    kill_after_checkpoints([*command("evo"), *RUN, "--out", str(cut)], cut)
    seed_4 = [*RUN[: RUN.index("--seed")], "--seed", "4", *SETS]
    kill_after_checkpoints([*command("evo"), *seed_4, "--out", str(other)], other)
    for name in ("checkpoint.pkl", "checkpoint.prev.pkl"):
        (cut / name).write_bytes((other / name).read_bytes())
    resumed = evo("run", "--resume", str(cut), "--workers", "0", "--quiet")
    assert resumed.returncode == 2, resumed.stderr
    (line,) = resumed.stderr.strip().splitlines()
    assert "the checkpoint is of another run (config key 'seed' 4, not 3)" in line, line


def test_a_checkpoint_compares_only_the_config_keys_both_runs_know():
    from evo_iupg.master.run import _other_run

    mine = {"task": "t", "preset": "tiny", "stopping": "both", "config": {"seed": 3, "new": 1}}
    old = {**mine, "config": {"seed": 3}}  # written before the key "new" existed
    assert _other_run(old, mine) == ""
    assert _other_run({**mine, "stopping": "none"}, mine) == "stopping 'none', not 'both'"
    assert _other_run({**mine, "config": {"seed": 3, "new": 2}}, mine).startswith("config key")
