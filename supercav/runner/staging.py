"""All-or-nothing replacement of an output folder's contents (used by :mod:`supercav.runner.reproduce`).

The run builds the *complete* new tree of the output folder ``OUT`` in a staging folder
inside ``OUT`` (so on the same filesystem, and private to ``OUT``: no collisions in a shared
temporary folder)::

    OUT/.reproduce-staging-XXXX/
        owner.json      the owning run: pid, host, start time (the folder is flock-ed by it)
        kernel/         the kernels' connection files (they hold the session key), mode 0700
        tree/           a copy of OUT (minus the runner's dot entries), then the notebooks'
                        outputs, the executed copies and the summary
        old/            where the replaced entries of OUT go during the swap

Then :func:`swap_in` moves the top-level entries that differ (``tables/``, ``figures/``,
``README.md``, ...) into ``OUT`` with two :func:`os.rename` calls each (``OUT/e -> old/e``,
``tree/e -> OUT/e``). Everything that can fail is checked before the first rename (write
permission on ``OUT`` and on each directory moved, same filesystem, ``OUT`` unchanged since the
start); SIGINT/SIGTERM/SIGHUP are deferred during the renames; an ``OSError`` from a rename
rolls the renames done so far back. A journal (the commit marker ``OUT/.regeneration-in-progress``)
names the staging folder and the entries while the renames run, so that after a ``kill -9``
the next run completes the swap from the (complete, checked) staging tree.

Files of ``OUT`` that a run does not produce (files of the user, other notebooks' outputs with
``--only``) are part of the copy and so survive; a file a notebook deletes in its staging tree
is restored from ``OUT`` (runs never delete files from ``OUT``). Top-level entries whose name
starts with a dot are the runner's (or private) and are never copied, moved or deleted.

Locks: ``OUT`` itself is ``flock``-ed while a run inspects or changes it (recovery, clean-up of
stale staging folders, creation of its staging folder, the final checks and the swap); each
staging folder is ``flock``-ed by its run for the run's whole life. A staging folder whose lock
can be taken belongs to a dead run (``owner.json`` names its pid) and is removed, unless it may
hold the only copy of something (below).

Guarantees about the journal (everything found in ``OUT`` is untrusted input)
------------------------------------------------------------------------------
* **Durable before the first rename.** The journal is written to a temporary file in the
  staging folder, ``fsync``-ed, renamed into place, and ``OUT`` itself is ``fsync``-ed, all
  before the first rename of the swap (:func:`write_marker`).
* **Strict schema** (:func:`read_journal`): a JSON object with the known fields only, each of
  its type (``notebooks`` and ``outstanding_after``: lists of notebook names; ``staging``: the
  name of a staging folder, ``.reproduce-staging-`` and letters, digits or ``_``; ``entries``:
  distinct single path components, no ``/``, no ``..``, no name starting with a dot; ``pid``:
  a positive integer; ``what``, ``host``, ``written``: strings), at most 1 MiB, a regular file
  (opened without following a link, never blocking on a FIFO).
* **Moves stay inside OUT.** Before anything is moved, :func:`recover` checks with ``lstat``
  (never following a link) that the staging folder is a real directory directly inside
  ``OUT`` with real ``tree/`` and ``old/``, that every entry to move is a regular file or a
  real folder, that no rename would replace an existing file of ``old/``, and that all of it
  is on ``OUT``'s filesystem. Only then are the renames done.
* **Nothing is lost on a bad journal.** A journal that fails any check, cannot be read (an
  empty or truncated file, a folder, a link, a FIFO), or whose roll-forward fails part way,
  raises :class:`JournalError`: nothing is moved or deleted, and the message names the
  journal, what is wrong, and how to recover by hand. ``reproduce`` reports it on one line and
  exits 1.
* **Stale staging folders** are removed by :func:`clean_stale` only when no journal may refer
  to them: never while a journal exists that cannot be read or checked, never the folder a
  journal names, and never one whose ``old/`` holds an entry missing from ``OUT`` (a swap
  interrupted between its two renames whose journal is gone: ``old/`` then holds the only
  copy of the previous version, ``tree/`` of the new one); such a folder stops the run with a
  :class:`JournalError` saying what to move back.
* **No chmod outside the staging folder.** :func:`rmtree` never follows a link, refuses a
  root that is not a real directory, and only changes the mode of folders below the root it
  removes (to get past read-only sub-folders).
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import platform
import re
import shutil
import signal
import stat
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Callable, Iterator, Mapping, Sequence

__all__ = [
    "COMMIT_MARKER",
    "STAGING_PREFIX",
    "Journal",
    "JournalError",
    "OutChanged",
    "Staging",
    "clean_stale",
    "locked",
    "out_location_problem",
    "out_tree_problems",
    "read_journal",
    "recover",
    "rmtree",
    "snapshot",
    "swap_in",
]

#: Prefix of the staging folders (inside the output folder).
STAGING_PREFIX = ".reproduce-staging-"
#: Journal of a swap in progress (and, after an unrecoverable interruption, the notebooks
#: whose outputs may mix two runs).
COMMIT_MARKER = ".regeneration-in-progress"
OWNER_FILE = "owner.json"

Log = Callable[[str], Any]
StatKey = tuple[int, int]


class OutChanged(Exception):
    """The output folder changed under the run (a file vanished while it was read, ...)."""


# --------------------------------------------------------------------------- walking OUT


#: Top-level folders of OUT written by another command, never by a notebook: ``sweeps/`` is
#: ``python -m supercav sweep``'s (resumable shards appear there while a sweep runs; notebook
#: 09 reads the committed results from the repository, not from the staging tree).
OWNED_ELSEWHERE = frozenset({"sweeps"})


def _is_private(name: str) -> bool:
    """Top-level names the runner never copies, moves or deletes."""
    return name.startswith(".") or name in OWNED_ELSEWHERE


def _walk(root: Path) -> Iterator[tuple[str, os.stat_result]]:
    """Every entry below ``root`` (top-level dot entries pruned) as (relative path, lstat)."""

    def fail(exc: OSError) -> None:
        raise exc

    for folder, dirs, files in os.walk(root, onerror=fail):
        rel_folder = Path(folder).relative_to(root)
        if rel_folder == Path("."):
            dirs[:] = [d for d in dirs if not _is_private(d)]
            files = [f for f in files if not _is_private(f)]
        dirs.sort()
        for name in [*dirs, *sorted(files)]:
            rel = (rel_folder / name).as_posix()
            try:
                yield rel, os.lstat(root / rel)
            except FileNotFoundError as exc:
                raise OutChanged(f"{root / rel} vanished while it was being read") from exc


def snapshot(root: Path) -> dict[str, StatKey]:
    """``{relative path: (size, mtime_ns)}`` of the regular files below ``root``.

    Raises
    ------
    OutChanged
        If a file vanishes while the folder is read.
    """
    if not root.is_dir():
        return {}
    try:
        return {rel: (st.st_size, st.st_mtime_ns) for rel, st in _walk(root)
                if stat.S_ISREG(st.st_mode)}
    except FileNotFoundError as exc:  # a folder vanished under os.walk
        raise OutChanged(f"{exc.filename} vanished while it was being read") from exc


def out_location_problem(out_dir: Path) -> str | None:
    """Why ``out_dir`` (an ``--out`` folder) cannot be used or created, or None.

    A path below a regular file, an existing non-folder, or a folder (or, for one still to be
    created, its nearest existing parent) this user cannot write.
    """
    out_dir = Path(out_dir)
    folder, missing = out_dir, False
    while not os.path.lexists(folder):
        folder, missing = folder.parent, True
    if missing:
        if not folder.is_dir():
            return f"--out {out_dir}: cannot be created, {folder} is a file, not a folder"
        if not os.access(folder, os.W_OK | os.X_OK):
            return f"--out {out_dir}: cannot be created, {folder} is not writable"
        return None
    if not out_dir.is_dir():
        return f"--out {out_dir} exists and is not a folder"
    if not os.access(out_dir, os.R_OK | os.W_OK | os.X_OK):
        return f"--out {out_dir} is not writable (or not readable)"
    return None


def out_tree_problems(out_dir: Path, targets: Sequence[str], check_access: bool = True) -> list[str]:
    """What would stop a run from staging ``out_dir`` and swapping ``targets`` in.

    Parameters
    ----------
    out_dir : pathlib.Path
        The output folder (may not exist yet).
    targets : sequence of str
        Relative paths the run will write (expected outputs, executed copies, summary).
    check_access : bool
        Also check read/write permissions (``os.access``; always granted to root).

    Returns
    -------
    list of str
        One line per problem, naming the path.
    """
    if not out_dir.is_dir():
        return []
    problems: list[str] = []
    if check_access and not os.access(out_dir, os.R_OK | os.W_OK | os.X_OK):
        problems.append(f"{out_dir} is not writable (or not readable)")
    device = out_dir.stat().st_dev
    try:
        for rel, st in _walk(out_dir):
            path = out_dir / rel
            if stat.S_ISLNK(st.st_mode):
                problems.append(f"{path} is a symbolic link (staging cannot isolate writes "
                                "through it; replace it by a copy or remove it)")
            elif stat.S_ISDIR(st.st_mode):
                if check_access and not os.access(path, os.R_OK | os.X_OK):
                    problems.append(f"{path} is not readable")
                if "/" not in rel and st.st_dev != device:
                    problems.append(f"{path} is on another filesystem than {out_dir} (a mount "
                                    "point cannot be replaced by a rename)")
            elif stat.S_ISREG(st.st_mode):
                if check_access and not os.access(path, os.R_OK):
                    problems.append(f"{path} is not readable")
            else:
                problems.append(f"{path} is not a regular file or folder")
    except OSError as exc:
        problems.append(f"cannot read {exc.filename or out_dir}: {exc.strerror or exc}")
    except OutChanged as exc:
        problems.append(str(exc))
    unwritable: dict[Path, list[str]] = {}  # one line per folder, not one per file in it
    for rel in targets:
        parts = rel.split("/")
        for depth in range(1, len(parts)):
            folder = out_dir.joinpath(*parts[:depth])
            if os.path.lexists(folder) and not folder.is_dir():
                problems.append(f"{folder} is not a folder, but {rel} goes below it")
                break
        target = out_dir / rel
        if target.is_dir() and not target.is_symlink():
            problems.append(f"{target} is a folder where the run writes the file {rel}")
        top = out_dir / parts[0]
        if (check_access and len(parts) > 1 and top.is_dir()
                and not os.access(top, os.W_OK)):
            unwritable.setdefault(top, []).append(rel)
    for top, rels in unwritable.items():
        more = f" and {len(rels) - 1} other file(s) in it" if len(rels) > 1 else ""
        problems.append(f"{top} is not writable (the run replaces it, to update {rels[0]}{more})")
    return list(dict.fromkeys(problems))


# --------------------------------------------------------------------------- locks


@contextlib.contextmanager
def locked(folder: Path) -> Iterator[None]:
    """Hold an exclusive ``flock`` on ``folder`` (blocking)."""
    fd = os.open(folder, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # releases the lock


def _try_lock(folder: Path) -> int | None:
    """A descriptor holding an exclusive lock on ``folder``, or None if another process has it.

    ``folder`` itself is never followed if it is a symbolic link (None then, too).
    """
    try:
        fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _read_regular(path: Path, limit: int) -> bytes:
    """The bytes of ``path`` if it is a regular file of at most ``limit`` bytes.

    Never follows a symbolic link and never blocks (a FIFO is refused, not opened for good).

    Raises
    ------
    FileNotFoundError
        If there is no such entry.
    OSError
        For a link, a folder, a FIFO or device, a file above ``limit``, or a read error
        (``strerror`` says which).
    """
    try:
        fd = os.open(path, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_NOCTTY)
    except OSError as exc:
        if exc.errno == errno.ELOOP:
            raise OSError(errno.ELOOP, "is a symbolic link", str(path)) from None
        if exc.errno == errno.EISDIR:
            raise OSError(errno.EISDIR, "is a folder, not a file", str(path)) from None
        raise
    try:
        st = os.fstat(fd)
        if stat.S_ISDIR(st.st_mode):
            raise OSError(errno.EISDIR, "is a folder, not a file", str(path))
        if not stat.S_ISREG(st.st_mode):
            raise OSError(errno.EINVAL, "is not a regular file", str(path))
        if st.st_size > limit:
            raise OSError(errno.EFBIG, f"is larger than {limit} bytes", str(path))
        with os.fdopen(os.dup(fd), "rb") as handle:
            data = handle.read(limit + 1)
        if len(data) > limit:
            raise OSError(errno.EFBIG, f"is larger than {limit} bytes", str(path))
        return data
    finally:
        os.close(fd)


def _owner(folder: Path) -> str:
    try:
        info = json.loads(_read_regular(folder / OWNER_FILE, 1 << 16).decode("utf-8"))
        return f"pid {int(info['pid'])} on {str(info['host'])[:100]}, started {str(info['started'])[:40]}"
    except (OSError, ValueError, KeyError, TypeError):
        return "an unknown run"


def _is_real_dir(path: str | os.PathLike) -> bool:
    """``path`` is a folder and not a symbolic link (``lstat``)."""
    try:
        return stat.S_ISDIR(os.lstat(path).st_mode)
    except OSError:
        return False


def rmtree(path: Path) -> None:
    """Remove a folder tree, also where a read-only sub-folder blocks it (never raises).

    Never follows a symbolic link: a ``path`` that is not a real folder is left alone, links
    inside are removed as links. Modes are only changed on ``path`` and folders below it,
    never on its parent or anything outside it.
    """
    root = os.path.abspath(path)
    if not _is_real_dir(root):
        return

    def inside(name: str) -> bool:
        name = os.path.abspath(name)
        return name == root or name.startswith(root + os.sep)

    def unblock(function: Any, name: str, exc: Any) -> None:
        try:
            parent = os.path.dirname(os.path.abspath(name))
            if inside(parent) and _is_real_dir(parent):
                os.chmod(parent, stat.S_IRWXU)
            if inside(name) and _is_real_dir(name):
                os.chmod(name, stat.S_IRWXU)
                shutil.rmtree(name, ignore_errors=True)
            elif inside(name) and name != root:
                os.unlink(name)
        except OSError:
            pass

    shutil.rmtree(root, onerror=unblock)


# --------------------------------------------------------------------------- staging


@dataclass
class Staging:
    """A run's staging folder inside the output folder (see the module docstring)."""

    out_dir: Path
    path: Path
    fd: int
    modes: dict[str, int] = field(default_factory=dict)
    seeded: dict[str, StatKey] = field(default_factory=dict)

    @property
    def tree(self) -> Path:
        return self.path / "tree"

    @property
    def old(self) -> Path:
        return self.path / "old"

    @property
    def kernel_dir(self) -> Path:
        return self.path / "kernel"

    @classmethod
    def create(cls, out_dir: Path) -> "Staging":
        """Create and lock a new staging folder in ``out_dir`` (call with ``out_dir`` locked)."""
        path = Path(tempfile.mkdtemp(prefix=STAGING_PREFIX, dir=out_dir))
        fd = _try_lock(path)
        if fd is None:  # pragma: no cover - a fresh private folder cannot be locked by others
            raise OSError(errno.EAGAIN, "cannot lock the new staging folder", str(path))
        try:
            (path / OWNER_FILE).write_text(json.dumps(
                {"pid": os.getpid(), "host": platform.node(),
                 "started": time.strftime("%Y-%m-%dT%H:%M:%S%z")}) + "\n", encoding="utf-8")
            (path / "tree").mkdir()
            (path / "old").mkdir()
            (path / "kernel").mkdir(mode=0o700)
        except BaseException:
            os.close(fd)
            rmtree(path)
            raise
        return cls(out_dir, path, fd)

    def seed(self) -> None:
        """Copy ``out_dir`` (minus its dot entries and the summary) into the tree.

        Copies are writable by their owner (a read-only file in ``out_dir`` must not stop
        the notebook that rewrites it); :meth:`restore` puts the original modes back.
        """
        out_dir, tree = self.out_dir, self.tree
        if not out_dir.is_dir():
            return
        for rel, st in _walk(out_dir):
            source, target = out_dir / rel, tree / rel
            mode = stat.S_IMODE(st.st_mode)
            if stat.S_ISDIR(st.st_mode):
                target.mkdir()
                self.modes[rel] = mode
            elif stat.S_ISREG(st.st_mode):
                if rel == "README.md":
                    continue  # rewritten by the run
                try:
                    shutil.copy2(source, target)
                except FileNotFoundError as exc:
                    raise OutChanged(f"{source} vanished while it was being copied") from exc
                os.chmod(target, mode | stat.S_IWUSR)
                self.modes[rel] = mode
                self.seeded[rel] = (st.st_size, st.st_mtime_ns)
            else:
                raise OutChanged(f"{source} is not a regular file or folder")

    def restore(self) -> None:
        """Put back seeded files a notebook deleted, and the original modes."""
        for rel in self.seeded:
            target = self.tree / rel
            if not os.path.lexists(target):
                target.parent.mkdir(parents=True, exist_ok=True)
                shutil.copy2(self.out_dir / rel, target)
        # deepest first, so that a read-only folder is restored after its contents
        for rel in sorted(self.modes, key=lambda r: r.count("/"), reverse=True):
            target = self.tree / rel
            if os.path.lexists(target) and not target.is_symlink():
                os.chmod(target, self.modes[rel])

    def close(self) -> None:
        """Remove the staging folder and release its lock."""
        rmtree(self.path)
        with contextlib.suppress(OSError):
            os.close(self.fd)

    def release(self) -> None:
        """Release the lock but keep the folder (a later run completes an interrupted swap)."""
        with contextlib.suppress(OSError):
            os.close(self.fd)


