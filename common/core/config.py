"""Run configuration: typed fields, presets, TOML/JSON files and ``--set key=value``.

Resolution order (later wins): field defaults (the paper's values) < preset < config file <
``--set`` < explicit flags. Every key is validated; an unknown key or a value out of range is
:class:`~evo_iupg.common.core.errors.BadInput` naming the key.
"""

from __future__ import annotations

import difflib
import json
import math
import textwrap
import tomllib
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from evo_iupg.common.core.dominance import RULES
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.ordering import ORDER_NAMES

#: what each kind of value is, for the message that refuses one
_EXPECTED: dict[type | str, str] = {
    int: "an integer",
    float: "a finite number",
    bool: "true or false",
    str: "a string",
    "floats": "finite numbers, e.g. 0,1 or [0, 1]",
    "ints": "integers, e.g. 1,2,3 or [1, 2, 3]",
    "bits": "a string of 0s and 1s",
    "tables": "a list of tables (TOML) or a JSON list of objects",
}


def _listed(raw: Any) -> list[Any]:
    """A list value as given: a TOML list, a JSON list on --set, or comma-separated text."""
    if isinstance(raw, list | tuple):
        return list(raw)
    text = str(raw).strip()
    if text.startswith("["):
        items = json.loads(text)
        if not isinstance(items, list):
            raise ValueError(raw)
        return items
    return text.split(",")


@dataclass(frozen=True)
class Field:
    """One configuration key: its type, default, and admissible range."""

    kind: type | str  # int, float, str, bool, "floats"/"ints" (comma lists), "bits", "tables"
    default: Any
    lo: float | None = None
    hi: float | None = None
    help: str = ""
    check: Callable[[Any], str | None] | None = None  # extra validation: returns a reason

    def parse(self, key: str, raw: Any) -> Any:
        """Turn a raw value (CLI string or TOML/JSON value) into a validated typed value."""
        value = self._coerce(key, raw)
        self._validate(key, value)
        return value

    def _coerce(self, key: str, raw: Any) -> Any:
        try:
            if self.kind is bool:
                if isinstance(raw, bool):
                    return raw
                text = str(raw).strip().lower()
                if text in ("1", "true", "yes", "on"):
                    return True
                if text in ("0", "false", "no", "off"):
                    return False
                raise ValueError(raw)
            if self.kind is int:
                if isinstance(raw, bool):
                    raise ValueError(raw)
                if isinstance(raw, float):
                    if not raw.is_integer():
                        raise ValueError(raw)
                    return int(raw)
                return int(str(raw).strip())
            if self.kind is float:
                if isinstance(raw, bool):
                    raise ValueError(raw)
                value = float(raw)
                if not math.isfinite(value):
                    raise ValueError(raw)
                return value
            if self.kind == "floats":
                items = _listed(raw)
                values = [float(x) for x in items]
                if not values or not all(math.isfinite(v) for v in values):
                    raise ValueError(raw)
                return values
            if self.kind == "ints":
                items = _listed(raw)
                if any(
                    isinstance(x, bool) or (isinstance(x, float) and not x.is_integer())
                    for x in items
                ):
                    raise ValueError(raw)
                ints = [
                    int(x) if isinstance(x, int | float) else int(str(x).strip()) for x in items
                ]
                if not ints:
                    raise ValueError(raw)
                return ints
            if self.kind == "tables":  # a list of key -> value tables (TOML) or its JSON text
                tables = json.loads(raw) if isinstance(raw, str) else raw
                if not isinstance(tables, list) or not all(isinstance(t, Mapping) for t in tables):
                    raise ValueError(raw)
                return [dict(t) for t in tables]
            if self.kind == "bits":
                text = str(raw).strip()
                if not text or any(c not in "01" for c in text):
                    raise ValueError(raw)
                return text
            return str(raw)
        except (TypeError, ValueError, RecursionError):  # RecursionError: a list nested deep
            expected = _EXPECTED.get(self.kind, str(self.kind))
            raise BadInput(f"config key '{key}': {raw!r}: expected {expected}") from None

    def _validate(self, key: str, value: Any) -> None:
        values = value if isinstance(value, list) else [value]
        for v in values:
            if isinstance(v, int | float) and not isinstance(v, bool):
                if self.lo is not None and v < self.lo:
                    raise BadInput(f"config key '{key}': {v} is below the minimum {self.lo}")
                if self.hi is not None and v > self.hi:
                    shown = f"{v:.6g}" if v > INT_MAX else v  # not 100 digits of 1e99
                    raise BadInput(f"config key '{key}': {shown} is above the maximum {self.hi}")
        if self.check is not None:
            reason = self.check(value)
            if reason:
                raise BadInput(f"config key '{key}': {reason}")


