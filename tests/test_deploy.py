"""The deployment files: the locked-down Zenoh configs work as documented (TLS, user/password,
default-deny access control), and the compose file runs the commands the docs show."""

from __future__ import annotations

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


def test_compose_file_parses_and_runs_the_documented_commands():
    compose = yaml.safe_load((DEPLOY / "docker-compose.yml").read_text())
    services = compose["services"]
    workers = [s for s in services if s.startswith("worker")]
    assert "master" in services and len(workers) == 3
    docs = documented_commands()
    for name in ["master", *workers]:
        command = services[name]["command"]
        argv = command if isinstance(command, list) else shlex.split(command)
        assert " ".join(argv) in docs, f"{name}: {argv!r} is not in docs/deploy.md"
        # and the real command line accepts it (parsed, not run)
        program, *args = argv
        app = {"evo-master": master_app, "evo-worker": worker_app}[program]
        typer.main.get_command(app).make_context(program, list(args))


def test_second_site_compose_file_runs_a_router_and_documented_commands():
    compose = yaml.safe_load((DEPLOY / "docker-compose.site-b.yml").read_text())
    services = compose["services"]
    assert "router" in services and sum(s.startswith("worker") for s in services) == 2
    docs = documented_commands()
    apps = {"evo-worker": worker_app, "evo-router": router_app}
    for name, service in services.items():
        argv = shlex.split(service["command"])
        config = argv[argv.index("--zenoh-config") + 1] if "--zenoh-config" in argv else None
        if config is not None:  # the docs name the file in the repository, compose its mount
            assert (DEPLOY / "zenoh" / Path(config).name).exists()
            argv[argv.index(config)] = f"deploy/zenoh/{Path(config).name}"
        assert " ".join(argv) in docs, f"{name}: {argv!r} is not in docs/deploy.md"
        typer.main.get_command(apps[argv[0]]).make_context(argv[0], argv[1:])
    assert "--connect tcp/router:7448 --zenoh-config" in services["worker1"]["command"]
    assert "router-site-b.json5" in services["router"]["command"]


def test_the_image_copies_every_folder_the_package_installs():
    with open(ROOT / "pyproject.toml", "rb") as fh:
        package_dirs = set(tomllib.load(fh)["tool"]["setuptools"]["package-dir"].values())
    dockerfile = (DEPLOY / "Dockerfile").read_text()
    copied = set(re.findall(r"^COPY (\S+) \./\1$", dockerfile, re.M))
    assert package_dirs <= copied, package_dirs - copied
    assert re.search(r"^RUN pip install [^\n]*\.(\s|$)", dockerfile, re.M)
