"""The ``evo`` command as a user runs it: exactness pair and bad input, in real processes."""

from __future__ import annotations

import json
import os
import subprocess

import pytest
from cli_runner import command, evo
from evo_iupg.master.embedded import free_loopback_port

# the installed console script next to this interpreter, as a user would call it


def test_symreg_tiny_exactness_pair(tmp_path):
    common = ["run", "symreg", "--preset", "tiny", "--seed", "11", "--workers", "0"]
    common += ["--deterministic", "--quiet"]
    a = evo(*common, "--stopping", "none", "--out", str(tmp_path / "A"))
    b = evo(*common, "--stopping", "both", "--out", str(tmp_path / "B"))
    assert a.returncode == 0, a.stderr
    assert b.returncode == 0, b.stderr
    sa = json.loads((tmp_path / "A" / "summary.json").read_text())
    sb = json.loads((tmp_path / "B" / "summary.json").read_text())
    assert sa["front_history_sha256"] == sb["front_history_sha256"]
    assert sb["steps_simulated"] < sa["steps_simulated"]
    assert sa["steps_by_variant"]["ws1bs1"] == sb["steps_simulated"]
    assert sa["evaluations"] == sb["evaluations"]
    for key in ("task", "seed", "stopping", "success", "generations", "wall_s", "cpu_s"):
        assert key in sb
    events = (tmp_path / "B" / "events.jsonl").read_text().splitlines()
    assert len(events) > 10 and all(json.loads(line)["type"] for line in events)
    assert (tmp_path / "B" / "best.json").exists()