def changed_entries(out_dir: Path, tree: Path, out_at_start: Mapping[str, StatKey]) -> list[str]:
    """Top-level entries of ``tree`` whose files differ from those of ``out_dir`` at the start."""
    now = snapshot(tree)
    changed = {rel.split("/")[0] for rel in now if now[rel] != out_at_start.get(rel)}
    summary = tree / "README.md"
    if "README.md" in changed and (out_dir / "README.md").is_file():
        if (out_dir / "README.md").read_bytes() == summary.read_bytes():
            changed.discard("README.md")  # same bytes: nothing to replace
    return sorted(changed, key=lambda name: (name == "README.md", name))


# --------------------------------------------------------------------------- the swap


@contextlib.contextmanager
def deferred_signals() -> Iterator[list[int]]:
    """Defer SIGINT, SIGTERM and SIGHUP (main thread only); yields the signals received."""
    received: list[int] = []
    if threading.current_thread() is not threading.main_thread():
        yield received
        return
    previous = {}
    for signum in (signal.SIGINT, signal.SIGTERM, signal.SIGHUP):
        previous[signum] = signal.signal(signum, lambda s, f: received.append(s))
    try:
        yield received
    finally:
        for signum, handler in previous.items():
            signal.signal(signum, handler)


#: Largest journal read (a real one is well under 1 KiB per entry).
MAX_JOURNAL_BYTES = 1 << 20


