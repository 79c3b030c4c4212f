"""Run ``reproduce`` on the fixture notebook nb_ok_b in this process (for the kill tests).

Usage: ``python tests/fault_run.py OUT``. Prints (flushed) ``start``, the run's log lines, and
``before-exchange`` / ``after-exchange`` around :meth:`supercav.runner.publish.Staging.publish`,
pausing 0.3 s at each marker so that a test can kill the process at that moment. Exit code: that
of :func:`supercav.runner.reproduce.main` (SIGTERM and SIGHUP handled as in the command).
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


def main() -> int:
    exchange = publish.Staging.publish

    def publish_with_markers(self, *args, **kwargs):
        marker("before-exchange")
        result = exchange(self, *args, **kwargs)
        marker("after-exchange")
        return result

    publish.Staging.publish = publish_with_markers
    for signum in (signal.SIGTERM, signal.SIGHUP):
        signal.signal(signum, signal.default_int_handler)
    notebooks = [nb for nb in FIXTURE_NOTEBOOKS if nb.name == "nb_ok_b"]  # reads OUT's fx_a.csv
    marker("start")
    code = reproduce.reproduce(sys.argv[1], notebooks=notebooks, repo=ROOT,
                               log=lambda line: print(line, flush=True))
    marker(f"exit {code}")
    return code


if __name__ == "__main__":
    sys.exit(main())
