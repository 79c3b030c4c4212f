"""Command line: ``python -m supercav model | reproduce | bench | sweep``.

``reproduce``, ``bench`` and ``sweep`` parse their own options (``-h`` after the command);
see :mod:`supercav.runner.reproduce`, :mod:`supercav.runner.bench`, :mod:`supercav.runner.sweep`.
Exit codes: :func:`build_parser`'s epilog; bad input (2) is one line ``error: ...`` on stderr, no traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from typing import Any, Sequence

from supercav import __version__
from supercav.paths import RepositoryNotFoundError, repo_root

__all__ = ["build_parser", "format_description", "main"]

PROG = "python -m supercav"
FORWARDED = ("reproduce", "bench", "sweep")  # modules of supercav.runner that parse their own options


def build_parser() -> argparse.ArgumentParser:
    """Top-level parser (the forwarded commands parse their own options)."""
    parser = argparse.ArgumentParser(
        prog=PROG, description="Reproduction of ILC for a supercavitating vehicle.",
        epilog="Exit codes: 0 success; 1 a notebook or a sweep task failed (reproduce --check: "
               "outputs differ); 2 bad input (a file, key, parameter, notebook name or "
               "scheduler address); 130 interrupted.")
    parser.add_argument("--version", action="version", version=f"supercav-ilc {__version__}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands.add_parser("reproduce", add_help=False,
                        help="regenerate reports/ (--out, --quick, --only, --check; reproduce -h)")
    model = commands.add_parser(
        "model", help="describe the linearised model",
        description="Trim the vehicle, linearise it and print A, B, C and the poles and zeros of "
                    "each input channel (cavitator and fin to pitch rate).",
        epilog="Example: python -m supercav model --params data/vehicles/dzielski_kurdila.toml "
               "--variant paper")
    model.add_argument("--params", required=True, metavar="FILE",
                       help="vehicle parameter TOML; a relative path is looked up in the working "
                            "directory, then in the repository root")
    model.add_argument("--variant", required=True, choices=("paper", "consistent"),
                       help="paper: the linearisation as printed (eqs. 27-28); consistent: the "
                            "Jacobian of the printed nonlinear model")
    model.add_argument("--json", action="store_true", help="print JSON")
    commands.add_parser("bench", add_help=False, help="benchmarks (see bench -h)")
    commands.add_parser("sweep", add_help=False, help="run a parameter sweep (see sweep -h)")
    return parser


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return 2


def _scalar(value: Any) -> str:
    return f"{value:.6g}" if isinstance(value, float) else str(value)


def _is_scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def _format_item(key: str, value: Any, indent: int) -> list[str]:
    pad = "  " * indent
    if isinstance(value, dict):
        lines = [f"{pad}{key}:"]
        for sub_key, sub_value in value.items():
            lines += _format_item(str(sub_key), sub_value, indent + 1)
        return lines
    if isinstance(value, list) and value and all(
            isinstance(row, list) and all(map(_is_scalar, row)) for row in value):  # a matrix
        cells = [[_scalar(x) for x in row] for row in value]
        width = max((len(c) for row in cells for c in row), default=0)
        return [f"{pad}{key}:"] + [f"{pad}  [" + "  ".join(c.rjust(width) for c in row) + "]"
                                   for row in cells]
    if isinstance(value, list) and all(map(_is_scalar, value)):
        return [f"{pad}{key}: [" + ", ".join(map(_scalar, value)) + "]"]
    if isinstance(value, list):
        return [f"{pad}{key}:"] + [line for index, item in enumerate(value)
                                   for line in _format_item(f"[{index}]", item, indent + 1)]
    return [f"{pad}{key}: {_scalar(value)}"]


def format_description(description: dict[str, Any]) -> str:
    """Readable text for a model description: keys in order, matrices row by row."""
    return "\n".join(line for key, value in description.items()
                     for line in _format_item(str(key), value, 0))


def _find_params(given: str) -> tuple[Path, str]:
    """A ``--params`` file: as given if it exists, else in the repository root; and where looked."""
    path = Path(given).expanduser()
    if path.is_absolute() or path.exists():
        return path, ""
    try:
        root = repo_root()
    except RepositoryNotFoundError:
        return path, f" (looked in {Path.cwd()})"
    if (root / path).exists():
        return root / path, ""
    return path, f" (looked in {Path.cwd()} or in the repository root {root})"


def _run_model(args: argparse.Namespace) -> int:
    from supercav.vehicle.model import describe_model  # here: --help does not load the model's maths

    path, looked = _find_params(args.params)
    try:
        description = describe_model(str(path), args.variant)
    except (ValueError, FileNotFoundError) as exc:
        return _error(str(exc) if path.exists() else f"--params {args.params}: file not found"
                      f"{looked}")
    if "parameter_file" in description:  # as given, not as found
        description["parameter_file"] = args.params
    print(json.dumps(description, indent=2) if args.json else format_description(description))
    return 0


def main(argv: Sequence[str] | None = None) -> int:
    """Run the command line and return its exit code (``argv``: default ``sys.argv[1:]``)."""
    parser = build_parser()
    try:
        args, rest = parser.parse_known_args(list(sys.argv[1:] if argv is None else argv))
        if args.command in FORWARDED:
            module = importlib.import_module(f"supercav.runner.{args.command}")
            extra = {"prog": f"{PROG} reproduce"} if args.command == "reproduce" else {}
            return int(module.main(rest, **extra) or 0)
        if rest:
            parser.error(f"unrecognized arguments: {' '.join(rest)}")
        return _run_model(args)
    except RepositoryNotFoundError as exc:  # a non-editable install used outside a checkout
        return _error(str(exc))
    except SystemExit as exc:  # argparse: --help (0) or a usage error (2); sys.exit() in bench
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or 0
        print(exc.code, file=sys.stderr)
        return 1
