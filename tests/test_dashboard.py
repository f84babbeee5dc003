"""``evo dashboard`` in a real headless browser (Debian's chromium, driven through its
chromedriver by selenium): a real run going on, the page following it, its figures, no error
in the browser's console; a campaign's table linking to its runs; and the directory left as it
was. The screenshot of the live page is kept in ``$EVO_TEST_ARTIFACTS`` (default: pytest's
temporary directory) as dashboard.png."""

from __future__ import annotations

import contextlib
import os
import re
import select
import shutil
import signal
import socket
import subprocess
import time
import urllib.request
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import Any

import pytest
from cli_runner import command, evo, wait_for

REPO = Path(__file__).resolve().parents[1]
CAMPAIGN_MEDIUM = REPO / "docs" / "data" / "campaign_medium"
CHROMIUM = shutil.which("chromium")
CHROMEDRIVER = shutil.which("chromedriver")
#: Chromium's flags on this machine: headless, as root, and no connection of its own outward
FLAGS = (
    "--headless=new",
    "--no-sandbox",
    "--disable-gpu",
    "--disable-quic",
    "--no-first-run",
    "--disable-background-networking",
    "--disable-component-update",
    "--disable-sync",
    "--window-size=1280,1500",
)
PAGE_LAG_S = 2.0  # a new evaluation shows this soon at most


def tree(path: Path) -> list[tuple[str, int, int]]:
    return sorted(
        (str(p.relative_to(path)), p.stat().st_size, p.stat().st_mtime_ns) for p in path.rglob("*")
    )


def evaluations_logged(run_dir: Path) -> int:
    data = (run_dir / "events.jsonl").read_bytes()
    return data[: data.rfind(b"\n") + 1].count(b'"type":"evaluation"')


# ------------------------------------------------------------------ processes
def stop(proc: subprocess.Popen) -> None:
    if proc.poll() is None:
        proc.send_signal(signal.SIGTERM)
        try:
            proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait(10)


@pytest.fixture
def dashboard() -> Iterator[Callable[[Path], str]]:
    """Start ``evo dashboard DIR --port 0``; gives its address. Stopped after the test."""
    started: list[subprocess.Popen] = []

    def start(directory: Path) -> str:
        proc = subprocess.Popen(
            [*command("evo"), "dashboard", str(directory), "--port", "0"],
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
        )
        started.append(proc)
        ready, _, _ = select.select([proc.stdout], [], [], 60)
        line = proc.stdout.readline() if ready else ""
        found = re.search(r"(http://127\.0\.0\.1:\d+/)", line)
        assert found, f"no address from evo dashboard: {line!r} {proc.poll()}"
        return found.group(1)

    yield start
    for proc in started:
        stop(proc)


@pytest.fixture(scope="module")
def browser(tmp_path_factory) -> Iterator[Any]:
    if not (CHROMIUM and CHROMEDRIVER):
        if os.environ.get("CI"):
            pytest.fail("chromium and chromedriver are not installed (.ci/run installs them)")
        pytest.skip("no chromium and chromedriver here (apt-get install chromium chromium-driver)")
    from selenium import webdriver
    from selenium.webdriver.chrome.options import Options
    from selenium.webdriver.chrome.service import Service

    options = Options()
    options.binary_location = CHROMIUM
    for flag in FLAGS:
        options.add_argument(flag)
    options.add_argument(f"--user-data-dir={tmp_path_factory.mktemp('chromium')}")
    options.set_capability("goog:loggingPrefs", {"browser": "ALL"})
    driver = webdriver.Chrome(service=Service(CHROMEDRIVER), options=options)
    driver.set_page_load_timeout(60)
    yield driver
    driver.quit()


@pytest.fixture
def page(browser: Any, dashboard: Any) -> Iterator[Any]:
    """The browser for one test: its console read from here on, and off the test's dashboard
    before that stops (a page left polling a stopped server logs errors)."""
    browser.get_log("browser")
    yield browser
    browser.get("about:blank")


@pytest.fixture(scope="module")
def artifacts(tmp_path_factory) -> Path:
    where = os.environ.get("EVO_TEST_ARTIFACTS")
    path = Path(where) if where else tmp_path_factory.mktemp("artifacts")
    path.mkdir(parents=True, exist_ok=True)
    return path


@pytest.fixture(scope="module")
def live_run(tmp_path_factory) -> Iterator[tuple[Path, subprocess.Popen]]:
    """A real run, serial, with a budget it will not reach while the tests look at it."""
    out = tmp_path_factory.mktemp("live") / "run"
    args = ["run", "quadruped", "--preset", "tiny", "--workers", "0", "--quiet"]
    args += ["--set", "budget.evaluations=3000", "--out", str(out)]
    log = open(out.parent / "run.log", "wb")  # noqa: SIM115 - the run's, closed after it
    proc = subprocess.Popen([*command("evo"), *args], stdout=log, stderr=subprocess.STDOUT)
    wait_for(lambda: (out / "events.jsonl").is_file() and evaluations_logged(out) > 0, 120,
             "the run's first evaluation")  # fmt: skip
    yield out, proc
    stop(proc)
    log.close()


