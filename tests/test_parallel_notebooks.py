"""``reproduce`` runs notebooks side by side (``--jobs``): really at the same time, each after the
notebooks it reads (:attr:`Notebook.reads`), and a failure stops the kernel beside it."""

import dataclasses
import json
import os
import sys
import time
from pathlib import Path

import pytest

from supercav.studies import notebook_params
from supercav.runner import reproduce as rp
from test_reproduce import NB_FAIL, _run, first_run, out, tree  # noqa: F401 - fixtures

ROOT = Path(__file__).resolve().parents[1]


def _notebook(tmp_path: Path, name: str, source: str) -> notebook_params.Notebook:
    """nb_fail's parameters and set-up with its failing last cell replaced by ``source``; no outputs."""
    nb = json.loads((ROOT / NB_FAIL.path).read_text())
    nb["cells"][-1]["source"] = source
    path = tmp_path / f"{name}.ipynb"
    path.write_text(json.dumps(nb))
    return dataclasses.replace(NB_FAIL, name=name, path=path, outputs=())


def _rendezvous(here: Path, me: str, other: str) -> str:
    """A cell that says it started, then waits (at most 60 s) until the other notebook has started."""
    return (f"import time\nfrom pathlib import Path\nPath({str(here / me)!r}).touch()\n"
            f"deadline = time.monotonic() + 60\n"
            f"while not Path({str(here / other)!r}).exists():\n"
            f"    assert time.monotonic() < deadline, 'the other notebook never ran beside this one'\n"
            f"    time.sleep(0.05)")


def _alive(pid: int) -> bool:
    try:
        state = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0]
    except (FileNotFoundError, IndexError):
        return False
    return state not in ("Z", "X")  # a zombie has exited


@pytest.mark.notebook
def test_two_notebooks_run_at_the_same_time(out, tmp_path):
    """Each notebook waits until the other has started: only a run with both kernels at once ends."""
    here = tmp_path / "rendezvous"
    here.mkdir()
    pair = [_notebook(tmp_path, "nb_x", _rendezvous(here, "x", "y")),
            _notebook(tmp_path, "nb_y", _rendezvous(here, "y", "x"))]
    code, log, err = _run(out, pair, jobs=2)
    assert code == 0, err.text
    assert sorted(log.lines[:2]) == ["[1/2] nb_x ...", "[2/2] nb_y ..."]  # both started before either ended


@pytest.mark.notebook
def test_a_failure_stops_the_notebook_beside_it(out, tmp_path):
    """A notebook that fails at once beside one that would run for two minutes: the run stops in
    seconds, OUT unchanged, the other kernel killed."""
    pid_file = tmp_path / "sleeper.pid"
    sleeper = _notebook(tmp_path, "nb_sleep", f"import os, time\nopen({str(pid_file)!r}, 'w').write(str(os.getpid()))\n"
                                              "time.sleep(120)")
    failing = dataclasses.replace(NB_FAIL, reads=())
    before = tree(out)
    started = time.monotonic()
    code, log, err = _run(out, [sleeper, failing], jobs=2)
    elapsed = time.monotonic() - started
    assert code == 1 and "ZeroDivisionError" in err.lines[0], err.text
    assert "stopped at nb_fail" in err.text and "[2/2] nb_fail ... FAILED" in log.text
    assert elapsed < 60, f"the run waited {elapsed:.0f} s for the sleeping notebook"
    assert tree(out) == before
    assert pid_file.is_file() and not _alive(int(pid_file.read_text()))
    assert not rp._LIVE_KERNELS


@pytest.mark.notebook
def test_a_notebook_waits_for_the_notebooks_it_reads(out, tmp_path):
    """nb_late reads nb_early's output: with two jobs it still starts only after nb_early ended."""
    here = tmp_path / "marks"
    here.mkdir()
    early = _notebook(tmp_path, "nb_early", f"import time\ntime.sleep(2)\nopen({str(here / 'early')!r}, 'w').write('done')")
    late = dataclasses.replace(
        _notebook(tmp_path, "nb_late", f"assert open({str(here / 'early')!r}).read() == 'done'"), reads=("nb_early",))
    code, log, err = _run(out, [early, late], jobs=2)
    assert code == 0, err.text
    assert log.lines[:3] == ["[1/2] nb_early ...", log.lines[1], "[2/2] nb_late ..."]
    assert log.lines[1].startswith("[1/2] nb_early ... ok (")


@pytest.mark.parametrize("jobs", [0, -1, rp.MAX_JOBS + 1, True, 1.5, "2"])
def test_jobs_out_of_range_is_bad_input(out, jobs):
    before = tree(out)
    code, _, err = _run(out, jobs=jobs)
    assert code == 2 and len(err.lines) == 1 and "--jobs: expected an integer from 1 to" in err.lines[0]
    assert tree(out) == before


def test_the_command_refuses_jobs_zero(tmp_path, capsys):
    assert rp.main(["--jobs", "0", "--out", str(tmp_path / "r")]) == 2
    assert "--jobs: expected an integer from 1 to" in capsys.readouterr().err


def test_reads_name_earlier_notebooks():
    """The declared order is a serial order too: what a notebook reads runs before it."""
    order = [nb.name for nb in notebook_params.NOTEBOOKS]
    for i, nb in enumerate(notebook_params.NOTEBOOKS):
        assert set(nb.reads) <= set(order[:i]), (nb.name, nb.reads)


def test_the_claims_notebook_reads_every_notebook_whose_tables_it_reads():
    """Notebook 07 reads tables/NAME.csv of the claims and of their regions: each is an output of
    a notebook in its ``reads`` (else with two jobs it could read a table being rewritten)."""
    from supercav.studies.claims import ROWS
    from supercav.studies.claims.base import tables_read
    from supercav.studies.claims.space import REGION_TABLES

    claims_nb = notebook_params.notebook("07_claims")
    written = {rel for nb in notebook_params.NOTEBOOKS if nb.name in claims_nb.reads for rel in nb.outputs}
    names = set(tables_read(r.claim for r in ROWS)[0]) | set(REGION_TABLES)
    assert len(names) > 25
    assert {f"tables/{name}.csv" for name in names} <= written, sorted(
        name for name in names if f"tables/{name}.csv" not in written)
    others = {nb.name for nb in notebook_params.NOTEBOOKS} - {claims_nb.name, "09_sweeps"}
    assert set(claims_nb.reads) == others


@pytest.mark.skipif(os.name != "posix", reason="Unix sockets: POSIX only (TCP with CURVE elsewhere)")
def test_kernels_use_unix_sockets_in_their_private_folder_not_tcp_ports(tmp_path):
    """Two kernels starting at once cannot be handed the same TCP port: they use no port at all."""
    import asyncio
    import json

    from supercav.runner.reproduce import _kernel_manager_class

    async def start_two():
        managers = [_kernel_manager_class(dict(os.environ), ROOT, tmp_path)() for _ in range(2)]
        await asyncio.gather(*(km.start_kernel() for km in managers))
        try:
            infos = [json.loads(Path(km.connection_file).read_text()) for km in managers]
            for km in managers:
                kc = km.client()
                kc.start_channels()
                await kc.wait_for_ready(timeout=60)
                kc.stop_channels()
            return infos
        finally:
            await asyncio.gather(*(km.shutdown_kernel(now=True) for km in managers))

    infos = asyncio.run(start_two())
    assert [i["transport"] for i in infos] == ["ipc", "ipc"]
    assert all(Path(i["ip"]).parent == tmp_path for i in infos) and infos[0]["ip"] != infos[1]["ip"]