def marker_bytes(out_dir: Path) -> bytes | None:
    """Raw content of the commit marker, or None if there is none (never follows a link)."""
    try:
        return _read_regular(out_dir / COMMIT_MARKER, MAX_JOURNAL_BYTES)
    except FileNotFoundError:
        return None
    except OSError as exc:  # a folder, a link, a FIFO, unreadable: present, content unknown
        return f"<unreadable: {exc.strerror or exc}>".encode()


def _fsync_dir(folder: Path) -> None:
    """Make a rename or a new entry in ``folder`` durable."""
    fd = os.open(folder, os.O_RDONLY | os.O_DIRECTORY)
    try:
        os.fsync(fd)
    finally:
        os.close(fd)


def write_marker(out_dir: Path, content: Mapping[str, Any], tmp_dir: Path) -> None:
    """Write the commit marker atomically and durably (its temporary file lives in ``tmp_dir``).

    The file is ``fsync``-ed before it is renamed into place and ``out_dir`` after, so that
    the journal is on disk before the first rename of a swap.
    """
    text = json.dumps({
        "what": "python -m supercav reproduce is replacing the contents of this folder, or "
                "was interrupted while doing so; the next run completes or reports it",
        **content,
        "pid": os.getpid(),
        "host": platform.node(),
        "written": time.strftime("%Y-%m-%dT%H:%M:%S%z"),
    }, indent=1) + "\n"
    fd, tmp = tempfile.mkstemp(prefix="marker-", dir=tmp_dir)
    try:
        with os.fdopen(fd, "w", encoding="utf-8") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.replace(tmp, out_dir / COMMIT_MARKER)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise
    _fsync_dir(out_dir)