# ------------------------------------------------------------------ the page
def shown(browser: Any, element: str = "evaluations") -> int:
    text = browser.find_element("id", element).text
    return int(text) if text.isdigit() else 0


def image_loaded(browser: Any, element: str) -> bool:
    return bool(
        browser.execute_script(
            "const i = document.getElementById(arguments[0]);"
            "return i.complete && i.naturalWidth > 0 && i.src.includes('.svg');",
            element,
        )
    )


def console_errors(browser: Any) -> list[dict]:
    return [e for e in browser.get_log("browser") if e["level"] == "SEVERE"]


def get(url: str) -> bytes:
    with urllib.request.urlopen(url, timeout=30) as answer:
        return answer.read()


def test_the_dashboard_follows_a_live_run(live_run, page, dashboard, artifacts):
    browser = page
    run_dir, _ = live_run
    url = dashboard(run_dir)
    browser.get(url)
    wait_for(lambda: shown(browser), 30, "an evaluation count on the page")
    first = shown(browser)
    # the page keeps up with the log: what the log holds shows within PAGE_LAG_S
    lags = []
    for _ in range(3):
        logged, t0 = evaluations_logged(run_dir), time.monotonic()
        wait_for(lambda n=logged: shown(browser) >= n, 20, f"{logged} evaluations shown")
        lags.append(time.monotonic() - t0)
        time.sleep(0.5)
    later = shown(browser)
    assert later > first, "the evaluation count did not rise"
    assert sorted(lags)[1] <= PAGE_LAG_S, f"the page lagged the log by {lags} s"
    assert browser.find_element("id", "status").text == "running"
    assert "ETA" in browser.find_element("id", "budget").text
    saved = browser.find_element("id", "saved").text
    assert "within" in saved and "between" in saved and "both" in saved
    assert "local" in browser.find_element("id", "workers").text
    for figure in ("plot-front", "plot-hypervolume", "plot-conquered"):
        wait_for(lambda f=figure: image_loaded(browser, f), 30, f"the {figure} image")
    svg = get(url + "plots/front.svg").decode()
    assert svg.lstrip().startswith("<?xml") and "left_shoulder" in svg and "midpoint" in svg
    assert console_errors(browser) == []
    browser.save_screenshot(str(artifacts / "dashboard.png"))
    assert (artifacts / "dashboard.png").stat().st_size > 20_000


def test_the_dashboard_only_reads_the_run_directory(live_run, dashboard):
    run_dir, proc = live_run
    stop(proc)  # the run ends (SIGTERM: its checkpoint and summary written); nothing writes now
    before = tree(run_dir)
    url = dashboard(run_dir)
    assert b"evo dashboard of" in get(url)
    state = get(url + "state.json").decode()
    assert '"status":"interrupted"' in state
    for kind in ("front", "hypervolume", "conquered"):
        assert b"<svg" in get(f"{url}plots/{kind}.svg")
    assert tree(run_dir) == before


def test_the_campaign_page_links_to_each_run(page, dashboard):
    browser = page
    before = tree(CAMPAIGN_MEDIUM)
    url = dashboard(CAMPAIGN_MEDIUM)
    browser.get(url)
    wait_for(lambda: len(browser.find_elements("css selector", "#runs tr")) == 31, 30,
             "the campaign's 31 runs")  # fmt: skip
    rows = browser.find_elements("css selector", "#runs tr")
    assert "done" in rows[0].text and "quadruped-medium-s1-both" in rows[0].text
    links = browser.find_elements("css selector", "#runs a")
    assert len(links) == 31
    links[0].click()
    page = "runs/quadruped-medium-s1-both/"
    wait_for(lambda: browser.current_url == url + page, 30, "the run's page")
    wait_for(lambda: browser.find_element("id", "status").text == "done", 30, "its status")
    # a compact run keeps no events: what the page shows comes from its summary and best.json
    assert shown(browser) == 4384
    wait_for(lambda: image_loaded(browser, "plot-front"), 30, "its front")
    wait_for(lambda: image_loaded(browser, "plot-conquered"), 30, "its conquests")
    assert "nothing conquered" not in get(url + page + "plots/conquered.svg").decode()
    assert console_errors(browser) == []
    assert tree(CAMPAIGN_MEDIUM) == before


def test_bad_directories_and_ports_are_one_line(tmp_path):
    result = evo("dashboard", str(tmp_path / "nope"), timeout=60)
    assert result.returncode == 2, result.stderr
    assert result.stderr.strip().count("\n") == 0 and "no such run or campaign" in result.stderr
    result = evo("dashboard", str(tmp_path), timeout=60)
    assert result.returncode == 2 and "not a run directory" in result.stderr
    with busy_port() as port:
        result = evo("dashboard", str(CAMPAIGN_MEDIUM), "--port", str(port), timeout=60)
    assert result.returncode == 2 and f"--port {port}: cannot listen" in result.stderr


@contextlib.contextmanager
def busy_port() -> Iterator[int]:
    """A port of 127.0.0.1 that this process listens on meanwhile."""
    with socket.socket() as sock:
        sock.bind(("127.0.0.1", 0))
        sock.listen(1)
        yield sock.getsockname()[1]
