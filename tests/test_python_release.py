"""The outputs do not depend on the Python patch release the project runs on.

``requires-python`` admits every 3.11 release; Debian 12 ships 3.11.2, the committed reports were
made on 3.11.7. Two things differed between them for identical results: ``numpy.savez`` writes
ZIP64 entries whose headers changed between the releases ("version made by" 2.0 against 4.5), and
the executed copies and the summary recorded the patch release. These tests fix both to what does
not depend on the release.
"""

from __future__ import annotations

import io
import json
import struct
import sys
import zlib
from pathlib import Path

import nbformat
import numpy as np
import pytest

from supercav.report.tables import write_npz
from supercav.runner.executed import normalise
from supercav.runner.summary import package_versions, python_series

REPO = Path(__file__).resolve().parents[1]


def zip_by_the_format(entries: dict[str, bytes]) -> bytes:
    """A stored ZIP 2.0 archive built from the format's own record layouts (APPNOTE 4.3),
    not with :mod:`zipfile`: entries dated 1980-01-01 00:00, made on Unix, mode 0600."""
    dos_time, dos_date = 0, (0 << 9) | (1 << 5) | 1
    local, central = b"", b""
    for name, data in entries.items():
        raw_name = name.encode("ascii")
        crc = zlib.crc32(data)
        offset = len(local)
        local += struct.pack("<4s2B4HL2L2H", b"PK\x03\x04", 20, 0, 0, 0, dos_time, dos_date,
                             crc, len(data), len(data), len(raw_name), 0) + raw_name + data
        central += struct.pack("<4s4B4HL2L5H2L", b"PK\x01\x02", 20, 3, 20, 0, 0, 0, dos_time,
                               dos_date, crc, len(data), len(data), len(raw_name), 0, 0, 0, 0,
                               0o600 << 16, offset) + raw_name
    end = struct.pack("<4s4H2LH", b"PK\x05\x06", 0, 0, len(entries), len(entries), len(central),
                      len(local), 0)
    return local + central + end


def npy_bytes(value) -> bytes:
    buffer = io.BytesIO()
    np.lib.format.write_array(buffer, np.asarray(value), allow_pickle=False)
    return buffer.getvalue()


def test_npz_bytes_are_fixed_by_the_zip_format_not_by_the_zipfile_release(tmp_path):
    arrays = {"H": np.tril(np.arange(12.0).reshape(3, 4)), "n_trials": np.int64(200),
              "q": np.array([1.0, np.nan, -np.inf])}
    path = write_npz(tmp_path / "data" / "case.npz", **arrays)
    expected = zip_by_the_format({f"{k}.npy": npy_bytes(v) for k, v in arrays.items()})
    assert path.read_bytes() == expected
    loaded = np.load(path)
    assert loaded.files == list(arrays)
    for name, value in arrays.items():
        assert loaded[name].dtype == np.asarray(value).dtype
        assert loaded[name].tobytes() == np.asarray(value).tobytes()


def test_npz_refuses_object_arrays_instead_of_pickling_them(tmp_path):
    with pytest.raises(ValueError):
        write_npz(tmp_path / "x.npz", bad=np.array([{"a": 1}], dtype=object))


@pytest.mark.parametrize("path", sorted((REPO / "reports" / "data").glob("*.npz")), ids=lambda p: p.name)
def test_committed_npz_files_are_in_the_release_independent_form(path, tmp_path):
    """Rewriting a committed data file from its own arrays gives the same bytes (a file written
    by ``numpy.savez``'s ZIP64 path, as before this change, differs)."""
    from supercav.report.tables import NPZ_DIGITS_KEY

    with np.load(path, allow_pickle=False) as stored:
        arrays = {name: stored[name] for name in stored.files}
    digits = arrays.pop(NPZ_DIGITS_KEY, None)  # a quantized file: quantizing its arrays again changes nothing
    rewritten = write_npz(tmp_path / path.name, significant_digits=None if digits is None else int(digits), **arrays)
    assert rewritten.read_bytes() == path.read_bytes()


@pytest.mark.parametrize("version", ["3.11.2", "3.11.7", "3.11.11"])
def test_executed_copies_record_the_python_series_only(version):
    nb = nbformat.v4.new_notebook(metadata={"language_info": {"name": "python", "version": version}})
    clean = normalise(nb, {"/tmp/staging": "reports"})
    assert clean["metadata"]["language_info"] == {"name": "python", "version": "3.11"}


def test_the_summary_records_the_python_series_only():
    assert python_series("3.11.2") == python_series("3.11.7") == "3.11"
    assert package_versions(())["python"] == f"{sys.version_info.major}.{sys.version_info.minor}"


def test_committed_reports_name_no_python_patch_release():
    for executed in sorted((REPO / "reports" / "notebooks").glob("*.ipynb")):
        version = json.loads(executed.read_text(encoding="utf-8"))["metadata"]["language_info"]["version"]
        assert version.count(".") == 1, (executed.name, version)
    summary = (REPO / "reports" / "README.md").read_text(encoding="utf-8")
    rows = [line for line in summary.splitlines() if line.startswith("| python |")]
    assert len(rows) == 1 and rows[0].split("|")[2].strip().count(".") == 1, rows