def finish_marker(out_dir: Path, outstanding: Sequence[str], tmp_dir: Path) -> None:
    """After a swap: keep the marker only for notebooks an older interruption left mixed."""
    if outstanding:
        write_marker(out_dir, {"notebooks": list(outstanding)}, tmp_dir)
    else:
        (out_dir / COMMIT_MARKER).unlink(missing_ok=True)
        _fsync_dir(out_dir)


def _rename(source: Path, target: Path) -> None:
    os.rename(source, target)


def _roll_forward(out_dir: Path, staging_path: Path, entries: Sequence[str]) -> None:
    """Complete a swap (idempotent: each entry is either still in tree/ or already moved)."""
    tree, old = staging_path / "tree", staging_path / "old"
    for name in entries:
        if not os.path.lexists(tree / name):
            continue  # moved in already
        if os.path.lexists(out_dir / name):
            _rename(out_dir / name, old / name)
        _rename(tree / name, out_dir / name)


def swap_problems(out_dir: Path, tree: Path, entries: Sequence[str]) -> list[str]:
    """What would make a rename of the swap fail (checked before the first rename)."""
    problems = []
    if not os.access(out_dir, os.W_OK | os.X_OK):
        problems.append(f"{out_dir} is not writable")
    device = os.stat(out_dir).st_dev
    for name in entries:
        for path in (out_dir / name, tree / name):
            if not os.path.lexists(path):
                continue
            st = os.lstat(path)
            if st.st_dev != device:
                problems.append(f"{path} is on another filesystem than {out_dir}")
            if stat.S_ISDIR(st.st_mode) and not os.access(path, os.W_OK):
                problems.append(f"{path} is not writable (a folder can only be moved with "
                                "write permission on it)")
    return problems


