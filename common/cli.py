"""Running a typer app the way every evo command does: bad input is one line and exit 2."""

from __future__ import annotations

import sys

import typer

try:  # typer < 0.20 depends on click; later releases vendor it
    from click.exceptions import ClickException as _CliError
except ImportError:  # pragma: no cover - depends on the installed typer
    from typer import TyperException as _CliError

from common.errors import BadInput

EXIT_BAD_INPUT = 2
EXIT_INTERRUPTED = 130


def run_typer_app(app: typer.Typer, prog: str, argv: list[str] | None = None) -> int:
    """Run ``app``; map bad input to one line on stderr and exit code 2, never a traceback."""
    args = sys.argv[1:] if argv is None else argv
    if not args:
        args = ["--help"]
    try:
        # without standalone mode typer returns the code of a typer.Exit (and 130 for Ctrl-C)
        code = app(args=args, standalone_mode=False, prog_name=prog)
    except BadInput as exc:
        print(f"{prog}: error: {exc}", file=sys.stderr)
        return EXIT_BAD_INPUT
    except _CliError as exc:
        message = " ".join(exc.format_message().split())
        print(f"{prog}: error: {message}", file=sys.stderr)
        return exc.exit_code
    except typer.Exit as exc:
        return exc.exit_code
    except typer.Abort:
        print(f"{prog}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except KeyboardInterrupt:
        print(f"{prog}: interrupted (summary written)", file=sys.stderr)
        return EXIT_INTERRUPTED
    if isinstance(code, int) and not isinstance(code, bool):
        if code == EXIT_INTERRUPTED:
            print(f"{prog}: interrupted (checkpoint and summary written)", file=sys.stderr)
        return code
    return 0
