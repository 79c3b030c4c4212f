"""Command-line interface: ``python -m supercav <command> ...``.

Commands
--------
reproduce [--out DIR] [--quick] [--only NAME ...] [--timeout SECONDS]
    Re-run the notebooks with papermill and regenerate tables, figures,
    executed copies and ``README.md`` (default ``DIR``: ``<repo>/reports``),
    all or nothing; each notebook has a wall-clock budget (default: a few
    times its normal duration); see :mod:`supercav.runner.reproduce`.
model --params FILE --variant paper|consistent [--json]
    Describe the trimmed, linearised model (trim, A, B, C, poles, zeros per
    channel) as returned by ``supercav.vehicle.model.describe_model``; JSON with
    ``--json``, readable text otherwise.
bench [ARGS ...]
    Forwarded to ``supercav.runner.bench.main``.
sweep SWEEP.toml [--workers N | --scheduler ADDRESS [--worker-wait S]] [--out DIR]
      [--allow-long] [--quiet] [--collect]
    Forwarded to ``supercav.runner.sweep.main``: exit 1 when some tasks failed, the pool
    broke or a write failed (a rerun resumes), 2 for bad input (the sweep file,
    ``--out``, a scheduler that cannot be used, an estimate above the limit),
    130 when interrupted; see :mod:`supercav.runner.sweep` for what is guaranteed.

Exit codes
----------
0
    Success.
1
    A notebook failed, timed out or was interrupted, or the output folder
    changed under the run (``reproduce``; the output folder is unchanged).
2
    Bad input: unknown command or option, invalid parameter file or value,
    unknown notebook name, missing module, no repository root found
    (see :func:`supercav.runner.nbparams.repo_root`). A one-line ``error: ...`` is
    printed to stderr, without a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import json
import sys
from pathlib import Path
from types import ModuleType
from typing import Any, Sequence

__all__ = ["EXIT_BAD_INPUT", "build_parser", "format_description", "main"]

EXIT_OK = 0
EXIT_BAD_INPUT = 2
PROG = "python -m supercav"
MODEL_VARIANTS = ("paper", "consistent")


def build_parser() -> argparse.ArgumentParser:
    """Top-level parser; ``reproduce`` and ``bench`` parse their own options."""
    parser = argparse.ArgumentParser(
        prog=PROG,
        description="Reproduction of ILC for a supercavitating vehicle.",
        epilog="Exit codes: 0 success; 1 a notebook failed (reproduce; with --check: outputs "
               "differ) or a sweep task failed; 2 bad input (a file, key, parameter, notebook "
               "name or scheduler address); 130 an interrupted sweep (rerun to resume).",
    )
    parser.add_argument("--version", action="version", version=f"supercav-ilc {_version()}")
    commands = parser.add_subparsers(dest="command", metavar="COMMAND", required=True)
    commands.add_parser(
        "reproduce",
        add_help=False,
        help="regenerate reports (options: --out DIR, --quick, --only NAME; see reproduce -h)",
    )
    model = commands.add_parser(
        "model", help="describe the linearised model",
        description="Trim the vehicle, linearise it and print A, B, C and the poles and zeros of "
                    "each input channel (cavitator and fin to pitch rate).",
        epilog="Example: python -m supercav model --params data/vehicles/dzielski_kurdila.toml "
               "--variant paper")
    model.add_argument("--params", required=True, metavar="FILE",
                       help="vehicle parameter TOML; a relative path is looked up in the working "
                            "directory, then in the repository root (as notebook paths are)")
    model.add_argument("--variant", required=True, choices=MODEL_VARIANTS,
                       help="paper: the linearisation as printed (eqs. 27-28); consistent: the "
                            "Jacobian of the printed nonlinear model")
    model.add_argument("--json", action="store_true", help="print JSON")
    commands.add_parser("bench", add_help=False, help="benchmarks (see bench -h)")
    commands.add_parser("sweep", add_help=False, help="run a parameter sweep (see sweep -h)")
    return parser


def _error(message: str) -> int:
    print(f"error: {message}", file=sys.stderr)
    return EXIT_BAD_INPUT


def _import_optional(module: str) -> ModuleType | None:
    """Import ``module``; ``None`` if that module itself does not exist."""
    try:
        return importlib.import_module(module)
    except ModuleNotFoundError as exc:
        if exc.name != module:
            raise
        return None


# --------------------------------------------------------------------------- model output


def _scalar(value: Any) -> str:
    if isinstance(value, float):
        return f"{value:.6g}"
    return str(value)


def _is_scalar(value: Any) -> bool:
    return value is None or isinstance(value, (bool, int, float, str))


def _is_matrix(value: Any) -> bool:
    return (
        isinstance(value, list)
        and bool(value)
        and all(isinstance(row, list) and all(_is_scalar(x) for x in row) for row in value)
    )


def _matrix_rows(matrix: list[list[Any]]) -> list[str]:
    cells = [[_scalar(x) for x in row] for row in matrix]
    width = max((len(c) for row in cells for c in row), default=0)
    return ["[" + "  ".join(c.rjust(width) for c in row) + "]" for row in cells]


def _format_item(key: str, value: Any, indent: int) -> list[str]:
    pad = "  " * indent
    if isinstance(value, dict):
        lines = [f"{pad}{key}:"]
        for sub_key, sub_value in value.items():
            lines += _format_item(str(sub_key), sub_value, indent + 1)
        return lines or [f"{pad}{key}: {{}}"]
    if _is_matrix(value):
        return [f"{pad}{key}:"] + [f"{pad}  {row}" for row in _matrix_rows(value)]
    if isinstance(value, list) and all(_is_scalar(x) for x in value):
        return [f"{pad}{key}: [" + ", ".join(_scalar(x) for x in value) + "]"]
    if isinstance(value, list):
        lines = [f"{pad}{key}:"]
        for index, item in enumerate(value):
            lines += _format_item(f"[{index}]", item, indent + 1)
        return lines
    return [f"{pad}{key}: {_scalar(value)}"]


def format_description(description: dict[str, Any]) -> str:
    """Readable text for a model description: keys in order, matrices row by row.

    Parameters
    ----------
    description : dict
        JSON-serialisable mapping.

    Returns
    -------
    str
        One ``key: value`` line per scalar or vector, an indented block per
        nested mapping, one line per matrix row.
    """
    lines: list[str] = []
    for key, value in description.items():
        lines += _format_item(str(key), value, 0)
    return "\n".join(lines)


# --------------------------------------------------------------------------- commands


def _version() -> str:
    from supercav import __version__

    return __version__


def resolve_input_path(given: str) -> str:
    """A relative input path: in the working directory if it is there, else in the repository root.

    Returns the path as given when it exists as given (or is absolute), the repository-root path
    when only that exists, and the path as given otherwise (the reader then reports it missing;
    see :func:`_missing_message`).
    """
    from supercav.runner.nbparams import RepositoryNotFoundError, repo_root

    path = Path(given).expanduser()
    if path.is_absolute() or path.exists():
        return given
    try:
        candidate = repo_root() / path
    except RepositoryNotFoundError:
        return given
    return str(candidate) if candidate.exists() else given


def _missing_message(given: str) -> str:
    """Where a missing relative ``--params`` file was looked for."""
    from supercav.runner.nbparams import RepositoryNotFoundError, repo_root

    if Path(given).expanduser().is_absolute():
        return f"--params {given}: file not found"
    try:
        root = f" or in the repository root {repo_root()}"
    except RepositoryNotFoundError:
        root = ""
    return f"--params {given}: file not found (looked in {Path.cwd()}{root})"


def _run_model(args: argparse.Namespace) -> int:
    model = _import_optional("supercav.vehicle.model")
    if model is None or not hasattr(model, "describe_model"):
        return _error("supercav.vehicle.model.describe_model is not available")
    path = resolve_input_path(args.params)
    try:
        description = model.describe_model(path, args.variant)
    except (ValueError, FileNotFoundError) as exc:  # a missing file: say where it was looked for
        return _error(str(exc) if Path(path).expanduser().exists() else _missing_message(args.params))
    if "parameter_file" in description:  # as given, not as found
        description["parameter_file"] = args.params
    if args.json:
        print(json.dumps(description, indent=2))
    else:
        print(format_description(description))
    return EXIT_OK


def _run_bench(rest: list[str]) -> int:
    bench = _import_optional("supercav.runner.bench")
    if bench is None or not hasattr(bench, "main"):
        return _error("supercav.runner.bench is not available (module or its main() missing)")
    result = bench.main(rest)
    return int(result or 0)


def _run_sweep(rest: list[str]) -> int:
    from supercav.runner import sweep

    return sweep.main(rest, prog=f"{PROG} sweep")


def _run_reproduce(rest: list[str]) -> int:
    from supercav.runner import reproduce

    return reproduce.main(rest, prog=f"{PROG} reproduce")


def main(argv: Sequence[str] | None = None) -> int:
    """Run the CLI and return its exit code.

    Parameters
    ----------
    argv : sequence of str, optional
        Arguments without the program name; default ``sys.argv[1:]``.

    Returns
    -------
    int
        0 success, 1 a notebook failed, 2 bad input.
    """
    from supercav.runner.nbparams import RepositoryNotFoundError

    parser = build_parser()
    argv = list(sys.argv[1:] if argv is None else argv)
    try:
        args, rest = parser.parse_known_args(argv)
        if args.command == "reproduce":
            return _run_reproduce(rest)
        if args.command == "bench":
            return _run_bench(rest)
        if args.command == "sweep":
            return _run_sweep(rest)
        if rest:
            parser.error(f"unrecognized arguments: {' '.join(rest)}")
        return _run_model(args)
    except RepositoryNotFoundError as exc:  # non-editable install used outside a checkout
        return _error(str(exc))
    except SystemExit as exc:  # argparse: --help (0) or usage error (2); sys.exit() in bench
        if exc.code is None or isinstance(exc.code, int):
            return exc.code or EXIT_OK
        print(exc.code, file=sys.stderr)
        return 1