def swap_in(out_dir: Path, staging: Staging, entries: Sequence[str], notebooks: Sequence[str],
            outstanding: Sequence[str], marker_at_start: bytes | None) -> list[int]:
    """Swap the staged entries into ``out_dir`` (call with ``out_dir`` locked, checks done).

    Returns the signals received (and deferred) during the swap. On an ``OSError`` the renames
    done so far are undone and the error is raised again; if undoing fails too, the journal
    stays (the next run completes the swap from the staging folder, which is kept) and
    :class:`SwapBroken` is raised.
    """
    write_marker(out_dir, {"notebooks": list(dict.fromkeys([*outstanding, *notebooks])),
                           "outstanding_after": list(outstanding),
                           "staging": staging.path.name, "entries": list(entries)},
                 staging.path)
    done: list[str] = []
    with deferred_signals() as received:
        try:
            for name in entries:
                moved_old = False
                if os.path.lexists(out_dir / name):
                    _rename(out_dir / name, staging.old / name)
                    moved_old = True
                try:
                    _rename(staging.tree / name, out_dir / name)
                except OSError:
                    if moved_old:
                        _rename(staging.old / name, out_dir / name)
                    raise
                done.append(name)
            finish_marker(out_dir, outstanding, staging.path)
        except OSError as exc:
            try:
                for name in reversed(done):
                    _rename(out_dir / name, staging.tree / name)
                    if os.path.lexists(staging.old / name):
                        _rename(staging.old / name, out_dir / name)
                if marker_at_start is None:
                    (out_dir / COMMIT_MARKER).unlink(missing_ok=True)
                else:
                    (out_dir / COMMIT_MARKER).write_bytes(marker_at_start)
            except OSError as undo:
                raise SwapBroken(exc, undo) from exc
            raise
    return received


