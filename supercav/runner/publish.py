"""Publish a regenerated output folder ``OUT`` by one atomic directory exchange.

:class:`Staging` builds the new tree in a private folder beside ``OUT`` (same filesystem),
``OUT.parent/.NAME.staging-XXXX/tree``: a copy of ``OUT`` (links copied as links, never followed),
then the caller's outputs. :meth:`Staging.publish` swaps ``tree`` and ``OUT`` in one exchange
(``renameat2(RENAME_EXCHANGE)`` on Linux, ``renameatx_np(RENAME_SWAP)`` on macOS, elsewhere three
renames, not atomic) and removes the old tree. Nothing is read back from ``OUT`` or a staging
folder: a run killed at any moment leaves ``OUT`` old or new, at worst with a stale staging folder
beside it, which a later run removes if it is of its kind (name, real folder, this uid) and not
``flock``-ed by a live run. Locks beside ``OUT`` (never deleted): ``.NAME.lock``, one run at a
time; ``.NAME.write.lock``, shared by writers into ``OUT`` (:func:`out_write_lock`), exclusive
while the run copies ``OUT`` and while it re-syncs (what others changed in ``OUT`` since is copied
into ``tree``) and exchanges. The caller turns SIGTERM and SIGHUP into KeyboardInterrupt.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import fcntl
import os
import re
import shutil
import signal
import stat
import sys
import tempfile
from pathlib import Path
from typing import Iterator

__all__ = ["PublishError", "Staging", "exchange", "out_problem", "out_write_lock"]

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)
RENAME_EXCHANGE = 2  # linux/fs.h; macOS's RENAME_SWAP is 2 too


class PublishError(Exception):
    """One line naming the path and what is wrong; ``exit_code`` 2: refused, 1: failed."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def _walk(root: Path) -> Iterator[tuple[str, os.stat_result]]:
    """(relative path, lstat) of every entry below ``root``, parents first, links not followed."""
    stack = [""]
    while stack:
        folder = stack.pop()
        with os.scandir(root / folder) as entries:
            for entry in sorted(entries, key=lambda entry: entry.name):
                yield (rel := f"{folder}/{entry.name}".lstrip("/")), (st := entry.stat(follow_symlinks=False))
                stack += [rel] if stat.S_ISDIR(st.st_mode) else []


def _snapshot(root: Path) -> dict[str, tuple]:
    """``{relative path: (type, mode, size, mtime) of files, (type, mode) of folders, link target}``."""
    return {} if not os.path.isdir(root) else {rel: ("link", os.readlink(root / rel)) if stat.S_ISLNK(st.st_mode) else
            ("dir", stat.S_IMODE(st.st_mode)) if stat.S_ISDIR(st.st_mode) else
            ("file", stat.S_IMODE(st.st_mode), st.st_size, st.st_mtime_ns) for rel, st in _walk(root)}


def _mount_points() -> set[str]:
    """Mount points listed by /proc/self/mountinfo (bind mounts too), where it exists."""
    with contextlib.suppress(OSError):
        lines = Path("/proc/self/mountinfo").read_bytes().splitlines()
        unescape = lambda m: bytes([int(m[1], 8)])  # noqa: E731 (mountinfo writes "\040" for a space)
        return {os.fsdecode(re.sub(rb"\\([0-7]{3})", unescape, line.split()[4])) for line in lines}
    return set()


