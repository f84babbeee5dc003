"""The deployment files: the locked-down Zenoh configs work as documented (TLS, user/password,
default-deny access control), and the compose file runs the commands the docs show."""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import threading
import tomllib
from pathlib import Path

import pytest
import typer
import yaml
from evo_iupg.common.transport.session import Keys, session_config
from evo_iupg.master.cli import master_app, router_app, worker_app
from evo_iupg.master.embedded import free_loopback_port
from evo_iupg.master.run import resolve_spec
from evo_iupg.master.service import MasterService
from evo_iupg.worker import service as worker_service
from evo_iupg.worker.service import Worker
from harness import drive, refused_a_link

ROOT = Path(__file__).parent.parent
DEPLOY = ROOT / "deploy"


def make_certificates(d: Path) -> None:
    def openssl(*args: str) -> None:
        subprocess.run(["openssl", *args], check=True, capture_output=True, timeout=60)

    openssl(
        "req",
        "-x509",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-days",
        "2",
        "-subj",
        "/CN=evo-ca",
        "-keyout",
        str(d / "ca-key.pem"),
        "-out",
        str(d / "ca.pem"),
    )
    openssl(
        "req",
        "-newkey",
        "rsa:2048",
        "-nodes",
        "-subj",
        "/CN=localhost",
        "-keyout",
        str(d / "master-key.pem"),
        "-out",
        str(d / "master.csr"),
    )
    (d / "san.ext").write_text("subjectAltName=DNS:localhost,IP:127.0.0.1\n")
    openssl(
        "x509",
        "-req",
        "-in",
        str(d / "master.csr"),
        "-CA",
        str(d / "ca.pem"),
        "-CAkey",
        str(d / "ca-key.pem"),
        "-CAcreateserial",
        "-days",
        "2",
        "-extfile",
        str(d / "san.ext"),
        "-out",
        str(d / "master.pem"),
    )


def localise(name: str, root: Path, password: str | None = None) -> Path:
    """A deploy config with its /etc/evo paths moved under ``root``."""
    text = (DEPLOY / "zenoh" / name).read_text().replace("/etc/evo/", f"{root}/")
    if password is not None:
        text = text.replace('"change-me"', f'"{password}"')
    out = root / f"{password or 'x'}-{name}"
    out.write_text(text)
    return out


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl for certificates")
def test_locked_down_configs_serve_workers_with_the_password_only(tmp_path):
    (tmp_path / "tls").mkdir()
    make_certificates(tmp_path / "tls")
    (tmp_path / "credentials.txt").write_text("worker:s3cret\n")
    endpoint = f"tls/127.0.0.1:{free_loopback_port()}"
    keys = Keys("locked")
    spec = resolve_spec(
        "synthetic:SyntheticTask",
        "tiny",
        "both",
        None,
        {"budget.evaluations": "40", "threshold": "0.99"},  # no success before the budget
        seed=1,
    )
    master_cfg = session_config("peer", [endpoint], [], localise("master-locked.json5", tmp_path))
    master = MasterService(spec, tmp_path / "run", keys, master_cfg, show_progress=False)
    wrong = localise("worker-locked.json5", tmp_path, "guess")
    right = localise("worker-locked.json5", tmp_path, "s3cret")
    assert refused_a_link(keys, session_config("client", [], [endpoint], wrong))
    assert not refused_a_link(keys, session_config("client", [], [endpoint], right))  # control
    good = Worker(keys, session_config("client", [], [endpoint], right), "good")
    summary = drive(master, [good])
    assert summary["evaluations"] == 40 and good.stats.jobs >= 40


@pytest.mark.skipif(shutil.which("openssl") is None, reason="needs openssl for certificates")
def test_a_second_sites_router_serves_its_workers_with_the_password_only(tmp_path):
    """Site B as documented: evo-router with router-site-b.json5 holds the one TLS link to the
    locked-down master; the site's workers reach it over TCP with worker-locked.json5."""
    from evo_iupg.common.transport.router import serve

    (tmp_path / "tls").mkdir()
    make_certificates(tmp_path / "tls")
    (tmp_path / "credentials.txt").write_text("worker:s3cret\n")
    site_a = f"tls/localhost:{free_loopback_port()}"  # the certificate's name
    site_b = f"tcp/127.0.0.1:{free_loopback_port()}"
    keys = Keys("two-sites")
    spec = resolve_spec(
        "synthetic:SyntheticTask", "tiny", "both", None,
        {"budget.evaluations": "40", "threshold": "0.99"}, seed=1,
    )  # fmt: skip
    master_cfg = session_config("peer", [site_a], [], localise("master-locked.json5", tmp_path))
    master = MasterService(spec, tmp_path / "run", keys, master_cfg, show_progress=False)
    router_cfg = localise("router-site-b.json5", tmp_path, "s3cret")
    stop = threading.Event()
    router = threading.Thread(
        target=serve, args=(session_config("router", [site_b], [site_a], router_cfg), stop)
    )
    router.start()
    try:
        right = localise("worker-locked.json5", tmp_path, "s3cret")
        assert refused_a_link(keys, session_config("client", [], [site_b]))
        assert not refused_a_link(keys, session_config("client", [], [site_b], right))  # control
        far = Worker(keys, session_config("client", [], [site_b], right), "far", max_idle_s=30)
        summary = drive(master, [far])
    finally:
        stop.set()
        router.join(timeout=30)
    assert summary["evaluations"] == 40 and far.stats.jobs >= 40


