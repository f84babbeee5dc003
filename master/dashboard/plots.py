"""The dashboard's figures, drawn on the server as SVG by matplotlib (no script library in the
page, nothing fetched from elsewhere): the same drawings as ``evo report`` (the front in
objective space, its hypervolume), and the environments conquered against steps."""

from __future__ import annotations

import io
import threading
from collections.abc import Callable
from typing import Any

from evo_iupg.master.api import Run
from evo_iupg.master.report import REFERENCE, _new_figure, draw_front, draw_hypervolume
from matplotlib.ticker import MaxNLocator

#: one figure drawn at a time: matplotlib's font and text caches are shared by its threads
_DRAWING = threading.Lock()
WIDTH_IN = 7.0


def svg_of(fig: Any) -> bytes:
    """The figure as SVG, its text kept as text (smaller and sharper than paths)."""
    import matplotlib

    buffer = io.BytesIO()
    with matplotlib.rc_context({"svg.fonttype": "none"}):
        fig.savefig(buffer, format="svg")
    return buffer.getvalue()


def placeholder(text: str) -> Any:
    """A small figure that says why there is nothing to draw yet."""
    fig = _new_figure(1.2)
    fig.set_size_inches(WIDTH_IN, 1.2)
    fig.text(0.5, 0.5, text, ha="center", va="center", color="0.4")
    return fig


def conquered_figure(run: Run) -> Any:
    """Environments conquered (or generations completed) against the steps simulated, and
    against what no stopping (ws0bs0) would have simulated to get there."""
    milestones = run.conquered
    snap = run.snapshot()
    if not milestones:
        return placeholder("nothing conquered yet")
    crowding = "generation" in milestones[0]
    ks = [int(m["generation"] if crowding else m["k"]) for m in milestones]
    steps = [int(m["steps"]) for m in milestones]
    full = [int((m.get("steps_by_variant") or {}).get("ws0bs0", m["steps"])) for m in milestones]
    fig = _new_figure(3.2)
    fig.set_size_inches(WIDTH_IN, 3.2)
    ax = fig.subplots()
    now = [snap.steps_simulated, snap.steps_by_variant.get("ws0bs0", snap.steps_simulated)]
    for xs, style in (
        (full, {**REFERENCE, "label": "without stopping (ws0bs0)"}),
        (steps, {"color": "black", "label": "this run"}),
    ):
        end = now[0] if xs is steps else now[1]
        ax.step([0, *xs, max(end, xs[-1])], [0, *ks, ks[-1]], where="post", **style)
    ax.set_xlabel("steps simulated")
    ax.set_ylabel("generations completed" if crowding else "environments conquered")
    ax.set_ylim(bottom=0)
    ax.yaxis.set_major_locator(MaxNLocator(integer=True))
    ax.legend(loc="lower right", fontsize="small")
    return fig


def front_figure(run: Run) -> Any:
    if not run.is_pareto:
        return placeholder("no Pareto front: this search is deterministic crowding")
    front = run.front
    if not len(front) or not run.objective_names:
        return placeholder("no front yet")
    return draw_front(front, run.objective_names, run.title, width=WIDTH_IN + 1.0)


def hypervolume_figure(run: Run) -> Any:
    if run.hmax is None or not run.is_pareto:
        return placeholder("no hypervolume: not a Pareto-GA run, or its task is not installed here")
    hv = run.hypervolume
    if not len(hv):
        kept = run.log.events or run.summary is None
        return placeholder(
            "no front yet" if kept else "no hypervolume history: the run kept no events"
        )
    snap = run.snapshot()
    shaping = [(int(c["evaluations"]), int(c["steps"])) for c in run.conquered if "k" in c]
    fig = draw_hypervolume(hv, shaping, (snap.evaluations, snap.steps_simulated), run.title)
    fig.set_size_inches(WIDTH_IN + 1.0, 5.5)
    return fig


FIGURES: dict[str, Callable[[Run], Any]] = {
    "conquered": conquered_figure,
    "front": front_figure,
    "hypervolume": hypervolume_figure,
}


def render(run: Run, kind: str) -> bytes:
    """The SVG of figure ``kind`` of ``run`` now (KeyError for an unknown kind)."""
    draw = FIGURES[kind]
    with _DRAWING:
        return svg_of(draw(run))