def out_problem(out_dir: Path) -> str | None:
    """Why ``out_dir`` cannot be published into (one line naming the path), or None; no side effects."""
    out = Path(os.path.abspath(out_dir))
    if below := next((p for p in out.parents if os.path.lexists(p) and not os.path.isdir(p)), None):
        return f"--out {out}: {below} is a file, not a folder"
    if not os.path.isdir(out.parent) or not os.access(out.parent, os.W_OK | os.X_OK):
        return f"--out {out}: its parent {out.parent} is not a writable folder"
    if not os.path.lexists(out):
        return None
    st, real, mounts = os.lstat(out), os.path.realpath(out), _mount_points()
    if not stat.S_ISDIR(st.st_mode):
        return f"--out {out} is a {'symbolic link' if stat.S_ISLNK(st.st_mode) else 'file'}, not a folder"
    if st.st_dev != os.stat(out.parent).st_dev or real in mounts:
        return f"--out {out} is a mount point (publishing replaces it by a folder of {out.parent})"
    for rel, sub in [("", st), *_walk(out)]:
        path, mode = out / rel, sub.st_mode
        if sub.st_dev != st.st_dev or (rel and os.path.join(real, rel) in mounts):
            return f"--out {out}: {path} is a mount point"
        if not (stat.S_ISDIR(mode) or stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
            return f"--out {out}: {path} is a special file (FIFO, socket or device)"
        if not stat.S_ISLNK(mode) and not os.access(path, os.R_OK | (os.W_OK | os.X_OK) * stat.S_ISDIR(mode)):
            return f"--out {out}: {path} is not {'writable' if stat.S_ISDIR(mode) else 'readable'}"
    return None


#: The C call that exchanges two names atomically: renameat2 (glibc >= 2.28), renameatx_np (macOS).
SWAP_CALL = {"linux": "renameat2", "darwin": "renameatx_np"}


def exchange(a: Path | str, b: Path | str, fd_a: int | None = None, fd_b: int | None = None) -> None:
    """Swap the folders ``a`` and ``b`` (names relative to the folder fds ``fd_a``, ``fd_b`` if given)
    atomically on Linux and macOS; elsewhere by three renames, not atomic. OSError on failure."""
    swap = getattr(ctypes.CDLL(None, use_errno=True), SWAP_CALL.get(sys.platform, "-"), None)
    at = lambda fd: -100 if fd is None else fd  # noqa: E731 (AT_FDCWD)
    if swap is not None:
        if swap(at(fd_a), os.fsencode(a), at(fd_b), os.fsencode(b), RENAME_EXCHANGE) == 0:
            return
        if (code := ctypes.get_errno()) not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):  # else: the fs lacks it
            raise OSError(code, os.strerror(code), str(a), None, str(b))
    parked = os.path.join(os.path.dirname(a), f".{os.path.basename(a)}.exchange-{os.getpid()}")
    os.rename(a, parked, src_dir_fd=fd_a, dst_dir_fd=fd_a)
    os.rename(b, a, src_dir_fd=fd_b, dst_dir_fd=fd_a)  # until the next rename, b does not exist
    os.rename(parked, b, src_dir_fd=fd_a, dst_dir_fd=fd_b)


def _lock(path: Path | str, how: int, dir_fd: int | None = None, folder: bool = False) -> int:
    """Open ``path`` (a lock file, created if missing, or a folder) without following a link; flock it."""
    flags = os.O_RDONLY | os.O_DIRECTORY if folder else os.O_RDWR | os.O_CREAT | os.O_NONBLOCK
    fd = os.open(path, flags | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644, dir_fd=dir_fd)
    try:
        if not (folder or stat.S_ISREG(os.fstat(fd).st_mode)):
            raise PublishError(f"the lock file {path} is not a regular file", 2)
        fcntl.flock(fd, how)
        return fd
    except BaseException:
        os.close(fd)
        raise


@contextlib.contextmanager
def out_write_lock(folder: Path) -> Iterator[None]:
    """Hold a shared lock on every exchanged tree that contains ``folder`` while writing into it."""
    with contextlib.ExitStack() as stack:
        for tree in reversed([folder := Path(os.path.abspath(folder)), *folder.parents][:-1]):
            if os.path.isfile(lock := tree.parent / f".{tree.name}.write.lock"):
                stack.callback(os.close, _lock(lock, fcntl.LOCK_SH))
        yield


@contextlib.contextmanager
def _signals_deferred() -> Iterator[None]:
    """Block SIGINT, SIGTERM and SIGHUP in this thread; they are delivered when the block ends."""
    signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)
    try:
        yield
    finally:
        signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)