BAD_CONFIG_TOML = "population = [unclosed\n"


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["run", "nosuchtask"], "unknown task"),
        (["run", "symreg", "--set", "nosuchkey=1"], "nosuchkey"),
        # crowding compares each child with its parent: no genome can be left out
        (["run", "symreg", "--set", "on_failure=discard"], "on_failure"),
        (["run", "quadruped", "--set", "on_failure=skip"], "'skip' is not one of stop, discard"),
        (["run", "symreg", "--set", "population=-5"], "population"),
        (["run", "symreg", "--set", "population=many"], "population"),
        (["run", "symreg", "--set", "novalue"], "novalue"),
        (["run", "symreg", "--stopping", "sometimes"], "stopping"),
        (["run", "symreg", "--preset", "huge"], "huge"),
        (["run", "symreg", "--workers", "-1"], "workers"),
        (["run", "symreg", "--bogus-flag"], "bogus"),
        (["run", "symreg", "--config", "{missing}"], "missing.toml"),
        (["run", "symreg", "--config", "{malformed}"], "malformed.toml"),
        (["run", "symreg", "--config", "{badjson}"], "badjson.json"),
        (["master", "symreg", "--listen", "tcp/127.0.0.1:7447", "--lease-ms", "-5"], "lease-ms"),
        (
            ["master", "symreg", "--listen", "tcp/127.0.0.1:7447", "--lease-ms", "9" * 20],
            "less than or equal to 86400000",
        ),
        (["report", "{missing}", "{missing}", "--min-runs", "0"], "--min-runs 0: expected"),
        # past what the wire carries (signed 64 bits): refused, not a crash in the first job
        (["run", "symreg", "--set", "budget.evaluations=" + "9" * 20], "above the maximum"),
        (["run", "symreg", "--config", "{huge}"], "'budget.evaluations': 1e+99 is above the max"),
        (["run", "symreg", "--config", "{deep}"], "malformed config file"),
    ],
)
def test_bad_input_exits_2_with_one_line(tmp_path, args, needle):
    (tmp_path / "malformed.toml").write_text(BAD_CONFIG_TOML)
    (tmp_path / "badjson.json").write_text('{"population": ')
    (tmp_path / "huge.toml").write_text("[budget]\nevaluations = 1e99\n")
    (tmp_path / "deep.json").write_text("[" * 100_000)  # nested past the parser's recursion
    paths = {
        "huge": str(tmp_path / "huge.toml"),
        "deep": str(tmp_path / "deep.json"),
        "missing": str(tmp_path / "missing.toml"),
        "malformed": str(tmp_path / "malformed.toml"),
        "badjson": str(tmp_path / "badjson.json"),
    }
    args = [a.format(**paths) for a in args]
    res = evo(*args, "--out", str(tmp_path / "out"), cwd=tmp_path, timeout=60)
    assert res.returncode == 2, (res.stdout, res.stderr)
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr
    assert needle in lines[0]
    assert "Traceback" not in res.stderr
    assert not (tmp_path / "out").exists()


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["run", ":"], "module:Class"),
        (["run", ".x:Y"], "module:Class"),
        (["run", "evo_iupg.common.core.task:Task"], "abstract"),
        (["run", "os:path"], "not a Task subclass"),
        (["run", "symreg", "--out", "/dev/null"], "not a directory"),
        (["run", "symreg", "--out", "{somefile}/sub"], "cannot create"),
        (["run", "symreg", "--out", "/proc/nope/x"], "cannot create"),
        (["run", "quadruped", "--set", "nosuchkey=1"], "'nosuchkey' (evo config <task> lists"),
        (["run", "quadruped", "--set", "mutation_rat=0.1"], "(did you mean 'mutation_rate'?)"),
        (["run", "arm", "--set", "objectives=2"], "objectives"),
        (["run", "symreg", "--deterministic", "--workers", "2"], "--deterministic"),
        (["run", "--resume", "{tmp}"], "is this a run directory"),
        (["run"], "TASK"),
        (["replay", "{tmp}"], "config.json"),
        (["run", "symreg", "--set", "order=random"], "order"),
        (["run", "quadruped", "--set", "dominance=weak"], "dominance"),
        (["run", "quadruped", "--set", "thresholds=0.5,inf,0.5"], "expected finite numbers"),
        (["run", "quadruped", "--set", "population=many"], "'many': expected an integer"),
        (["run", "quadruped", "--set", "thresholds=" + "[" * 3000], "expected finite numbers"),
        # an empty id names no key space: refused by every command alike
        (["worker", "--run-id", "", "--connect", "tcp/127.0.0.1:1"], "--run-id '': must be"),
        (["worker", "--id", "", "--connect", "tcp/127.0.0.1:1"], "--id '': must be"),
        (["worker", "--campaign", "", "--connect", "tcp/127.0.0.1:1"], "campaign id '': must"),
        (["campaign", "{plan}", "--campaign-id", "", "--out", "{tmp}/c"], "campaign id '': must"),
    ],
)
def test_task_references_paths_and_robot_tasks_give_one_line_and_exit_2(tmp_path, args, needle):
    (tmp_path / "somefile").write_text("")
    (tmp_path / "plan.toml").write_text('seeds = [1]\n[[runs]]\ntask = "symreg"\npreset = "tiny"\n')
    paths = {"somefile": tmp_path / "somefile", "tmp": tmp_path, "plan": tmp_path / "plan.toml"}
    args = [a.format(**paths) for a in args]
    res = (
        evo(*args, "--preset", "tiny", cwd=tmp_path, timeout=60)
        if args[0] == "run"
        else evo(*args, cwd=tmp_path, timeout=60)
    )
    assert res.returncode == 2, (res.stdout, res.stderr)
    assert res.stdout == ""
    lines = res.stderr.strip().splitlines()
    assert len(lines) == 1, res.stderr  # no pybullet banner, no traceback
    assert needle in lines[0]


@pytest.mark.parametrize(
    ("args", "needle"),
    [
        (["--listen", "tcp/127.0.0.1:99999"], "bad endpoint 'tcp/127.0.0.1:99999': write it as"),
        (["--listen", "bogus:endpoint"], "Endpoints must be of the form"),
        (["--listen", 'say"hi"'], '[#<config>]: say"hi"'),  # quoted, in Rust's debug form
        (["--zenoh-config", "{tmp}/none.json5"], "No such file or directory"),
    ],
)
def test_a_master_that_cannot_open_its_session_says_why_in_one_line_and_makes_no_run_dir(
    tmp_path, args, needle
):
    argv = ["quadruped", "--run-id", "e1", "--preset", "tiny", "--quiet"]
    argv += [a.format(tmp=tmp_path) for a in args] + ["--out", str(tmp_path / "out")]
    for _ in range(2):  # the same command again meets the same problem, not a run dir
        res = subprocess.run(
            [*command("evo-master"), *argv], capture_output=True, text=True, timeout=60
        )
        assert res.returncode == 2, res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert needle in line and ".rs:" not in line, line  # no Rust source locations
        assert not (tmp_path / "out").exists()