def documented_commands() -> list[str]:
    text = (ROOT / "docs" / "deploy.md").read_text()
    return [
        " ".join(line.split())
        for line in re.findall(r"^\s*(evo-(?:master|worker|router) .+)$", text, re.M)
    ]


def command_argv(service: dict) -> list[str]:
    command = service["command"]
    return command if isinstance(command, list) else shlex.split(command)


def parses(argv: list[str]) -> None:
    """The real command line accepts ``argv`` (parsed, not run)."""
    program, *args = argv
    app = {"evo-master": master_app, "evo-worker": worker_app, "evo-router": router_app}[program]
    typer.main.get_command(app).make_context(program, list(args))


def seconds(duration: str) -> float:
    """A compose duration (``2m``, ``10s``, ``1m30s``) in seconds."""
    parts = re.findall(r"(\d+(?:\.\d+)?)(h|ms|m|s)", duration)
    assert parts and "".join(n + u for n, u in parts) == duration, duration
    scale = {"h": 3600.0, "m": 60.0, "s": 1.0, "ms": 1e-3}
    return sum(float(n) * scale[u] for n, u in parts)


def test_compose_file_runs_a_master_and_one_scalable_worker_service_as_documented():
    compose = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())
    services = compose["services"]
    assert set(services) == {"master", "worker"}  # docker compose up --scale worker=N
    docs = documented_commands()
    for name, service in services.items():
        argv = command_argv(service)
        assert " ".join(argv) in docs, f"{name}: {argv!r} is not in docs/deploy.md"
        parses(argv)
        # one image for both, built from deploy/Dockerfile, the name build-image.sh gives it
        assert service["image"] == "evo-iupg:local" and service["init"] is True
        assert service["build"]["dockerfile"] == "deploy/Dockerfile"
        assert service["build"]["context"] == ".."
    assert "container_name" not in services["worker"] and "ports" not in services["worker"]
    assert command_argv(services["worker"])[-1] == "tcp/master:7447"  # the service name
    assert services["master"]["volumes"] == ["runs:/runs"] and "runs" in compose["volumes"]
    # SIGTERM: the master writes checkpoint and summary; SIGKILL must not come before that
    assert seconds(services["master"]["stop_grace_period"]) >= 60
    assert seconds(services["worker"]["stop_grace_period"]) > worker_service.LEAVING_WAIT_S
    assert (DEPLOY / "build-image.sh").read_text().count("evo-iupg:local") >= 1


def test_loopback_override_keeps_the_stack_on_this_hosts_loopback():
    """deploy/docker-compose.loopback.yml (deploy/smoke.sh's): host networking, every endpoint
    on 127.0.0.1, the same programs with the documented options."""
    override = yaml.safe_load((DEPLOY / "docker-compose.loopback.yml").read_text())
    services = override["services"]
    assert set(services) == {"master", "worker"}
    defaults = {"EVO_RUN_ID": "r1", "EVO_PORT": "7447", "EVO_EVALUATIONS": "80"}
    defaults["EVO_THRESHOLDS"] = "0.03,0.03,0.03"
    for name, service in services.items():
        assert service["network_mode"] == "host", name
        text = service["command"]
        used = set(re.findall(r"\$\{(\w+):-[^}]*\}", text))
        assert used <= set(defaults) and "$" not in re.sub(r"\$\{\w+:-[^}]*\}", "", text)
        argv = shlex.split(re.sub(r"\$\{(\w+):-[^}]*\}", lambda m: defaults[m[1]], text))
        parses(argv)
        endpoint = argv[argv.index("--listen" if name == "master" else "--connect") + 1]
        assert endpoint == "tcp/127.0.0.1:7447", (name, endpoint)
        assert argv[argv.index("--run-id") + 1] == "r1"