def _remove(parent_fd: int, name: str, folder_fd: int) -> None:
    """Empty the folder open as ``folder_fd`` through the fd (links not followed), rmdir it by name."""
    assert shutil.rmtree.avoids_symlink_attacks  # noqa: S101 (the guarantee rests on it)
    for entry in os.listdir(folder_fd):
        if stat.S_ISDIR(os.stat(entry, dir_fd=folder_fd, follow_symlinks=False).st_mode):
            shutil.rmtree(entry, dir_fd=folder_fd)
        else:
            os.unlink(entry, dir_fd=folder_fd)
    os.rmdir(name, dir_fd=parent_fd)  # fails unless the name still is that (now empty) folder


def _copy_entry(src: Path, dst: Path, st: os.stat_result) -> None:
    """Copy a folder (empty, mode 0700 for now), a link as a link, or a file with its mode and times."""
    if stat.S_ISDIR(st.st_mode) or stat.S_ISLNK(st.st_mode):
        return os.mkdir(dst, 0o700) if stat.S_ISDIR(st.st_mode) else os.symlink(os.readlink(src), dst)
    with open(os.open(src, os.O_RDONLY | os.O_NOFOLLOW | os.O_NONBLOCK | os.O_CLOEXEC), "rb") as source:
        if not stat.S_ISREG((st := os.fstat(source.fileno())).st_mode):
            raise OSError(errno.EINVAL, "not a file, folder or link", str(src))
        with open(dst, "xb") as target:
            shutil.copyfileobj(source, target)
    os.chmod(dst, stat.S_IMODE(st.st_mode))
    os.utime(dst, ns=(st.st_atime_ns, st.st_mtime_ns))


