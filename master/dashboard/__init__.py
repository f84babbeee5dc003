"""``evo dashboard DIR``: a live web page of one run or a whole campaign, served on this
machine (127.0.0.1 unless told otherwise) by Starlette under uvicorn.

Starlette is a small ASGI framework with routing and responses and nothing else; uvicorn
serves it. The page needs no JavaScript library: its figures are SVG that matplotlib draws on
the server (``plots``), its numbers a small inline script refreshes from ``state.json`` every
second (``pages``), so nothing is fetched from the internet and a machine without it shows the
same page.

Everything comes from the directory through the API (:mod:`evo_iupg.master.api`), which only
reads: the dashboard never writes into a run or campaign directory, so it can watch one from
another machine over a shared or synced file system. A run's events are read incrementally
(what was appended since the last look), and a figure is drawn again only when the run moved
on.

Routes: ``/`` (the run, or the campaign's table of runs), ``/state.json`` (a run's state),
``/plots/{conquered,front,hypervolume}.svg``, ``/campaign.json``, and ``/runs/NAME/...`` for
each run of a campaign.
"""

from __future__ import annotations

import socket
import threading
from collections import Counter
from pathlib import Path
from typing import Any

import orjson
from evo_iupg.common.core.errors import BadInput
from evo_iupg.master.api import Campaign, Run, is_campaign, open_campaign, open_run
from evo_iupg.master.dashboard import pages, plots
from evo_iupg.master.progress import (
    binding_limit,
    budget_fraction,
    budget_text,
    eta_s,
    format_duration,
    panel_rows,
    saved_percents,
)
from evo_iupg.master.rundir import CONFIG, holder_of

DEFAULT_HOST = "127.0.0.1"
DEFAULT_PORT = 8765

__all__ = ["DEFAULT_HOST", "DEFAULT_PORT", "Dashboard", "make_app", "serve"]


class Dashboard:
    """What one dashboard shows: a run directory, or a campaign directory and its runs; the
    figures drawn last, by run and kind, with the number of events they were drawn from."""

    def __init__(self, path: Path) -> None:
        self.path = Path(path)
        if not self.path.is_dir():
            raise BadInput(f"{self.path}: no such run or campaign directory")
        self.campaign: Campaign | None = None
        self.single: Run | None = None
        if is_campaign(self.path):
            self.campaign = open_campaign(self.path)
        else:
            self.single = open_run(self.path)
        self._figures: dict[tuple[str, str], tuple[int, bytes]] = {}
        self._lock = threading.Lock()

    def run(self, name: str | None) -> Run:
        """The run shown at ``/`` (``name`` None) or at ``/runs/NAME/``; KeyError if none."""
        if name is None:
            if self.single is None:
                raise KeyError("a campaign's page is its table of runs")
            self.single.refresh()
            return self.single
        if self.campaign is None:
            raise KeyError(name)
        self.campaign.refresh()
        try:
            entry = self.campaign.entry(name)
        except BadInput:
            raise KeyError(name) from None
        if not (self.campaign.path / entry["dir"] / CONFIG).is_file():
            raise KeyError(name)  # pending: nothing to show yet
        return self.campaign.run(name)

    def figure(self, run: Run, kind: str) -> bytes:
        """The SVG of figure ``kind`` of ``run``, drawn again only when what it shows changed
        (:func:`figure_versions`)."""
        version = figure_versions(run)[kind]
        key = (str(run.path), kind)
        with self._lock:
            cached = self._figures.get(key)
            if cached is not None and cached[0] == version:
                return cached[1]
        svg = plots.render(run, kind)
        with self._lock:
            self._figures[key] = (version, svg)
        return svg


# --------------------------------------------------------------------------- state
def figure_versions(run: Run) -> dict[str, int]:
    """Per figure, a number that changes when what it draws does: the front's changes for
    the front and its hypervolume, the conquests for the conquered figure (a figure costs a
    few tenths of a second to draw: a live page fetches one again only when it changed)."""
    changes = len(run.front_history)
    return {"front": changes, "hypervolume": changes, "conquered": len(run.conquered)}


def run_state(run: Run) -> dict[str, Any]:
    """A run's state as the page shows it: the terminal panel's rows and their parts."""
    snap = run.snapshot()
    fraction = budget_fraction(snap)
    binding = binding_limit(snap)
    hv = run.front_history
    return {
        "title": run.title,
        "status": run.status,
        "evaluations": snap.evaluations,
        "stopped": snap.stopped,
        "steps_simulated": snap.steps_simulated,
        "rows": panel_rows(snap),
        "budget": {
            "text": budget_text(snap),
            "binding": binding[0] if binding else None,
            "fraction": fraction,
            "eta": format_duration(eta_s(fraction, snap.wall_s) if snap.evaluations else None),
        },
        "saved": saved_percents(snap),
        "steps_by_variant": dict(snap.steps_by_variant),
        "front_size": snap.front_size,
        "hypervolume": hv[-1].hypervolume if hv else None,
        "workers": run.workers().to_dict("records"),
        "workers_alive": snap.workers_alive,
        "last_event_s_ago": run.last_written_s_ago(),
        "figures": figure_versions(run),
    }


def _set_text(overrides: Any) -> str:
    return ", ".join(f"{k}={v}" for k, v in sorted((overrides or {}).items()))


