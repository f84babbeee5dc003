"""Vector symbolic regression (Bongard 2011, V-A).

Expression trees over the operators {+, sin, cos} and the leaves {x, constant in [-1, 1]}.
Inputs and outputs are vectors (length 1000 in the paper): one training *point* is a vector x
with elements uniform in [-1, 1], and the error of a tree is the sum over points of the mean
squared error over the vector's elements. Each point is one environment of the early-stopping
core; its per-environment value is ``-mse`` (per-step maximum 0), so the core's bound is minus
the error accumulated so far, and a child is stopped once that exceeds its weaker parent's.

Choices the paper leaves open (documented in docs/tasks.md):

- The hidden target is drawn "the same random way" as the population, resampled until its depth
  is exactly ``target_depth`` (a literal reading gives a lone leaf half of the time).
- Trees are capped at ``max_depth``; mutation and crossover results beyond it are not produced.
- ``steps_per_env`` splits each point's vector into that many equal chunks, each one step, so
  within stopping acts inside a point; the paper's setting is 1.
- Crossover is probabilistic functional crossover: a random node of the first child is swapped
  with a node of the second chosen with probability proportional to 1 / (1 + d), d the mean
  absolute difference of the two subtrees' outputs on a probe vector (the first 64 elements of
  training point 0).
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np
from evo_iupg.common.core.bound import Objective
from evo_iupg.common.core.config import Field
from evo_iupg.common.core.errors import BadInput
from evo_iupg.common.core.rng import task_data_rng
from evo_iupg.common.core.task import Episode, Task

ADD, SIN, COS, X, CONST = 0, 1, 2, 3, 4
ARITY = {ADD: 2, SIN: 1, COS: 1, X: 0, CONST: 0}
OPERATORS = (ADD, SIN, COS)
OPERANDS = (X, CONST)
_SYMBOL = {ADD: "+", SIN: "sin", COS: "cos", X: "x"}
_PROBE_SIZE = 64
# keys of the task's own deterministic data (not the master's choices)
_POINT_STREAM = 0
_TARGET_STREAM = 1


@dataclass(frozen=True)
class Tree:
    """An expression in prefix order; ``consts[i]`` is used where ``ops[i] == CONST``."""

    ops: tuple[int, ...]
    consts: tuple[float, ...]

    def __len__(self) -> int:
        return len(self.ops)

    def subtree_end(self, i: int) -> int:
        """Index one past the subtree rooted at node ``i``."""
        need = 1
        j = i
        while need:
            need += ARITY[self.ops[j]] - 1
            j += 1
        return j

    def depth(self) -> int:
        """Depth of the tree; a lone leaf has depth 0."""
        return max(self.node_depths())

    def node_depths(self) -> list[int]:
        depths: list[int] = []
        stack = [0]
        for op in self.ops:
            d = stack.pop()
            depths.append(d)
            stack.extend([d + 1] * ARITY[op])
        return depths

    def replace(self, i: int, sub: Tree) -> Tree:
        end = self.subtree_end(i)
        return Tree(
            self.ops[:i] + sub.ops + self.ops[end:],
            self.consts[:i] + sub.consts + self.consts[end:],
        )

    def subtree(self, i: int) -> Tree:
        end = self.subtree_end(i)
        return Tree(self.ops[i:end], self.consts[i:end])

    def __str__(self) -> str:
        out, _ = _to_text(self, 0)
        return out

    def to_wire(self) -> dict[str, Any]:
        return {"ops": list(self.ops), "consts": list(self.consts)}

    @classmethod
    def from_wire(cls, data: dict[str, Any]) -> Tree:
        return cls(tuple(int(o) for o in data["ops"]), tuple(float(c) for c in data["consts"]))


def _to_text(tree: Tree, i: int) -> tuple[str, int]:
    op = tree.ops[i]
    if op == CONST:
        return f"{tree.consts[i]:.3g}", i + 1
    if op == X:
        return "x", i + 1
    if op == ADD:
        left, j = _to_text(tree, i + 1)
        right, k = _to_text(tree, j)
        return f"({left} + {right})", k
    arg, j = _to_text(tree, i + 1)
    return f"{_SYMBOL[op]}({arg})", j


def grow(rng: np.random.Generator, max_depth: int, depth: int = 0) -> Tree:
    """Random tree: operator or operand with equal probability; only operands at max depth."""
    ops: list[int] = []
    consts: list[float] = []

    def node(d: int) -> None:
        if d >= max_depth or rng.random() < 0.5:
            op = OPERANDS[int(rng.integers(2))]
        else:
            op = OPERATORS[int(rng.integers(3))]
        ops.append(op)
        consts.append(float(rng.uniform(-1.0, 1.0)) if op == CONST else 0.0)
        for _ in range(ARITY[op]):
            node(d + 1)

    node(depth)
    return Tree(tuple(ops), tuple(consts))


def evaluate_tree(tree: Tree, x: np.ndarray, record: bool = False) -> Any:
    """Output vector of ``tree`` on ``x``; with ``record`` also every node's output."""
    stack: list[Any] = []
    outputs: list[Any] = [None] * len(tree.ops) if record else []
    for i in range(len(tree.ops) - 1, -1, -1):
        op = tree.ops[i]
        if op == X:
            val: Any = x
        elif op == CONST:
            val = tree.consts[i]
        elif op == ADD:
            left = stack.pop()
            right = stack.pop()
            val = left + right
        elif op == SIN:
            val = np.sin(stack.pop())
        else:
            val = np.cos(stack.pop())
        stack.append(val)
        if record:
            outputs[i] = val
    result = np.broadcast_to(np.asarray(stack[-1], dtype=np.float64), x.shape)
    if record:
        return result, [np.broadcast_to(np.asarray(o, dtype=np.float64), x.shape) for o in outputs]
    return result