def test_second_site_compose_file_runs_a_router_and_documented_commands():
    compose = yaml.safe_load((DEPLOY / "docker-compose.site-b.yml").read_text())
    services = compose["services"]
    assert set(services) == {"router", "worker"}
    docs = documented_commands()
    for name, service in services.items():
        argv = command_argv(service)
        config = argv[argv.index("--zenoh-config") + 1] if "--zenoh-config" in argv else None
        if config is not None:  # the docs name the file in the repository, compose its mount
            assert (DEPLOY / "zenoh" / Path(config).name).exists()
            argv[argv.index(config)] = f"deploy/zenoh/{Path(config).name}"
        assert " ".join(argv) in docs, f"{name}: {argv!r} is not in docs/deploy.md"
        parses(argv)
    assert "--connect tcp/router:7448 --zenoh-config" in services["worker"]["command"]
    assert "router-site-b.json5" in services["router"]["command"]


def test_the_image_installs_every_folder_the_package_has_from_a_base_and_a_wheelhouse():
    with open(ROOT / "pyproject.toml", "rb") as fh:
        package_dirs = set(tomllib.load(fh)["tool"]["setuptools"]["package-dir"].values())
    dockerfile = (DEPLOY / "Dockerfile").read_text()
    copied = set(re.findall(r"^COPY (\S+) \./\1$", dockerfile, re.M))
    top = {d.split("/")[0] for d in package_dirs}  # master/x is copied with master
    assert top <= copied, top - copied
    assert re.search(r"^ARG BASE=python:3\.11-slim$", dockerfile, re.M)
    assert re.search(r"^FROM \$\{BASE\}$", dockerfile, re.M)
    assert "COPY deploy/wheels " in dockerfile  # a wheelhouse, installed with no index:
    assert "pip install --no-cache-dir --no-index" in dockerfile
    assert re.search(r"pip install [^\n]*\. &&", dockerfile)  # the project, from its source
    # the build context lets in what the image copies, and not the work tree (.venv, runs)
    ignore = (ROOT / ".dockerignore").read_text().split("\n")
    assert "*" in ignore
    let_in = {line[1:] for line in ignore if line.startswith("!")}
    assert top | {"pyproject.toml", "README.md", "deploy/wheels"} <= let_in
    assert (DEPLOY / "wheels" / ".gitignore").exists()  # COPY needs the folder, empty or not


def docker_unavailable() -> str | None:
    """Why deploy/smoke.sh cannot run here, or None (it starts dockerd itself, as root)."""
    if shutil.which("docker") is None:
        return "no docker CLI on PATH (Debian: apt-get install docker.io docker-compose)"
    v2 = subprocess.run(
        ["docker", "compose", "version"], capture_output=True, timeout=60, check=False
    )
    if shutil.which("docker-compose") is None and v2.returncode != 0:
        return "no docker compose here (Debian: apt-get install docker-compose)"
    if (
        subprocess.run(["docker", "info"], capture_output=True, timeout=60, check=False).returncode
        == 0
    ):
        return None
    if shutil.which("dockerd") is None:
        return "no Docker daemon answers and no dockerd to start (apt-get install docker.io)"
    if os.geteuid() != 0:
        return "no Docker daemon answers, and only root can start dockerd"
    return None


NO_DOCKER = docker_unavailable()


@pytest.mark.slow
@pytest.mark.skipif(NO_DOCKER is not None, reason=str(NO_DOCKER))
def test_the_compose_stack_completes_runs_through_a_killed_worker_and_a_resumed_master():
    """deploy/smoke.sh: the image built offline, a master and three workers complete a run; a
    worker container SIGKILLed mid-run, its job requeued; the master container stopped and
    brought back with --resume on the same volume, the run complete and its count intact."""
    result = subprocess.run(
        ["bash", str(DEPLOY / "smoke.sh")],
        capture_output=True,
        text=True,
        timeout=1500,
        check=False,
    )
    said = result.stdout + result.stderr
    assert result.returncode == 0, said[-4000:]
    assert "smoke: 60 evaluations by 3 workers on one hostname" in said, said
    assert re.search(r"smoke: stopped at \d+ evaluations, .*workers lost [1-9]", said), said
    assert "jobs requeued 0" not in said, said
    assert re.search(r"smoke: resumed from \d+ evaluations \(kept\) to 600", said), said
    assert "passed" in said.splitlines()[-1], said
