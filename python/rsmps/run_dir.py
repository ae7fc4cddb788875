"""The run directory as a unit: one run writes into it at a time, and an earlier run in it is
replaced only when asked for.

- `RunDir.claim()` creates the directory and takes an exclusive lock (`flock`) on its lock file
  `.rsmps.lock` for the run's lifetime, before any output is opened; a second run into the
  directory of a running one is refused. The lock file stays (removing it would race a run
  that is taking it); the kernel drops the lock when the process ends, however it ends.
- An earlier run's files (`RUN_FILES`) are left alone unless the run continues it (`restart`)
  or replaces it (`overwrite`). Replacing moves them into `.rsmps-previous/` once the new run's
  set-up succeeded (`set_aside()`), and deletes them once its first chunk is on disk
  (`commit()`); a run that fails before that puts them back (`roll_back()`).
- No output is written through a symbolic link: one standing at an output's name is refused.
- `dir_name(stem)`: the default directory name of a case file's stem, kept inside its parent.
- `room()`: what the run may still write (free disk space, `ulimit -f`); the run loop stops
  with a checkpoint before it runs out, and `write_failure()` names why a write failed.
"""

from __future__ import annotations

import contextlib
import errno
import fcntl
import os
import re
import resource
import shutil
from pathlib import Path

from rsmps.errors import CaseError, RsmpsError

LOCK_NAME = ".rsmps.lock"
PREVIOUS_NAME = ".rsmps-previous"
RUN_FILES = ("results.h5", "probes.csv", "checkpoint.h5", "checkpoint.h5.tmp", "particles.vtkhdf")
"""The files a run writes into its directory."""

_UNSAFE = re.compile(r"[^A-Za-z0-9._+-]")


def dir_name(stem: str) -> str:
    """A directory name for the case file stem `stem`: characters other than letters, digits and
    `._+-` become `_`, leading dots are dropped (`..` must not name the parent), `case` when
    nothing is left."""
    return _UNSAFE.sub("_", stem).lstrip(".") or "case"


def no_link(path: Path) -> None:
    """`RsmpsError` when `path` is a symbolic link (rsmps does not write through one)."""
    if path.is_symlink():
        raise RsmpsError(
            f"{path}: a symbolic link where rsmps writes its output; remove it (links are not "
            "followed)"
        )


def replace_file(path: Path, data: bytes) -> None:
    """Write `data` to `path` through a new file renamed over it: a reader sees the old content
    or the new, and a symbolic link at `path` is replaced, not followed."""
    tmp = path.with_name(path.name + ".tmp")
    tmp.unlink(missing_ok=True)
    fd = os.open(tmp, os.O_WRONLY | os.O_CREAT | os.O_EXCL | os.O_NOFOLLOW | os.O_CLOEXEC, 0o644)
    try:
        with open(fd, "wb") as fh:
            fh.write(data)
        os.replace(tmp, path)
    except BaseException:
        tmp.unlink(missing_ok=True)
        raise


def room(path: Path, largest: int) -> int:
    """Bytes the run may still write into the directory `path`: the free space of its file
    system, and under a file-size limit (`ulimit -f`) what the largest output, `largest` bytes,
    may still grow."""
    st = os.statvfs(path)
    free = st.f_bavail * st.f_frsize
    limit = resource.getrlimit(resource.RLIMIT_FSIZE)[0]
    if limit != resource.RLIM_INFINITY:
        free = min(free, limit - largest)
    return free


_ERRNO = re.compile(r"errno = (\d+)")


def write_failure(e: BaseException) -> str:
    """The reason of a failed write as a few words: the system's text for its errno (h5py
    reports one inside a long message), else the message's first line."""
    code = e.errno if isinstance(e, OSError) and e.errno else None
    if code is None and (m := _ERRNO.search(str(e))):
        code = int(m[1])
    if code is not None and code in errno.errorcode:
        return os.strerror(code)
    return str(e).strip().splitlines()[0] if str(e).strip() else type(e).__name__


class RunDir:
    """The output directory `path` of one run (module docstring)."""

    def __init__(self, path: str | Path, *, restart: bool = False, overwrite: bool = False):
        if str(path).strip() == "":
            raise CaseError('the output directory is "" (empty): name one, e.g. runs/mycase')
        self.path = Path(path)
        self.restart = restart
        self.overwrite = overwrite
        self._lock_fd: int | None = None
        self._previous: Path | None = None

    def __enter__(self) -> RunDir:
        self.claim()
        return self

    def __exit__(self, *exc: object) -> None:
        self.release()

    def claim(self) -> None:
        """Create the directory, lock it, and check what it holds (module docstring)."""
        try:
            self.path.mkdir(parents=True, exist_ok=True)
        except FileExistsError:
            raise RsmpsError(f"{self.path}: exists and is not a directory") from None
        lock = self.path / LOCK_NAME
        flags = os.O_RDWR | os.O_CREAT | os.O_NOFOLLOW | os.O_CLOEXEC
        try:
            fd = os.open(lock, flags, 0o644)
        except OSError as e:
            raise RsmpsError(f"{lock}: cannot open the run's lock file: {e.strerror}") from None
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            owner = os.pread(fd, 32, 0).decode(errors="replace").strip()
            os.close(fd)
            raise RsmpsError(
                f"{self.path}: another rsmps run is writing into this directory"
                + (f" (process {owner})" if owner else "")
                + "; wait for it to end or choose another --out"
            ) from None
        os.ftruncate(fd, 0)
        os.pwrite(fd, f"{os.getpid()}\n".encode(), 0)
        self._lock_fd = fd
        try:
            for name in (*RUN_FILES, PREVIOUS_NAME):
                no_link(self.path / name)
            earlier = [n for n in RUN_FILES if (self.path / n).exists()]
            if earlier and not self.restart and not self.overwrite:
                raise RsmpsError(
                    f"{self.path}: holds an earlier run ({', '.join(earlier)}); pass --overwrite "
                    "to replace it, --restart to continue it, or choose another --out"
                )
        except BaseException:
            self.release()
            raise

    def set_aside(self) -> None:
        """Move an earlier run's files into `.rsmps-previous/` (a replacing run, before it opens
        its outputs)."""
        if self.restart or not self.overwrite:
            return
        earlier = [n for n in RUN_FILES if (self.path / n).exists()]
        previous = self.path / PREVIOUS_NAME
        if previous.exists():  # left by a replacing run that was killed: the run it replaced
            shutil.rmtree(previous)
        if not earlier:
            return
        previous.mkdir()
        for name in earlier:
            os.replace(self.path / name, previous / name)
        self._previous = previous

    def commit(self) -> None:
        """The new run has started cleanly: delete the files it replaces."""
        if self._previous is not None:
            shutil.rmtree(self._previous, ignore_errors=True)
            self._previous = None

    def roll_back(self) -> None:
        """The replacing run failed before `commit()`: delete its files, put the earlier back."""
        previous = self._previous
        if previous is None:
            return
        for name in RUN_FILES:
            with contextlib.suppress(FileNotFoundError):
                (self.path / name).unlink()
        for item in previous.iterdir():
            os.replace(item, self.path / item.name)
        previous.rmdir()
        self._previous = None

    def release(self) -> None:
        """Drop the lock (the lock file stays)."""
        if self._lock_fd is not None:
            os.close(self._lock_fd)
            self._lock_fd = None