class SwapBroken(Exception):
    """A rename of the swap failed and undoing the renames done so far failed too."""

    def __init__(self, error: OSError, undo: OSError) -> None:
        super().__init__(f"{error}; undoing it failed as well ({undo})")


# --------------------------------------------------------------------------- recovery


class JournalError(Exception):
    """The journal cannot be read or trusted, or completing its swap failed.

    Nothing was moved or deleted by the check that raised it; the message (one line) names
    the journal, says what is wrong and how to recover by hand.
    """


@dataclass(frozen=True)
class Journal:
    """A checked journal (see the module docstring for its schema)."""

    notebooks: tuple[str, ...]
    outstanding_after: tuple[str, ...] = ()
    staging: str | None = None
    entries: tuple[str, ...] = ()


_NOTEBOOK_NAME = re.compile(r"[A-Za-z0-9][A-Za-z0-9_.-]{0,127}")
_STAGING_NAME = re.compile(re.escape(STAGING_PREFIX) + r"[A-Za-z0-9_]{1,64}")
_STRING_FIELDS = ("what", "host", "written")
_JOURNAL_FIELDS = ("what", "notebooks", "outstanding_after", "staging", "entries", "pid", "host",
                   "written")


def _entry_problem(name: Any) -> str | None:
    """Why ``name`` is not a top-level entry a swap may move (None if it is one)."""
    if not isinstance(name, str):
        return f"expected a string, got {type(name).__name__}"
    if not name or name in (".", "..") or "/" in name or "\0" in name or len(name) > 255:
        return f"{name!r} is not a single path component"
    if _is_private(name):
        return f"{name!r} is a private name (starts with a dot or belongs to another command)"
    return None


def _names(raw: Any, field_name: str, check: Callable[[Any], str | None]) -> tuple[str, ...]:
    if not isinstance(raw, list):
        raise ValueError(f"field '{field_name}': expected a list, got {type(raw).__name__}")
    for index, item in enumerate(raw):
        problem = check(item)
        if problem:
            raise ValueError(f"field '{field_name}'[{index}]: {problem}")
    if len(set(raw)) != len(raw):
        raise ValueError(f"field '{field_name}': names repeat")
    return tuple(raw)


def _notebook_problem(name: Any) -> str | None:
    if not isinstance(name, str):
        return f"expected a notebook name, got {type(name).__name__}"
    if not _NOTEBOOK_NAME.fullmatch(name):
        return f"{name[:80]!r} is not a notebook name"
    return None