class Staging:
    """The new tree of ``out_dir`` in a private staging folder beside it: ``with Staging(out) as stage:``."""

    def __init__(self, out_dir: Path, *, wait: bool = False) -> None:
        self.out, self.wait, self._fds, self._published = Path(os.path.abspath(out_dir)), wait, [], False
        self.folder: Path | None = None  # the staging folder (mode 0700); ``tree`` is in it
        self.tree: Path | None = None

    def __enter__(self) -> "Staging":
        if problem := out_problem(self.out):
            raise PublishError(problem, 2)
        try:
            self._enter(self.out.parent, self.out.name)
        except BaseException as exc:
            self.__exit__()
            if isinstance(exc, OSError):
                raise PublishError(f"cannot copy {self.out} into {self.folder}: {exc.strerror or exc}", 1) from exc
            raise
        return self

    def _enter(self, parent: Path, name: str) -> None:
        self._fds.append(parent_fd := os.open(parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC))
        try:
            self._fds.append(fd := _lock(run_lock := parent / f".{name}.lock", fcntl.LOCK_EX | fcntl.LOCK_NB * (not self.wait)))
        except BlockingIOError:
            pid = re.sub(r"\D", "", run_lock.read_text(errors="replace")[:20]) or "?"
            raise PublishError(f"another reproduce is writing {self.out} (pid {pid})", 2) from None
        os.ftruncate(fd, 0)
        os.write(fd, f"{os.getpid()}\n".encode())
        kind = re.compile(re.escape(f".{name}.staging-") + r"[A-Za-z0-9_]+")
        for entry in list(os.scandir(parent)):  # stale staging folders of dead runs
            st = entry.stat(follow_symlinks=False)
            if kind.fullmatch(entry.name) and stat.S_ISDIR(st.st_mode) and st.st_uid == os.getuid():
                with contextlib.suppress(OSError):  # locked by a live run, gone, or not a folder any more
                    stale = _lock(entry.name, fcntl.LOCK_EX | fcntl.LOCK_NB, parent_fd, folder=True)
                    try:
                        _remove(parent_fd, entry.name, stale) if os.path.samestat(st, os.fstat(stale)) else None
                    finally:
                        os.close(stale)
        self.folder = Path(tempfile.mkdtemp(prefix=f".{name}.staging-", dir=parent))
        self._fds.append(folder_fd := _lock(self.folder.name, fcntl.LOCK_EX | fcntl.LOCK_NB, parent_fd, folder=True))
        os.mkdir("tree", dir_fd=folder_fd)
        self._fds.append(tree_fd := os.open("tree", os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW, dir_fd=folder_fd))
        self.tree, self._write_lock = self.folder / "tree", parent / f".{name}.write.lock"
        # the run's own writes go through the open folder (on Linux), never through a name someone may swap
        self._own = own if (own := Path(f"/proc/self/fd/{tree_fd}")).is_dir() else self.tree
        write_lock = _lock(self._write_lock, fcntl.LOCK_EX)  # cooperating writers wait for the copy
        try:
            for rel, st in _walk(self.out) if os.path.isdir(self.out) else ():
                _copy_entry(self.out / rel, self._own / rel, st)
            self._out_at_start = _snapshot(self.out)
            for rel, key in sorted(self._out_at_start.items(), reverse=True):
                os.chmod(self._own / rel, key[1]) if key[0] == "dir" else None
            os.chmod(self._own, stat.S_IMODE(os.stat(self.out).st_mode)) if os.path.isdir(self.out) else None
        finally:
            os.close(write_lock)
        self._tree_at_start = _snapshot(self._own)

    def publish(self) -> None:
        """Under the exclusive write lock: re-sync, exchange ``tree`` and OUT; then remove the old tree."""
        if self._published:
            return
        write_lock, (parent_fd, _, folder_fd, _) = _lock(self._write_lock, fcntl.LOCK_EX), self._fds
        with _signals_deferred():  # delivered when publish returns, never between re-sync and exchange
            try:
                if problem := out_problem(self.out):
                    raise PublishError(problem, 1)
                self._resync()
                if existed := os.path.lexists(self.out):
                    exchange("tree", self.out.name, folder_fd, parent_fd)
                else:
                    os.rename("tree", self.out.name, src_dir_fd=folder_fd, dst_dir_fd=parent_fd)
                self._published = True
            except OSError as exc:
                raise PublishError(f"cannot publish {self.tree} as {self.out}: {exc.strerror or exc}", 1) from exc
            finally:
                os.close(write_lock)
            with contextlib.suppress(OSError):
                shutil.rmtree("tree", dir_fd=folder_fd) if existed else None

    def _resync(self) -> None:
        """Copy into ``tree`` what others changed in OUT since the copy; changed by both: PublishError."""
        then, now, mine_then, mine = self._out_at_start, _snapshot(self.out), self._tree_at_start, _snapshot(self._own)
        theirs = sorted(p for p in then.keys() | now.keys() if then.get(p) != now.get(p))
        ours = {p for p in mine_then.keys() | mine.keys() if mine_then.get(p) != mine.get(p)}
        below_ours = {str(parent) for p in ours for parent in Path(p).parents}
        kind = lambda snap, p: snap.get(p, ("none",))[0]  # noqa: E731
        if conflicts := [p for p in theirs if now.get(p) != mine.get(p) and (
                (p in ours and not kind(now, p) == kind(mine, p) == "dir") or (p in below_ours and kind(now, p) != "dir"))]:
            raise PublishError(f"{self.out / conflicts[0]} was changed both by this run and by another writer "
                               f"while it ran ({len(conflicts)} path(s)); {self.out} is unchanged", 1)
        for rel in theirs:
            if kind(mine, rel) not in ("none", kind(now, rel) if kind(now, rel) == "dir" else "-"):
                shutil.rmtree(self._own / rel) if kind(mine, rel) == "dir" else os.unlink(self._own / rel)
            if kind(now, rel) != "none" and not os.path.isdir(self._own / rel):
                _copy_entry(self.out / rel, self._own / rel, os.lstat(self.out / rel))
        for rel in reversed(theirs):
            os.chmod(self._own / rel, now[rel][1]) if kind(now, rel) == "dir" else None

    def __exit__(self, *exc: object) -> None:
        """Remove the staging folder (whatever it holds), release the locks; OUT is never touched."""
        try:
            with contextlib.suppress(OSError):
                _remove(self._fds[0], self.folder.name, self._fds[2]) if len(self._fds) > 2 else None
        finally:
            while self._fds:
                os.close(self._fds.pop())