def test_a_worker_that_reaches_no_master_within_max_idle_says_so_in_one_line():
    argv = ["--run-id", "e2", "--connect", f"tcp/127.0.0.1:{free_loopback_port()}"]
    res = subprocess.run(
        [*command("evo-worker"), *argv, "--max-idle-s", "1"],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2, res.stderr
    (line,) = res.stderr.strip().splitlines()
    assert "no master reached within --max-idle-s 1 s" in line and ".rs:" not in line, line


def test_endpoints_zenoh_takes_pass_the_check():
    from evo_iupg.common.transport.session import checked_endpoint

    for endpoint in ["tcp/127.0.0.1:7447", "tcp/[::1]:7447", "tcp/[fe80::1%eth0]:7447",
                     "tls/master-1.example.org:7447", "udp/127.0.0.1:7447#iface=lo",
                     "tcp/10.0.0.1:7447?prio=1", "unixsock-stream//tmp/evo.sock"]:  # fmt: skip
        checked_endpoint(endpoint)
    checked_endpoint("tcp/0.0.0.0:0", listening=True)  # any free port, where one listens


@pytest.mark.parametrize(
    "endpoint", ["tcp://127.0.0.1:7447", "tcp/127.0.0.1:99999", "tcp/host", "xyz/127.0.0.1:7447"]
)
def test_a_worker_with_a_malformed_endpoint_says_so_at_once_instead_of_retrying_it(endpoint):
    # a client's session would retry such an endpoint for ever, without a word
    res = subprocess.run(
        [*command("evo-worker"), "--run-id", "e3", "--connect", endpoint],
        capture_output=True,
        text=True,
        timeout=60,
    )
    assert res.returncode == 2, res.stderr
    (line,) = res.stderr.strip().splitlines()
    advice = "no link protocol 'xyz'" if endpoint.startswith("xyz") else "write it as tcp/HOST:PORT"
    assert f"bad endpoint {endpoint!r}: {advice}" in line, line


def test_a_zenoh_config_naming_a_missing_file_is_refused_naming_the_key_and_the_file(tmp_path):
    missing = tmp_path / "tls" / "ca.pem"
    config = tmp_path / "worker.json5"
    config.write_text(f'{{transport: {{link: {{tls: {{root_ca_certificate: "{missing}"}}}}}}}}')
    for program, side in (("evo-worker", "--connect"), ("evo-master", "--listen")):
        argv = [*command(program), "--run-id", "e4", side, "tls/127.0.0.1:7447"]
        argv += ["--zenoh-config", str(config)] + (["quadruped"] if program == "evo-master" else [])
        res = subprocess.run(argv, capture_output=True, text=True, timeout=60)
        assert res.returncode == 2, res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert f"transport/link/tls/root_ca_certificate: no such file {missing}" in line, line
    # over TCP Zenoh never reads the TLS files: the same config is no error there
    argv = [*command("evo-worker"), "--run-id", "e4", "--connect", "tcp/127.0.0.1:9"]
    res = subprocess.run([*argv, "--zenoh-config", str(config), "--max-idle-s", "1"],
                         capture_output=True, text=True, timeout=60)  # fmt: skip
    assert res.returncode == 2 and "no master reached" in res.stderr, res.stderr


def test_a_worker_no_master_answers_for_says_so_and_a_stopped_one_says_what_it_did():
    from cli_runner import wait_for
    from evo_iupg.common.transport.session import open_session, session_config

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    worker = [*command("evo-worker"), "--run-id", "typo", "--connect", endpoint]
    with open_session(session_config("peer", [endpoint], [])) as site:  # no master on it
        res = subprocess.run([*worker, "--max-idle-s", "1"], capture_output=True, text=True,
                             timeout=60)  # fmt: skip
        assert res.returncode == 2, res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert "no master answered for run 'typo' within --max-idle-s 1 s" in line, line
        assert res.stdout.startswith("worker ") and ": 0 jobs" in res.stdout
        # SIGTERM (docker stop, systemd) ends a worker as Ctrl-C does, with its last line
        # (once it asks for its run: a worker stopped while it starts has done nothing to say)
        asked = []
        asks = site.declare_queryable("evo/typo/config", lambda query: asked.append(1))
        proc = subprocess.Popen(worker, stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        try:
            wait_for(lambda: bool(asked), 30, "the worker's request for its run")
            proc.terminate()
            out, err = proc.communicate(timeout=30)
        finally:
            proc.kill()
            asks.undeclare()
    assert proc.returncode == 143, err
    assert err.strip() == "evo-worker: interrupted", err  # it keeps no checkpoint or summary
    assert out.startswith("worker ") and ": 0 jobs" in out, out


def _hang_up(args: list[str], nohup: bool, ready, what: str) -> tuple[int, str, str]:
    """Start ``args``, hang up on it once ``ready()``; under nohup check that it lives on,
    then stop it with SIGTERM. Its exit code, stdout and stderr."""
    import signal
    import time

    from cli_runner import wait_for

    # whatever this process does with SIGHUP (a suite itself run under nohup ignores it, and
    # children inherit that): the default, or ignored by nohup
    wrap = ["nohup"] if nohup else ["env", "--default-signal=HUP"]
    proc = subprocess.Popen([*wrap, *args], stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)  # fmt: skip
    try:
        wait_for(ready, 30, what)
        proc.send_signal(signal.SIGHUP)
        if nohup:
            time.sleep(1.0)
            assert proc.poll() is None, f"a hang-up ended {args[0]} under nohup"
            proc.terminate()
        out, err = proc.communicate(timeout=30)
    finally:
        proc.kill()
    return proc.returncode, out, err


def test_a_hung_up_worker_stops_as_on_ctrl_c_and_one_under_nohup_works_on():
    from evo_iupg.common.transport.session import open_session, session_config

    endpoint = f"tcp/127.0.0.1:{free_loopback_port()}"
    worker = [*command("evo-worker"), "--run-id", "hup", "--connect", endpoint]
    asked = []
    with open_session(session_config("peer", [endpoint], [])) as site:
        asks = site.declare_queryable("evo/hup/config", lambda query: asked.append(1))
        try:
            for nohup in (False, True):
                asked.clear()
                code, out, err = _hang_up(
                    worker, nohup, lambda: bool(asked), "the worker's request for its run"
                )
                assert code == (143 if nohup else 129), err
                assert err.strip() == "evo-worker: interrupted", err
                assert out.startswith("worker ") and ": 0 jobs" in out, out
        finally:
            asks.undeclare()


@pytest.mark.parametrize("nohup", [False, True], ids=["hung-up", "under-nohup"])
def test_a_router_stops_on_a_hang_up_unless_under_nohup(nohup):
    import socket

    port = free_loopback_port()
    router = [*command("evo-router"), "--listen", f"tcp/127.0.0.1:{port}"]

    def listening() -> bool:
        with socket.socket() as s:
            return s.connect_ex(("127.0.0.1", port)) == 0

    code, out, err = _hang_up(router, nohup, listening, "the router's listener")
    assert code == 0, err
    assert out.startswith("router: served"), (out, err)


def test_resume_refuses_flags_that_would_configure_the_run_differently(tmp_path):
    run_dir = tmp_path / "run"
    res = evo(
        "run", "symreg", "--preset", "tiny", "--workers", "0", "--quiet", "--out", str(run_dir)
    )
    assert res.returncode == 0, res.stderr
    for flags, needle in [
        (["--preset", "small"], "drop --preset (the run's is tiny)"),
        (["--stopping", "none"], "drop --stopping (the run's is both)"),
        (["--seed", "3", "--set", "population=10"], "drop --set, --seed"),
    ]:
        res = evo("run", "--resume", str(run_dir), "--workers", "0", "--quiet", *flags)
        assert res.returncode == 2, res.stderr
        (line,) = res.stderr.strip().splitlines()
        assert needle in line, line
    # the run's own preset and stopping, given again, change nothing: it resumes (and is done)
    res = evo("run", "--resume", str(run_dir), "--workers", "0", "--quiet", "--preset", "tiny")
    assert res.returncode == 0, res.stderr


def test_a_list_value_may_be_given_on_the_command_line_as_json_too():
    from evo_iupg.master.run import resolve_spec

    listed = resolve_spec("quadruped", "tiny", "both", None, {"thresholds": "[0.5, 0.4, 0.5]"}, 1)
    commas = resolve_spec("quadruped", "tiny", "both", None, {"thresholds": "0.5,0.4,0.5"}, 1)
    assert listed.config["thresholds"] == commas.config["thresholds"] == [0.5, 0.4, 0.5]


def test_check_reads_a_config_file_as_run_does(tmp_path):
    config = tmp_path / "goals.toml"
    config.write_text("nosuchkey = 1\n")
    res = evo("check", "quadruped", "--config", str(config), cwd=tmp_path, timeout=60)
    assert res.returncode == 2 and "'nosuchkey'" in res.stderr, res.stderr


def test_evo_config_keeps_its_columns_within_the_terminal(monkeypatch):
    """Help wraps under its own column; a value too long for its column (a list) gets a line
    of its own; 2**63 - 1 no longer pushes the type column out."""
    from evo_iupg.common.core.config import describe_fields
    from evo_iupg.common.core.task import load_task_class

    cls = load_task_class("arm")
    lines = describe_fields(cls.config_fields(), cls.presets, "medium", width=100)
    alone = [line for line in lines if line.startswith("thresholds ")]
    assert alone == ["thresholds                 [0.85, 0.85, 0.85]"], alone
    assert all(len(line) <= 100 for line in lines if line not in alone)
    keys = [line.split()[0] for line in lines if line[:1] != " "]
    assert sorted(set(keys)) == sorted(cls.config_fields())
    (seed,) = [line for line in lines if line.startswith("seed ")]
    assert "int [0, 9.22e+18]" in seed
    # the help column starts at the same place on every line that has one
    starts = {line.index(text) for text in ("G, A, L success", "which of G, A, L", "per-gene")
              for line in lines if text in line}  # fmt: skip
    assert len(starts) == 1, starts
    monkeypatch.setenv("COLUMNS", "120")  # the terminal's width
    res = evo("config", "arm", "--preset", "medium")
    assert res.returncode == 0, res.stderr
    printed = res.stdout.splitlines()
    assert printed == describe_fields(cls.config_fields(), cls.presets, "medium", width=120)
    assert printed != lines


def test_evo_help_lists_every_command_with_its_whole_description():
    res = evo("--help")
    assert res.returncode == 0
    listed = res.stdout.split("Commands:", 1)[1].strip().splitlines()
    assert len(listed) >= 11
    for line in listed:
        _name, text = line.split(maxsplit=1)
        assert text.endswith(".") and not text.endswith("..."), line
        assert len(line) <= 80, line


def test_a_bare_evo_run_takes_the_small_preset(tmp_path):
    out = tmp_path / "q"
    res = evo("run", "quadruped", "--workers", "0", "--quiet", "--set", "budget.evaluations=2",
              "--out", str(out))  # fmt: skip
    assert res.returncode == 0, res.stderr
    assert json.loads((out / "config.json").read_text())["preset"] == "small"


def test_more_local_workers_than_cores_is_said_in_one_line(tmp_path):
    cores = len(os.sched_getaffinity(0))
    res = evo("run", "quadruped", "--preset", "tiny", "--workers", str(cores + 1), "--quiet",
              "--set", "budget.evaluations=4", "--out", str(tmp_path / "q"))  # fmt: skip
    assert res.returncode == 0, res.stderr
    warned = [line for line in res.stderr.splitlines() if "warning" in line]
    assert (
        len(warned) == 1 and f"--workers {cores + 1}" in warned[0] and f"{cores} cores" in warned[0]
    )
