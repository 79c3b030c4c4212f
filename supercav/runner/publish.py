"""Publish a regenerated output folder ``OUT`` by one atomic directory exchange.

:class:`Staging` copies ``OUT`` (links as links) into ``tree`` in a private staging folder beside it;
the caller writes its outputs there; :meth:`~Staging.publish` swaps ``tree`` and ``OUT`` in one
``renameat2(RENAME_EXCHANGE)`` (Linux) or ``renameatx_np(RENAME_SWAP)`` (macOS; elsewhere three renames,
not atomic). Nothing is read back from ``OUT`` or a staging folder: a run killed at any moment leaves
``OUT`` old or new, at worst with a stale staging folder, which a later run removes if it is of its kind
(name, real folder, this uid) and no live run flock-s it. Locks beside ``OUT``: ``.NAME.lock`` (one run
at a time), ``.NAME.write.lock`` (shared by writers, :func:`out_write_lock`; exclusive while a run copies
``OUT``, and while it re-syncs and exchanges)."""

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

__all__ = ["PublishError", "Staging", "exchange", "links_out_of", "out_problem", "out_write_lock", "write_text"]

SIGNALS = (signal.SIGINT, signal.SIGTERM, signal.SIGHUP)  # the caller turns the last two into Ctrl-C
SWAP_CALL = {"linux": "renameat2", "darwin": "renameatx_np"}  # renameat2: glibc >= 2.28
AT_FDCWD = -2 if sys.platform == "darwin" else -100  # <fcntl.h>
LOCK_FLAGS = os.O_RDWR | os.O_CREAT | os.O_NONBLOCK | os.O_NOFOLLOW | os.O_CLOEXEC  # never via a link
FOLDER_FLAGS = os.O_RDONLY | os.O_DIRECTORY | os.O_NOFOLLOW | os.O_CLOEXEC


def write_text(path: Path, text: str) -> None:
    """Write ``path`` (mode 0644) through ``tempfile.mkstemp`` in its folder (O_EXCL, an unpredictable name),
    fsync-ed, then ``os.replace``: a link at ``path`` is replaced, never written through."""
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as handle:
            handle.write(text)
            handle.flush()
            os.fsync(handle.fileno())
        os.chmod(tmp, 0o644)  # mkstemp's 0600 is for the temporary file only
        os.replace(tmp, path)
    finally:
        Path(tmp).unlink(missing_ok=True)


class PublishError(Exception):
    """One line naming the path and what is wrong; ``exit_code`` 2: refused, 1: failed (OUT unchanged)."""

    def __init__(self, message: str, exit_code: int) -> None:
        super().__init__(message)
        self.exit_code = exit_code


def _walk(root: Path) -> Iterator[tuple[str, os.stat_result]]:
    """``("", stat of root)``, then (relative path, lstat) below it, parents first, skipping what vanishes."""
    yield "", os.stat(root)
    stack = [""]
    while stack:
        with contextlib.suppress(FileNotFoundError), os.scandir(root / (folder := stack.pop())) as entries:
            for entry in sorted(entries, key=lambda entry: entry.name):
                with contextlib.suppress(FileNotFoundError):
                    yield (rel := f"{folder}/{entry.name}".lstrip("/")), (st := entry.stat(follow_symlinks=False))
                    stack += [rel] if stat.S_ISDIR(st.st_mode) else []


def snapshot(root: Path) -> dict[str, tuple]:
    """``{relative path: (type, mode, size, mtime) of files, (type, mode) of folders, link target}``."""
    return {} if not os.path.isdir(root) else {rel: ("link", os.readlink(root / rel)) if stat.S_ISLNK(st.st_mode) else
            ("dir", stat.S_IMODE(st.st_mode)) if stat.S_ISDIR(st.st_mode) else
            ("file", stat.S_IMODE(st.st_mode), st.st_size, st.st_mtime_ns) for rel, st in _walk(root)}


