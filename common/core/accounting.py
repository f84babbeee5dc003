"""Exact counterfactual cost of the four stopping variants.

The evaluator records where a candidate's bound first became dominated, whatever the mode it
ran in. Because runs with and without stopping take identical decisions (the exactness
invariant), that one point fixes what each variant would have simulated:

- ``ws0bs0``: every environment to the end.
- ``ws1bs1``: stop right after the step at which the bound became dominated.
- ``ws0bs1``: finish the environment in which that happened, then stop.
- ``ws1bs0``: within stopping only cuts the *current* environment; without between stopping
  every later environment is still started, and its first step's check fires at once (the
  bound only falls), so each costs exactly one step.
"""

from __future__ import annotations

VARIANTS = ("ws0bs0", "ws1bs0", "ws0bs1", "ws1bs1")


def variant_steps(
    n_envs: int, steps_per_env: int, first_dominated: tuple[int, int] | None
) -> dict[str, int]:
    """Steps each variant simulates for one evaluation of ``n_envs`` environments."""
    full = n_envs * steps_per_env
    if first_dominated is None:
        return dict.fromkeys(VARIANTS, full)
    position, step = first_dominated
    done_before = position * steps_per_env
    return {
        "ws0bs0": full,
        "ws1bs0": done_before + step + (n_envs - position - 1),
        "ws0bs1": done_before + steps_per_env,
        "ws1bs1": done_before + step,
    }


def variant_sim_steps(
    envs: tuple[int, ...], sim_steps: dict[int, int], first_dominated: tuple[int, int] | None
) -> dict[str, int]:
    """The steps each variant would have had the *simulator* take, from an evaluation that
    started every one of ``envs`` (a run without stopping): an episode that ended early fills
    the rest of its horizon without stepping, so environment ``i`` costs at most
    ``sim_steps[i]`` of its steps. Where a variant stops (see :func:`variant_steps`) it pays
    the simulated steps up to its stop."""
    sims = [sim_steps[env] for env in envs]
    full = sum(sims)
    if first_dominated is None:
        return dict.fromkeys(VARIANTS, full)
    position, step = first_dominated
    before = sum(sims[:position])
    cut = before + min(step, sims[position])
    return {
        "ws0bs0": full,
        "ws1bs0": cut + sum(min(1, s) for s in sims[position + 1 :]),
        "ws0bs1": before + sims[position],
        "ws1bs1": cut,
    }


def envs_by_variant(n_envs: int, first_dominated: tuple[int, int] | None) -> dict[str, int]:
    """Environments started by each variant (between stopping is what skips environments)."""
    if first_dominated is None:
        return dict.fromkeys(VARIANTS, n_envs)
    position = first_dominated[0]
    return {"ws0bs0": n_envs, "ws1bs0": n_envs, "ws0bs1": position + 1, "ws1bs1": position + 1}