def one_of(*choices: str) -> Callable[[Any], str | None]:
    """A ``Field.check`` admitting exactly ``choices``."""

    def check(value: Any) -> str | None:
        return None if value in choices else f"{value!r} is not one of {', '.join(choices)}"

    return check


VALUE_COLUMN = 16  # evo config: values longer than this get a line of their own

#: the largest integer a key may hold: the wire (msgpack) carries signed 64-bit integers
INT_MAX = 2**63 - 1

# Keys every task understands. Budgets of 0 mean "no limit".
COMMON_FIELDS: dict[str, Field] = {
    "seed": Field(int, 0, 0, INT_MAX, "run seed"),
    "population": Field(int, 200, 2, 1_000_000, "population size"),
    "steps_per_env": Field(int, 1000, 1, 10_000_000, "control steps per environment"),
    "mutation_rate": Field(float, 0.05, 0.0, 1.0, "per-gene mutation probability"),
    "budget.evaluations": Field(int, 0, 0, INT_MAX, "stop after this many evaluations (0: none)"),
    "budget.steps": Field(int, 0, 0, INT_MAX, "stop after this many simulated steps (0: none)"),
    "budget.wall_s": Field(float, 0.0, 0.0, None, "stop after this many wall seconds (0: none)"),
    "budget.cpu_s": Field(
        float, 108_000.0, 0.0, None, "CPU seconds of master and workers together (paper: 30 h)"
    ),
    "checkpoint_s": Field(float, 60.0, 0.1, None, "checkpoint interval in seconds"),
    "lease_s": Field(
        float, 10.0, 0.1, None, "distributed runs: requeue a job after this long without heartbeat"
    ),
    "order": Field(
        str,
        "recency",
        help="order a candidate visits its environments: recency (newest first), insertion, "
        "parent (its parent's worst first) or population (the front's worst first)",
        check=one_of(*ORDER_NAMES),
    ),
    "dominance": Field(
        str,
        "strict",
        help="dominance rule of front, shaping and stopping: strict (the paper's) or pareto",
        check=one_of(*RULES),
    ),
}

# Keys of the Pareto GA with shaping, which every task of that algorithm understands too.
PARETO_FIELDS: dict[str, Field] = {
    "cap": Field(
        str,
        "none",
        help="none: each environment's value counts in full; threshold: it is capped at its "
        "objective's success threshold (a satisficing objective), so the bound starts there "
        "(objectives that couple environments stay uncapped)",
        check=one_of("none", "threshold"),
    ),
    "on_failure": Field(
        str,
        "stop",
        help="a genome whose evaluation fails 3 times (raises, or kills its worker): stop the "
        "run (mend the task, then --resume), or discard the genome and go on",
        check=one_of("stop", "discard"),
    ),
}

# Keys of deterministic crowding, which every task of that algorithm understands too.
CROWDING_FIELDS: dict[str, Field] = {
    "crossover_rate": Field(float, 1.0, 0.0, 1.0, "probability a pair is crossed"),
}