def out_problem(out_dir: Path) -> str | None:
    """Why ``out_dir`` cannot be published into (one line naming the path), or None; no side effects."""
    out = Path(os.path.abspath(out_dir))
    if below := next((p for p in out.parents if os.path.lexists(p) and not os.path.isdir(p)), None):
        return f"--out {out}: {below} is a file, not a folder"
    if not os.path.isdir(out.parent) or not os.access(out.parent, os.W_OK | os.X_OK):
        return f"--out {out}: its parent {out.parent} is not a writable folder"
    for lock in (out.parent / f".{out.name}.lock", out.parent / f".{out.name}.write.lock"):  # opened O_NOFOLLOW
        if os.path.lexists(lock) and not stat.S_ISREG((mode := os.lstat(lock).st_mode)):
            kind = "symbolic link" if stat.S_ISLNK(mode) else "folder" if stat.S_ISDIR(mode) else "special file"
            return f"--out {out}: its lock {lock} is a {kind}, not a regular file (remove it; a run creates it)"
    if not os.path.lexists(out):
        return None
    if not stat.S_ISDIR((st := os.lstat(out)).st_mode):
        return f"--out {out} is a {'symbolic link' if stat.S_ISLNK(st.st_mode) else 'file'}, not a folder"
    info = Path("/proc/self/mountinfo")  # the mount points, bind mounts too ("\040" is a space)
    mounts = {os.fsdecode(re.sub(rb"\\([0-7]{3})", lambda m: bytes([int(m[1], 8)]), line.split()[4]))
              for line in (info.read_bytes().splitlines() if info.exists() else [])}
    dev, real = os.stat(out.parent).st_dev, os.path.realpath(out)
    for rel, sub in _walk(out):  # lazily: a folder is checked before it is read
        path, mode = out / rel, sub.st_mode
        if sub.st_dev != dev or os.path.normpath(os.path.join(real, rel)) in mounts:
            return f"--out {out}: {path} is a mount point"
        if not (stat.S_ISDIR(mode) or stat.S_ISREG(mode) or stat.S_ISLNK(mode)):
            return f"--out {out}: {path} is a special file (FIFO, socket or device)"
        need = os.R_OK | (os.W_OK | os.X_OK) * stat.S_ISDIR(mode)  # (what vanished meanwhile is no problem)
        if not stat.S_ISLNK(mode) and not os.access(path, need) and os.path.lexists(path):
            return f"--out {out}: {path} is not {'writable' if stat.S_ISDIR(mode) else 'readable'}"
    return None


def links_out_of(out_dir: Path) -> list[tuple[Path, str]]:
    """The symbolic links below ``out_dir`` that lead out of it, each ``(link, where it leads)``.

    A link is followed to its end (``realpath``: through further links, a dangling one to the
    path it would create); it leads out when that is not inside ``out_dir``'s own real path. An
    absolute link into ``out_dir`` leads out too: from the staging copy it reaches the published
    tree. A link that stays inside is copied as a link and harmless.
    """
    out = Path(os.path.abspath(out_dir))
    if not os.path.isdir(out) or os.path.islink(out):
        return []
    real, found = os.path.realpath(out), []
    for rel, st in _walk(out):
        if stat.S_ISLNK(st.st_mode):
            target = os.readlink(out / rel)
            # as it resolves from the staging copy: a relative target from the copy's folder
            ends = os.path.realpath(os.path.join(real, os.path.dirname(rel), target))
            if os.path.isabs(target) or os.path.commonpath([real, ends]) != real:
                found.append((out / rel, target))
    return found


def exchange(a: Path | str, b: Path | str, fd_a: int = AT_FDCWD, fd_b: int = AT_FDCWD) -> None:
    """Swap folders ``a`` and ``b`` (relative to folder fds ``fd_a``, ``fd_b``), atomically on Linux and macOS."""
    swap = getattr(ctypes.CDLL(None, use_errno=True), SWAP_CALL.get(sys.platform, "-"), None)
    if swap is not None and swap(fd_a, os.fsencode(a), fd_b, os.fsencode(b), 2) == 0:  # RENAME_EXCHANGE, _SWAP
        return
    if swap is not None and (code := ctypes.get_errno()) not in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP):
        raise OSError(code, os.strerror(code), str(a), None, str(b))  # else the filesystem cannot: renames
    parked = os.path.join(os.path.dirname(a), f".{os.path.basename(a)}.exchange-{os.getpid()}")
    os.rename(a, parked, src_dir_fd=fd_a, dst_dir_fd=fd_a)
    os.rename(b, a, src_dir_fd=fd_b, dst_dir_fd=fd_a)  # until the next rename, b does not exist
    os.rename(parked, b, src_dir_fd=fd_a, dst_dir_fd=fd_b)


