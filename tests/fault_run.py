"""Run ``reproduce`` on the fixture notebook nb_ok_b in this process (for the kill tests).

Usage: ``python tests/fault_run.py OUT [--stand-in]``. With ``--stand-in`` papermill is replaced
by a stand-in that writes nb_ok_b's outputs and its executed copy without a kernel, pausing 0.5 s
half-way (the rest of ``reproduce`` runs as it is: plan, staging copy, normalisation, summary,
publication), so that a run costs a second instead of a kernel's start-up. Prints (flushed) ``start``, the run's log lines, and
``before-exchange`` / ``after-exchange`` around :meth:`supercav.runner.publish.Staging.publish`,
pausing 0.3 s at each marker so that a test can kill the process at that moment. Exit code: that
of :func:`supercav.runner.reproduce.main` (SIGTERM and SIGHUP handled as in the command; SIGINT's
default handler restored, as a terminal's shell leaves it, also when the tests are started from a
background or ``nohup`` shell where it is inherited as ignored).
"""

import signal
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path[:0] = [str(ROOT), str(ROOT / "tests" / "fixtures")]

from fixture_specs import FIXTURE_NOTEBOOKS  # noqa: E402

from supercav.runner import publish, reproduce  # noqa: E402


def marker(text: str) -> None:
    print(text, flush=True)
    time.sleep(0.3)


def stand_in(nb, source, values, tree, repo, timeout_s, kernel_dir) -> None:
    """nb_ok_b's work without a kernel: its table and figure from fixture A's table, its copy."""
    import shutil

    (tree / "tables" / "fx_b.csv").write_text((tree / "tables" / "fx_a.csv").read_text() + "stand-in\n")
    time.sleep(0.5)
    (tree / "figures").mkdir(exist_ok=True)
    (tree / "figures" / "fx_b.png").write_bytes(b"\x89PNG stand-in")
    (tree / nb.executed_path).parent.mkdir(parents=True, exist_ok=True)
    shutil.copyfile(source, tree / nb.executed_path)


def main() -> int:
    exchange = publish.Staging.publish

    def publish_with_markers(self, *args, **kwargs):
        marker("before-exchange")
        result = exchange(self, *args, **kwargs)
        marker("after-exchange")
        return result

    publish.Staging.publish = publish_with_markers
    if "--stand-in" in sys.argv:
        reproduce._run_notebook = stand_in
    # SIGINT too: from a background or nohup shell this process inherits it ignored (the tests send it)
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.default_int_handler)
    notebooks = [nb for nb in FIXTURE_NOTEBOOKS if nb.name == "nb_ok_b"]  # reads OUT's fx_a.csv
    marker("start")
    code = reproduce.reproduce(sys.argv[1], notebooks=notebooks, repo=ROOT,
                               log=lambda line: print(line, flush=True))
    marker(f"exit {code}")
    return code


if __name__ == "__main__":
    sys.exit(main())
