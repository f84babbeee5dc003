"""The ``evo`` command line (typer). Bad input: one line on stderr, exit code 2."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Annotated

import typer

try:  # typer < 0.20 depends on click; later releases vendor it
    from click.exceptions import ClickException as _CliError
except ImportError:  # pragma: no cover - depends on the installed typer
    from typer import TyperException as _CliError

from common.config import parse_assignments
from common.errors import BadInput

app = typer.Typer(
    add_completion=False,
    no_args_is_help=True,
    pretty_exceptions_enable=False,
    rich_markup_mode=None,
    help="Evolution with provably safe early stopping (Bongard 2011).",
)


@app.callback()
def _root() -> None:
    """Evolution with provably safe early stopping (Bongard 2011)."""


EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


@app.command()
def run(
    task: Annotated[str, typer.Argument(help="quadruped, arm, symreg, or module:Class")],
    workers: Annotated[int, typer.Option(min=0, help="local worker processes; 0: serial")] = 3,
    seed: Annotated[int | None, typer.Option(help="run seed (overrides config)")] = None,
    stopping: Annotated[str, typer.Option(help="both, within, between or none")] = "both",
    preset: Annotated[str, typer.Option(help="paper, small or tiny")] = "paper",
    config: Annotated[Path | None, typer.Option(help="TOML or JSON config file")] = None,
    set_: Annotated[list[str] | None, typer.Option("--set", help="key=value (repeatable)")] = None,
    out: Annotated[Path | None, typer.Option(help="run directory")] = None,
    deterministic: Annotated[
        bool, typer.Option(help="serial synchronous mode of the exactness invariant")
    ] = False,
    quiet: Annotated[bool, typer.Option(help="no progress display")] = False,
) -> None:
    """Run one experiment on this machine."""
    from master.run import default_out_dir, resolve_spec, run_serial

    spec = resolve_spec(task, preset, stopping, config, parse_assignments(set_ or []), seed)
    out_dir = out or default_out_dir(spec)
    if workers > 0 and not deterministic:
        print(
            f"note: distributed workers are not available yet; running {task} serially "
            "in-process (as --workers 0)",
            file=sys.stderr,
        )
    result = run_serial(spec, out_dir, show_progress=not quiet)
    print(
        f"{out_dir}: success={result['success']} ({result['stop_reason']}) "
        f"evaluations={result['evaluations']} steps={result['steps_simulated']} "
        f"(no stopping: {result['steps_by_variant']['ws0bs0']}) "
        f"front_history_sha256={result['front_history_sha256'][:16]}"
    )


def main(argv: list[str] | None = None) -> int:
    """Entry point: maps bad input to one line and exit code 2, never a traceback."""
    args = sys.argv[1:] if argv is None else argv
    if not args:
        args = ["--help"]
    try:
        app(args=args, standalone_mode=False, prog_name="evo")
    except BadInput as exc:
        print(f"evo: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except _CliError as exc:
        message = " ".join(exc.format_message().split())
        print(f"evo: error: {message}", file=sys.stderr)
        return exc.exit_code
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        print("evo: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print("evo: interrupted (summary written)", file=sys.stderr)
        return EXIT_INTERRUPTED
    return 0


if __name__ == "__main__":
    sys.exit(main())