@contextlib.contextmanager
def out_write_lock(folder: Path) -> Iterator[None]:
    """Hold a shared lock on every exchanged tree that contains ``folder`` while writing into it."""
    with contextlib.ExitStack() as stack:
        for tree in reversed([folder := Path(os.path.abspath(folder)), *folder.parents][:-1]):
            if os.path.isfile(lock := tree.parent / f".{tree.name}.write.lock"):
                fcntl.flock(stack.enter_context(open(os.open(lock, LOCK_FLAGS, 0o644))), fcntl.LOCK_SH)
        yield


def _remove(parent_fd: int, name: str, fd: int) -> None:
    """Remove folder ``name`` of ``parent_fd``, open as ``fd``, through the fd unless locked or not ours."""
    assert shutil.rmtree.avoids_symlink_attacks  # noqa: S101 (the guarantee rests on it)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)  # BlockingIOError: a live run holds it
        if os.fstat(fd).st_uid != os.getuid():
            raise PermissionError(errno.EPERM, "owned by another user", name)
        for entry in os.listdir(fd):
            is_dir = stat.S_ISDIR(os.stat(entry, dir_fd=fd, follow_symlinks=False).st_mode)
            (shutil.rmtree if is_dir else os.unlink)(entry, dir_fd=fd)
        os.rmdir(name, dir_fd=parent_fd)  # fails unless the name still is that (now empty) folder
    finally:
        os.close(fd)