class SymbolicRegressionTask(Task):
    name: ClassVar[str] = "symreg"
    algorithm: ClassVar[str] = "crowding"
    fields: ClassVar[dict[str, Field]] = {
        "points": Field(int, 50, 1, 100_000, "initial training points"),
        "generations": Field(int, 50, 1, 100_000, "generations (one new point after each)"),
        "target_depth": Field(int, 7, 1, 12, "depth of the hidden target tree"),
        "max_depth": Field(int, 12, 1, 20, "depth cap for evolved trees"),
        "vector_length": Field(int, 1000, 1, 10_000_000, "elements per training vector"),
        # crowding mutates whole trees, not genes: the common key means something else here
        "mutation_rate": Field(
            float, 1.0, 0.0, 1.0, "probability each child is mutated (one node replaced)"
        ),
    }
    presets: ClassVar[dict[str, dict[str, Any]]] = {
        # The paper's setup; it states no depth cap for evolved trees, 8 keeps bloat bounded.
        "paper": {
            "population": 2000,
            "points": 50,
            "generations": 50,
            "target_depth": 7,
            "max_depth": 8,
            "vector_length": 1000,
            "steps_per_env": 1,
            "mutation_rate": 1.0,
        },
        "small": {
            "population": 300,
            "points": 30,
            "generations": 30,
            "target_depth": 6,
            "steps_per_env": 1,
            "mutation_rate": 1.0,
        },
        "tiny": {
            "population": 40,
            "points": 8,
            "generations": 6,
            "target_depth": 5,
            "vector_length": 100,
            "steps_per_env": 1,
            "mutation_rate": 1.0,
        },
    }

    def __init__(self, config: dict[str, Any]) -> None:
        super().__init__(config)
        length = int(config["vector_length"])
        if length % self.steps_per_env:
            raise BadInput(
                f"config key 'steps_per_env': {self.steps_per_env} must divide "
                f"vector_length {length}"
            )
        if int(config["target_depth"]) > int(config["max_depth"]):
            raise BadInput("config key 'target_depth': must not exceed max_depth")
        self.seed = int(config["seed"])
        self.length = length
        self.max_depth = int(config["max_depth"])
        self.initial_points = int(config["points"])
        self.generations = int(config["generations"])
        self.target = self._make_target(int(config["target_depth"]))
        self._x: dict[int, np.ndarray] = {}
        self._y: dict[int, np.ndarray] = {}
        self._probe = self.point(0)[:_PROBE_SIZE]

    # ---------------------------------------------------------------- declarations
    @property
    def objectives(self) -> tuple[Objective, ...]:
        return (Objective("neg_mse", hmax=0.0, threshold=None),)

    @property
    def environments(self) -> tuple[int, ...]:
        return tuple(range(self.initial_points + self.generations))

    def _make_target(self, depth: int) -> Tree:
        rng = task_data_rng(self.seed, _TARGET_STREAM, depth)
        for _ in range(100_000):
            tree = grow(rng, depth)
            if tree.depth() == depth:
                return tree
        raise RuntimeError(f"could not draw a target of depth {depth}")

    def point(self, index: int) -> np.ndarray:
        """Training vector ``index``: a deterministic function of (seed, index)."""
        if index not in self._x:
            rng = task_data_rng(self.seed, _POINT_STREAM, index)
            self._x[index] = rng.uniform(-1.0, 1.0, self.length)
        return self._x[index]

    def target_output(self, index: int) -> np.ndarray:
        if index not in self._y:
            self._y[index] = evaluate_tree(self.target, self.point(index))
        return self._y[index]

    # ---------------------------------------------------------------- variation
    def random_genome(self, rng: np.random.Generator) -> Tree:
        return grow(rng, int(self.config["target_depth"]))

    def mutate(self, genome: Tree, rng: np.random.Generator) -> Tree:
        """Replace a random node by a random operator or operand; delete surplus branches or
        grow missing ones so the node has its new arity."""
        i = int(rng.integers(len(genome)))
        depth = genome.node_depths()[i]
        if depth >= self.max_depth or rng.random() < 0.5:
            op = OPERANDS[int(rng.integers(2))]
        else:
            op = OPERATORS[int(rng.integers(3))]
        const = float(rng.uniform(-1.0, 1.0)) if op == CONST else 0.0
        old = genome.subtree(i)
        children: list[Tree] = []
        j = 1
        for _ in range(ARITY[old.ops[0]]):
            end = old.subtree_end(j)
            children.append(Tree(old.ops[j:end], old.consts[j:end]))
            j = end
        children = children[: ARITY[op]]
        while len(children) < ARITY[op]:
            children.append(grow(rng, self.max_depth, depth + 1))
        ops = (op, *(o for c in children for o in c.ops))
        consts = (const, *(v for c in children for v in c.consts))
        return genome.replace(i, Tree(ops, consts))

    def crossover(self, a: Tree, b: Tree, rng: np.random.Generator) -> tuple[Tree, Tree]:
        """Probabilistic functional crossover (see module docstring)."""
        i = int(rng.integers(len(a)))
        _, out_a = evaluate_tree(a, self._probe, record=True)
        _, out_b = evaluate_tree(b, self._probe, record=True)
        # every node of b at once: each row's mean is the same pairwise sum as its own mean
        distance = np.abs(np.stack(out_b) - out_a[i]).mean(axis=1)
        weights = 1.0 / (1.0 + distance)
        j = int(rng.choice(len(b), p=weights / weights.sum()))
        sub_a, sub_b = a.subtree(i), b.subtree(j)
        new_a, new_b = a.replace(i, sub_b), b.replace(j, sub_a)
        if new_a.depth() > self.max_depth or new_b.depth() > self.max_depth:
            return a, b
        return new_a, new_b

    @staticmethod
    def distance(outputs_a: dict[int, np.ndarray], outputs_b: dict[int, np.ndarray]) -> float:
        """Sum over points of the summed absolute output differences (deterministic crowding)."""
        envs = sorted(outputs_a)
        a = np.stack([outputs_a[env] for env in envs]).astype(np.float64)
        b = np.stack([outputs_b[env] for env in envs])
        # one row per point: each row's sum is the same pairwise sum as that point's own, and
        # the points are added in the same order
        total = 0.0
        for point_sum in np.abs(a - b).sum(axis=1).tolist():
            total += point_sum
        return total

    # ---------------------------------------------------------------- simulation
    def episode(self, genome: Tree, env_id: int, rng: np.random.Generator) -> Episode:
        x = self.point(env_id)
        y = self.target_output(env_id)
        t = self.steps_per_env
        chunk = self.length // t
        scale = t / self.length
        pieces = []
        for step in range(t):
            sl = slice(step * chunk, (step + 1) * chunk)
            out = evaluate_tree(genome, x[sl])
            pieces.append(out)
            diff = out - y[sl]
            yield (-float(np.dot(diff, diff)) * scale,)
        # outputs kept in float32: they only serve the crowding distance
        return np.concatenate(pieces).astype(np.float32)

    def encode_genome(self, genome: Tree) -> dict[str, Any]:
        return genome.to_wire()

    def decode_genome(self, data: dict[str, Any]) -> Tree:
        return Tree.from_wire(data)

    def genome_problem(self, genome: Tree) -> str:
        if len(genome.consts) != len(genome.ops):
            return f"{len(genome.ops)} nodes but {len(genome.consts)} constants"
        if unknown := sorted(set(genome.ops) - set(ARITY)):
            return f"unknown operators {unknown}"
        need = 1  # operands still to come: a prefix tree ends where this reaches 0
        for i, op in enumerate(genome.ops):
            if need == 0:
                return f"nodes after the tree's end at node {i}"
            need += ARITY[op] - 1
        return "" if need == 0 else f"{need} operands missing"