def campaign_state(dashboard: Dashboard) -> dict[str, Any]:
    """The campaign's table of runs: the index's status and summary figures; a running run's
    figures as its events tell them so far."""
    campaign = dashboard.campaign
    assert campaign is not None
    campaign.refresh()
    rows = []
    for entry in campaign.entries:
        summary = entry.get("summary") if isinstance(entry.get("summary"), dict) else {}
        started = (campaign.path / entry["dir"] / CONFIG).is_file()
        evaluations, steps = summary.get("evaluations"), summary.get("steps_simulated")
        by_variant = summary.get("steps_by_variant") or {}
        if entry.get("status") == "running" and started:
            snap = campaign.run(entry["name"]).snapshot()
            evaluations, steps, by_variant = (
                snap.evaluations,
                snap.steps_simulated,
                {**snap.steps_by_variant},
            )
        base, both = by_variant.get("ws0bs0"), by_variant.get("ws1bs1")
        rows.append(
            {
                **{k: entry.get(k) for k in ("name", "task", "preset", "seed", "stopping")},
                "set": _set_text(entry.get("set")),
                "status": entry.get("status"),
                "started": started,
                "evaluations": evaluations,
                "steps_simulated": steps,
                "saved": 100.0 * (1.0 - both / base) if base and both is not None else None,
                "success": summary.get("success"),
            }
        )
    return {
        "name": campaign.name,
        "alive": holder_of(campaign.path) is not None,
        "counts": dict(Counter(str(r["status"]) for r in rows)),
        "runs": rows,
    }


# --------------------------------------------------------------------------- the app
def _json(data: Any) -> Any:
    from starlette.responses import Response

    body = orjson.dumps(data, option=orjson.OPT_SERIALIZE_NUMPY | orjson.OPT_NON_STR_KEYS)
    return Response(body, media_type="application/json", headers={"Cache-Control": "no-store"})


def make_app(path: Path) -> Any:
    """The Starlette application of the dashboard of ``path`` (BadInput if it is neither a
    run nor a campaign directory)."""
    from starlette.applications import Starlette
    from starlette.requests import Request
    from starlette.responses import HTMLResponse, Response
    from starlette.routing import Route

    dash = Dashboard(path)

    def missing(what: str) -> Response:
        return HTMLResponse(pages.message_page(f"{what}: not here (or not started yet)"), 404)

    def index(request: Request) -> Response:
        if dash.campaign is not None:
            return HTMLResponse(pages.campaign_page(dash.campaign.name, str(dash.path)))
        return run_page(request)

    def run_page(request: Request) -> Response:
        name = request.path_params.get("name")
        try:
            run = dash.run(name)
        except KeyError:
            return missing(f"run {name}")
        return HTMLResponse(pages.run_page(run.title, str(run.path), name is not None))

    def state(request: Request) -> Response:
        try:
            run = dash.run(request.path_params.get("name"))
        except KeyError:
            return missing("that run")
        return _json(run_state(run))

    def plot(request: Request) -> Response:
        kind = request.path_params["kind"]
        try:
            run = dash.run(request.path_params.get("name"))
        except KeyError:
            return missing("that run")
        if kind not in plots.FIGURES:
            return missing(f"figure {kind}")
        svg = dash.figure(run, kind)
        return Response(svg, media_type="image/svg+xml", headers={"Cache-Control": "no-store"})

    def campaign(_: Request) -> Response:
        if dash.campaign is None:
            return missing("a campaign")
        return _json(campaign_state(dash))

    routes = [
        Route("/", index),
        Route("/state.json", state),
        Route("/plots/{kind}.svg", plot),
        Route("/campaign.json", campaign),
        Route("/runs/{name}/", run_page),
        Route("/runs/{name}/state.json", state),
        Route("/runs/{name}/plots/{kind}.svg", plot),
    ]
    return Starlette(routes=routes)


def _listening_socket(host: str, port: int) -> socket.socket:
    """A socket listening on ``host:port`` (port 0: one the system picks); BadInput if not."""
    try:
        family = socket.getaddrinfo(host, port, type=socket.SOCK_STREAM)[0][0]
        sock = socket.socket(family, socket.SOCK_STREAM)
    except OSError as exc:
        raise BadInput(f"--host {host}: cannot listen there ({exc.strerror or exc})") from None
    try:
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((host, port))
        sock.listen(64)
    except OSError as exc:
        sock.close()
        why = exc.strerror or exc
        raise BadInput(f"--port {port}: cannot listen on {host}:{port} ({why})") from None
    return sock


def serve(path: Path, host: str = DEFAULT_HOST, port: int = DEFAULT_PORT) -> None:
    """Serve the dashboard of ``path`` until Ctrl-C (or SIGTERM); prints its address first."""
    import uvicorn

    app = make_app(Path(path))
    sock = _listening_socket(host, port)
    bound = sock.getsockname()[1]
    shown = f"[{host}]" if ":" in host else host
    print(f"evo dashboard: http://{shown}:{bound}/ ({path}; Ctrl-C stops it)", flush=True)
    config = uvicorn.Config(app, log_level="warning", access_log=False, lifespan="off")
    uvicorn.Server(config).run(sockets=[sock])