class Staging:
    """The new tree of ``out_dir`` in a private staging folder beside it: ``with Staging(out) as stage:``."""

    def __init__(self, out_dir: Path, *, wait: bool = False) -> None:
        self.out, self.wait, self._fds, self.published = Path(os.path.abspath(out_dir)), wait, [], False
        self.folder = self.tree = self._out_at_start = None  # once entered: the staging folder (0700), its tree

    def __enter__(self) -> "Staging":
        if problem := out_problem(self.out):
            raise PublishError(problem, 2)
        try:
            self._enter(self.out.parent, self.out.name)
            return self
        except BaseException as exc:
            self.__exit__()
            if isinstance(exc, OSError):
                raise PublishError(f"cannot copy {self.out} into {self.folder or self.out.parent}: {exc.strerror or exc}", 1) from exc
            raise

    def _enter(self, parent: Path, name: str) -> None:
        self._fds += [parent_fd := os.open(parent, os.O_RDONLY | os.O_DIRECTORY | os.O_CLOEXEC),
                      run_lock := os.open(parent / f".{name}.lock", LOCK_FLAGS, 0o644)]
        try:
            fcntl.flock(run_lock, fcntl.LOCK_EX | fcntl.LOCK_NB * (not self.wait))
        except BlockingIOError:
            pid = re.sub(r"\D", "", os.pread(run_lock, 24, 0).decode(errors="replace")) or "?"
            raise PublishError(f"another reproduce is writing {self.out} (pid {pid})", 2) from None
        os.pwrite(run_lock, f"{os.getpid():<23}\n".encode(), 0)
        for stale in filter(re.compile(re.escape(f".{name}.staging-") + r"[A-Za-z0-9_]+").fullmatch, os.listdir(parent)):
            with contextlib.suppress(OSError):  # a link, not a folder, locked by a live run, not ours, gone
                _remove(parent_fd, stale, os.open(stale, FOLDER_FLAGS, dir_fd=parent_fd))
        self.folder = Path(tempfile.mkdtemp(prefix=f".{name}.staging-", dir=parent))
        self._fds.append(folder_fd := os.open(self.folder.name, FOLDER_FLAGS, dir_fd=parent_fd))
        fcntl.flock(folder_fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        os.mkdir("tree", dir_fd=folder_fd)
        self._fds.append(tree_fd := os.open("tree", FOLDER_FLAGS, dir_fd=folder_fd))
        self.tree, self._write_lock = self.folder / "tree", parent / f".{name}.write.lock"
        # this run's own writes go through the open folder (on Linux), not through names one may swap
        self._own = own if (own := Path(f"/proc/self/fd/{tree_fd}")).is_dir() else self.tree
        with open(os.open(self._write_lock, LOCK_FLAGS, 0o644)) as write_lock:  # closing it unlocks
            fcntl.flock(write_lock, fcntl.LOCK_EX)  # cooperating writers wait for the copy
            self._out_at_start = self._resync()  # from nothing: the copy

    def publish(self) -> None:
        """Under the exclusive write lock: re-sync, exchange ``tree`` and OUT; then remove the old tree."""
        if self.published:
            return
        fcntl.flock(write_lock := os.open(self._write_lock, LOCK_FLAGS, 0o644), fcntl.LOCK_EX)
        signal.pthread_sigmask(signal.SIG_BLOCK, SIGNALS)  # delivered at the end, never between the steps
        try:
            if problem := out_problem(self.out):
                raise PublishError(problem, 1)
            self._resync()
            if os.path.lexists(self.out):
                exchange("tree", self.out.name, self._fds[2], self._fds[0])
            else:
                os.rename("tree", self.out.name, src_dir_fd=self._fds[2], dst_dir_fd=self._fds[0])
            self.published = True
            with contextlib.suppress(OSError):  # the old tree (none if OUT was new)
                shutil.rmtree("tree", dir_fd=self._fds[2])
        except OSError as exc:
            raise PublishError(f"cannot publish {self.tree} as {self.out}: {exc.strerror or exc}", 1) from exc
        finally:
            os.close(write_lock)
            signal.pthread_sigmask(signal.SIG_UNBLOCK, SIGNALS)

    def _resync(self) -> dict[str, tuple]:
        """Copy into ``tree`` what others changed in OUT (all of it at first); returns OUT's snapshot."""
        then, now, mine = self._out_at_start or {}, snapshot(self.out), snapshot(self._own)
        theirs = sorted(p for p in then.keys() | now.keys() if then.get(p) != now.get(p))
        ours = {p for p in then.keys() | mine.keys() if then.get(p) != mine.get(p)}  # tree began as OUT
        below_ours = {str(parent) for p in ours for parent in Path(p).parents}
        kind = lambda snap, rel: snap.get(rel, ("none",))[0]  # noqa: E731
        if conflicts := [p for p in theirs if now.get(p) != mine.get(p) and (
                (p in ours and not kind(now, p) == kind(mine, p) == "dir") or (p in below_ours and kind(now, p) != "dir"))]:
            raise PublishError(f"{self.out / conflicts[0]} was changed both by this run and by another writer "
                               f"while it ran ({len(conflicts)} path(s)); {self.out} is unchanged", 1)
        for rel in theirs:
            if os.path.lexists(self._own / rel) and not kind(mine, rel) == kind(now, rel) == "dir":
                (shutil.rmtree if kind(mine, rel) == "dir" else os.unlink)(self._own / rel)
            if kind(now, rel) == "dir" and kind(mine, rel) != "dir":
                os.mkdir(self._own / rel, 0o700)  # its mode once its entries are in
            elif kind(now, rel) not in ("none", "dir"):  # a link as a link; a FIFO: SpecialFileError
                shutil.copy2(self.out / rel, self._own / rel, follow_symlinks=False)
        for rel in reversed(theirs):
            os.chmod(self._own / rel, now[rel][1]) if kind(now, rel) == "dir" else None
        return now

    def __exit__(self, *exc: object) -> None:
        """Remove the staging folder (whatever it holds), release the locks; OUT is never touched."""
        with contextlib.suppress(OSError):
            _remove(self._fds[0], self.folder.name, self._fds.pop(2)) if len(self._fds) > 2 else None
        while self._fds:
            os.close(self._fds.pop())
