"""All-or-nothing replacement of an output folder's contents (used by :mod:`supercav.reproduce`).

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
can be taken belongs to a dead run (``owner.json`` names its pid) and is removed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import json
import os
import platform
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
    "OutChanged",
    "Staging",
    "clean_stale",
    "locked",
    "out_tree_problems",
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
            problems.append(f"{top} is not writable (the run replaces it, to update {rel})")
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
    """A descriptor holding an exclusive lock on ``folder``, or None if another process has it."""
    try:
        fd = os.open(folder, os.O_RDONLY)
    except OSError:
        return None
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
    except OSError:
        os.close(fd)
        return None
    return fd


def _owner(folder: Path) -> str:
    try:
        info = json.loads((folder / OWNER_FILE).read_text(encoding="utf-8"))
        return f"pid {info['pid']} on {info['host']}, started {info['started']}"
    except (OSError, ValueError, KeyError, TypeError):
        return "an unknown run"


def rmtree(path: Path) -> None:
    """Remove a folder tree, also where a read-only sub-folder blocks it (never raises)."""

    def unblock(function: Any, name: str, exc: Any) -> None:
        try:
            parent = os.path.dirname(name)
            os.chmod(parent, stat.S_IRWXU)
            if os.path.isdir(name) and not os.path.islink(name):
                os.chmod(name, stat.S_IRWXU)
                shutil.rmtree(name, ignore_errors=True)
            else:
                os.unlink(name)
        except OSError:
            pass

    if os.path.lexists(path):
        shutil.rmtree(path, onerror=unblock)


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


def marker_bytes(out_dir: Path) -> bytes | None:
    """Raw content of the commit marker, or None if there is none."""
    try:
        return (out_dir / COMMIT_MARKER).read_bytes()
    except FileNotFoundError:
        return None
    except OSError:  # a folder or an unreadable file: present, content unknown
        return b"<unreadable>"


def write_marker(out_dir: Path, content: Mapping[str, Any], tmp_dir: Path) -> None:
    """Write the commit marker atomically (its temporary file lives in ``tmp_dir``)."""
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
        os.replace(tmp, out_dir / COMMIT_MARKER)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def finish_marker(out_dir: Path, outstanding: Sequence[str], tmp_dir: Path) -> None:
    """After a swap: keep the marker only for notebooks an older interruption left mixed."""
    if outstanding:
        write_marker(out_dir, {"notebooks": list(outstanding)}, tmp_dir)
    else:
        (out_dir / COMMIT_MARKER).unlink(missing_ok=True)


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


def recover(out_dir: Path, log: Log) -> list[str] | None:
    """Complete a swap a killed run left half-done; return notebooks still possibly mixed.

    Call with ``out_dir`` locked. Returns ``None`` when there is no marker (the last commit
    completed, or was completed now), else the notebooks whose outputs may mix two runs.
    """
    raw = marker_bytes(out_dir)
    if raw is None:
        return None
    try:
        journal = json.loads(raw.decode("utf-8"))
        notebooks = [str(n) for n in journal["notebooks"]]
    except (ValueError, KeyError, TypeError):
        return []  # unreadable: the caller lists every notebook
    name = journal.get("staging")
    entries = journal.get("entries")
    staging_path = out_dir / name if isinstance(name, str) and name.startswith(STAGING_PREFIX) \
        else None
    if staging_path is None or not isinstance(entries, list) or not staging_path.is_dir():
        return notebooks
    fd = _try_lock(staging_path)
    if fd is None:
        return notebooks  # pragma: no cover - its owner holds out_dir's lock while swapping
    try:
        _roll_forward(out_dir, staging_path, [str(e) for e in entries])
        outstanding = [str(n) for n in journal.get("outstanding_after", [])]
        finish_marker(out_dir, outstanding, staging_path)
    except OSError as exc:
        log(f"warning: could not complete the interrupted commit recorded in "
            f"{out_dir / COMMIT_MARKER} ({exc})")
        os.close(fd)
        return notebooks
    log(f"warning: completed the commit that {_owner(staging_path)} left unfinished in "
        f"{out_dir} (it was killed while swapping its results in)")
    os.close(fd)
    rmtree(staging_path)
    return outstanding or None


def clean_stale(out_dir: Path, log: Log) -> None:
    """Remove staging folders of dead runs (their lock is free); call with ``out_dir`` locked."""
    for path in sorted(out_dir.glob(STAGING_PREFIX + "*")):
        if not path.is_dir() or path.is_symlink():
            continue
        fd = _try_lock(path)
        if fd is None:
            continue  # a live run
        owner = _owner(path)
        os.close(fd)
        rmtree(path)
        log(f"warning: removed the staging folder {path} left by {owner}, which is no longer "
            "running")