def parse_journal(raw: bytes) -> Journal:
    """Check a journal's content against the schema (see the module docstring).

    Raises
    ------
    ValueError
        Naming the field and what was expected.
    """
    if not raw.strip():
        raise ValueError("it is empty (truncated?)")
    try:
        data = json.loads(raw.decode("utf-8"))
    except (UnicodeDecodeError, ValueError) as exc:
        raise ValueError(f"it is not valid JSON ({str(exc)[:100]}; truncated?)") from None
    if not isinstance(data, dict):
        raise ValueError(f"expected a JSON object, got {type(data).__name__}")
    unknown = sorted(set(data) - set(_JOURNAL_FIELDS))
    if unknown:
        raise ValueError(f"unknown field {unknown[0][:80]!r} (known: {', '.join(_JOURNAL_FIELDS)})")
    if "notebooks" not in data:
        raise ValueError("field 'notebooks' is missing")
    for name in _STRING_FIELDS:
        if name in data and not isinstance(data[name], str):
            raise ValueError(f"field '{name}': expected a string, got {type(data[name]).__name__}")
    if "pid" in data and not (isinstance(data["pid"], int) and not isinstance(data["pid"], bool)
                              and data["pid"] > 0):
        raise ValueError(f"field 'pid': expected a positive integer, got {data['pid']!r}"[:200])
    notebooks = _names(data["notebooks"], "notebooks", _notebook_problem)
    outstanding = _names(data.get("outstanding_after", []), "outstanding_after", _notebook_problem)
    if not set(outstanding) <= set(notebooks):
        raise ValueError("field 'outstanding_after': expected a subset of 'notebooks'")
    if ("staging" in data) != ("entries" in data):
        raise ValueError("fields 'staging' and 'entries' go together")
    staging_name = data.get("staging")
    if staging_name is not None and not (isinstance(staging_name, str)
                                         and _STAGING_NAME.fullmatch(staging_name)):
        raise ValueError(f"field 'staging': expected the name of a staging folder "
                         f"({STAGING_PREFIX}XXXX, letters, digits or _), got {staging_name!r}"[:300])
    entries = _names(data.get("entries", []), "entries", _entry_problem)
    return Journal(notebooks, outstanding, staging_name, entries)


def _by_hand(out_dir: Path) -> str:
    """How to complete an interrupted swap by hand (one sentence)."""
    return (f"to recover by hand: for each NAME in {out_dir}/{STAGING_PREFIX}*/old/ that is "
            f"missing from {out_dir}, move that staging folder's tree/NAME (the new version) or "
            f"old/NAME (the previous one) back into {out_dir}; then delete "
            f"{out_dir / COMMIT_MARKER} and run again")


def read_journal(out_dir: Path) -> Journal | None:
    """The checked journal of ``out_dir``, or None if there is none.

    Raises
    ------
    JournalError
        If it cannot be read or fails the schema (nothing is moved or deleted).
    """
    path = out_dir / COMMIT_MARKER
    try:
        raw = _read_regular(path, MAX_JOURNAL_BYTES)
    except FileNotFoundError:
        return None
    except OSError as exc:
        raise JournalError(f"the swap journal {path} cannot be read ({exc.strerror or exc}); "
                           f"nothing was moved or deleted; {_by_hand(out_dir)}") from None
    try:
        return parse_journal(raw)
    except ValueError as exc:
        raise JournalError(f"the swap journal {path} is not valid: {exc}; nothing was moved or "
                           f"deleted; {_by_hand(out_dir)}") from None


def _staging_problems(out_dir: Path, staging_path: Path, entries: Sequence[str]) -> list[str]:
    """What makes a roll-forward from ``staging_path`` unsafe (``lstat`` only, no links)."""
    problems = []
    device = os.lstat(out_dir).st_dev
    st = os.lstat(staging_path)
    if not stat.S_ISDIR(st.st_mode):
        kind = "a symbolic link" if stat.S_ISLNK(st.st_mode) else "not a folder"
        return [f"the staging folder {staging_path} is {kind}"]
    for sub in ("tree", "old"):
        try:
            sub_st = os.lstat(staging_path / sub)
        except FileNotFoundError:
            problems.append(f"{staging_path / sub} is missing")
            continue
        if not stat.S_ISDIR(sub_st.st_mode):
            kind = "a symbolic link" if stat.S_ISLNK(sub_st.st_mode) else "not a folder"
            problems.append(f"{staging_path / sub} is {kind}")
        elif sub_st.st_dev != device:
            problems.append(f"{staging_path / sub} is on another filesystem than {out_dir}")
    if problems:
        return problems
    tree, old = staging_path / "tree", staging_path / "old"
    for name in entries:
        try:
            new_st = os.lstat(tree / name)
        except FileNotFoundError:
            continue  # moved in already
        if not (stat.S_ISREG(new_st.st_mode) or stat.S_ISDIR(new_st.st_mode)):
            problems.append(f"{tree / name} is not a regular file or folder")
        elif new_st.st_dev != device:
            problems.append(f"{tree / name} is on another filesystem than {out_dir}")
        if os.path.lexists(out_dir / name):
            cur_st = os.lstat(out_dir / name)
            if stat.S_ISLNK(cur_st.st_mode):
                problems.append(f"{out_dir / name} is a symbolic link")
            if os.path.lexists(old / name):
                problems.append(f"both {out_dir / name} and {old / name} exist (moving one onto "
                                "the other would lose it)")
    return problems