def flatten(tree: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """``{"budget": {"steps": 5}}`` -> ``{"budget.steps": 5}``."""
    out: dict[str, Any] = {}
    for key, value in tree.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(flatten(value, f"{name}."))
        else:
            out[name] = value
    return out


def read_config_file(path: Path) -> dict[str, Any]:
    """A TOML or JSON file as a flat key -> raw value mapping."""
    try:
        text = path.read_bytes()
    except OSError as exc:
        raise BadInput(f"cannot read config file {path}: {exc.strerror or exc}") from None
    try:
        if path.suffix.lower() == ".json":
            data = json.loads(text)
        else:
            data = tomllib.loads(text.decode("utf-8"))
    except (ValueError, UnicodeDecodeError, RecursionError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise BadInput(f"malformed config file {path}: {first}") from None
    if not isinstance(data, Mapping):
        raise BadInput(f"malformed config file {path}: top level must be a table")
    return flatten(data)


def parse_assignments(assignments: list[str]) -> dict[str, str]:
    """``["a=1", "b.c=x"]`` -> ``{"a": "1", "b.c": "x"}``."""
    out: dict[str, str] = {}
    for item in assignments:
        key, sep, value = item.partition("=")
        if not sep or not key.strip():
            raise BadInput(f"--set expects key=value, got {item!r}")
        out[key.strip()] = value.strip()
    return out


def resolve(
    fields: Mapping[str, Field],
    presets: Mapping[str, Mapping[str, Any]],
    preset: str,
    layers: list[Mapping[str, Any]],
) -> dict[str, Any]:
    """Defaults < preset < each layer in order; validate every key."""
    if preset not in presets:
        raise BadInput(f"unknown preset '{preset}' (choose from {', '.join(presets)})")
    config = {key: field.default for key, field in fields.items()}
    for layer in [presets[preset], *layers]:
        for key, raw in layer.items():
            if key not in fields:
                near = difflib.get_close_matches(key, list(fields), n=1)
                hint = f"did you mean '{near[0]}'?" if near else "evo config <task> lists the keys"
                raise BadInput(f"unknown config key '{key}' ({hint})")
            config[key] = fields[key].parse(key, raw)
    return config


def describe_fields(
    fields: Mapping[str, Field],
    presets: Mapping[str, Mapping[str, Any]],
    preset: str | None,
    width: int = 100,
) -> list[str]:
    """Key, value (the preset's where it sets one), type and range, help: in columns, the
    help wrapped to ``width`` characters under its own column."""
    if preset is not None and preset not in presets:
        raise BadInput(f"unknown preset '{preset}' (choose from {', '.join(presets)})")
    chosen = presets[preset] if preset is not None else {}
    rows = []
    for key in sorted(fields):
        f = fields[key]
        kind = f.kind if isinstance(f.kind, str) else f.kind.__name__
        if f.lo is not None or f.hi is not None:
            kind += f" [{_bound(f.lo, f.kind)}, {_bound(f.hi, f.kind)}]"
        rows.append((key, str(chosen.get(key, f.default)), kind, f.help))
    key_w = max(len(r[0]) for r in rows)
    # a long value (a list) gets a line of its own rather than pushing its row's columns out
    value_w = min(VALUE_COLUMN, max(len(r[1]) for r in rows))
    kind_w = max(len(r[2]) for r in rows)
    indent = key_w + value_w + kind_w + 6
    help_w = max(30, width - indent)
    lines = []
    for key, value, kind, help_ in rows:
        wrapped = textwrap.wrap(help_, help_w) or [""]
        if len(value) > value_w:
            lines.append(f"{key:<{key_w}}  {value}")
            key, value = "", ""
        lines.append(f"{key:<{key_w}}  {value:<{value_w}}  {kind:<{kind_w}}  {wrapped[0]}".rstrip())
        lines += [" " * indent + more for more in wrapped[1:]]
    return lines


def _bound(x: float | None, kind: type | str) -> str:
    """A range's end as ``evo config`` shows it: exact for ints up to 10 million (2**63 - 1
    would push the columns out), else to three digits."""
    if x is None:
        return ""
    if kind is int and abs(x) < 10_000_000:
        return str(int(x))
    return f"{x:.3g}"