def recover(out_dir: Path, log: Log) -> list[str] | None:
    """Complete a swap a killed run left half-done; return notebooks still possibly mixed.

    Call with ``out_dir`` locked. Returns ``None`` when there is no marker (the last commit
    completed, or was completed now), else the notebooks whose outputs may mix two runs (a
    journal that names no staging folder, or one that no longer exists).

    Raises
    ------
    JournalError
        The journal cannot be read, fails the schema, names a staging folder that is not safe
        to move from (see :func:`_staging_problems`), one locked by a live process, or a
        rename of the roll-forward failed. Nothing is moved or deleted by the checks; a failed
        roll-forward keeps the journal and the staging folder (the next run resumes it).
    """
    journal = read_journal(out_dir)
    if journal is None:
        return None
    path = out_dir / COMMIT_MARKER
    if journal.staging is None or not os.path.lexists(out_dir / journal.staging):
        return list(journal.notebooks) or None
    staging_path = out_dir / journal.staging
    problems = _staging_problems(out_dir, staging_path, journal.entries)
    if problems:
        raise JournalError(f"the swap journal {path} is not safe to complete: "
                           f"{'; '.join(problems[:3])}; nothing was moved or deleted; "
                           f"{_by_hand(out_dir)}")
    fd = _try_lock(staging_path)
    if fd is None:
        raise JournalError(f"the swap journal {path} names {staging_path}, which a running process "
                           "holds locked; nothing was moved or deleted; run again when it has ended")
    try:
        try:
            _roll_forward(out_dir, staging_path, journal.entries)
            finish_marker(out_dir, journal.outstanding_after, staging_path)
        except OSError as exc:
            raise JournalError(
                f"completing the interrupted commit recorded in {path} failed ({exc}); the "
                f"journal and {staging_path} are kept; fix the cause and run again") from None
        log(f"warning: completed the commit that {_owner(staging_path)} left unfinished in "
            f"{out_dir} (it was killed while swapping its results in)")
    finally:
        os.close(fd)
    rmtree(staging_path)
    return list(journal.outstanding_after) or None


def _only_copies(out_dir: Path, staging_path: Path) -> list[str]:
    """Entries of ``staging_path/old`` missing from ``out_dir`` (old/ holds their only copy)."""
    old = staging_path / "old"
    if not _is_real_dir(old):
        return []
    try:
        names = sorted(os.listdir(old))
    except OSError:
        return ["old/ (unreadable)"]
    return [name for name in names if not os.path.lexists(out_dir / name)]


def clean_stale(out_dir: Path, log: Log) -> None:
    """Remove staging folders of dead runs (their lock is free); call with ``out_dir`` locked.

    Never removes a folder a journal may refer to: nothing at all while a journal exists that
    cannot be read or checked, not the folder a journal names, and not a folder whose old/
    holds an entry missing from ``out_dir``.

    Raises
    ------
    JournalError
        From :func:`read_journal`, or for a dead run's folder that holds the only copy of an
        entry (nothing removed).
    """
    journal = read_journal(out_dir)
    named = journal.staging if journal is not None else None
    for path in sorted(out_dir.glob(STAGING_PREFIX + "*")):
        if path.name == named or not _is_real_dir(path):
            continue
        fd = _try_lock(path)
        if fd is None:
            continue  # a live run
        try:
            owner = _owner(path)
            kept = _only_copies(out_dir, path)
            if kept:
                raise JournalError(
                    f"the staging folder {path}, left by {owner}, holds the only copy of "
                    f"{', '.join(kept[:5])} (missing from {out_dir}: a commit interrupted between "
                    f"its renames, whose journal {out_dir / COMMIT_MARKER} is gone); nothing was "
                    f"moved or deleted; move {path / 'tree'}/NAME (new) or {path / 'old'}/NAME "
                    f"(previous) back into {out_dir} for each, then delete {path} and run again")
        finally:
            os.close(fd)
        rmtree(path)
        log(f"warning: removed the staging folder {path} left by {owner}, which is no longer "
            "running")
