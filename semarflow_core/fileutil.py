"""Safe file output: atomic writes and the output-path guard every command uses.

Rules (docs/data_safety.md): an output is never an input, never contains one and never
lies inside one; two outputs of one command are never the same path; `--force` replaces
only what the command itself writes (`check_replaceable`); partial outputs of killed runs
are removed by the next run of the same output (`exclusive_output`).
"""

from __future__ import annotations

import contextlib
import errno
import glob
import os
import re
import shutil
import tempfile
from collections.abc import Callable, Iterable, Iterator
from pathlib import Path

from semarflow_core.errors import InputError

PathLike = str | os.PathLike[str]
# torch.save reports a failed write (full disk) as a RuntimeError from its zip writer
_TORCH_WRITE_FAILED = re.compile(r"inline_container\.cc|PytorchStreamWriter failed writing")


def _target_error(exc: OSError, target: Path) -> OSError:
    """`exc` re-raised under the target's name (not the hidden temporary's)."""
    why = exc.strerror or str(exc)
    return OSError(exc.errno if exc.errno is not None else errno.EIO,
                   f"cannot write ({why})", str(target))


@contextlib.contextmanager
def atomic_write(path: PathLike) -> Iterator[Path]:
    """Yield a temporary path next to `path`; rename it to `path` if the block succeeds.

    The temporary file keeps the target's suffix (so format-by-extension writers such
    as OpenCV still work). On any exception the temporary file is removed and the
    target is left untouched, so a half-written file is never presented as complete.
    OS errors (unwritable directory, full disk) name `path`, not the temporary file.
    """
    target = Path(path)
    if target.is_dir():
        raise InputError(f"{target}: is a directory (give a file name)")
    try:
        target.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp_name = tempfile.mkstemp(
            prefix=f".{target.stem}.", suffix=f".tmp{target.suffix}", dir=target.parent
        )
    except OSError as exc:
        raise _target_error(exc, target) from None
    os.close(fd)
    tmp = Path(tmp_name)
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the file normal permissions
    try:
        yield tmp
        os.replace(tmp, target)
    except BaseException as exc:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
        if isinstance(exc, OSError) and exc.filename in (None, tmp_name, str(tmp)):
            raise _target_error(exc, target) from None
        if isinstance(exc, RuntimeError) and _TORCH_WRITE_FAILED.search(str(exc)):
            raise _target_error(OSError(errno.EIO, "write failed: disk full?"), target) from None
        raise


def _real(path: PathLike) -> Path:
    return Path(os.path.realpath(os.path.expanduser(os.fspath(path))))


def _same(a: Path, b: Path) -> bool:
    if a == b:
        return True
    try:
        return os.path.samefile(a, b)  # hard links, bind mounts
    except OSError:
        return False


def check_outputs(inputs: Iterable[PathLike | None], outputs: Iterable[PathLike | None],
                  kind: str = "file", error: type[Exception] = InputError) -> None:
    """Refuse (InputError) outputs that would destroy an input or another output.

    An output must not be an input, contain an input (a directory output may be
    replaced as a whole) or lie inside an input directory, and no two outputs may be the
    same path or nest. `kind` is what the outputs are: "file" (an existing directory
    there is refused) or "dir" (an existing file there is refused). `None` entries are
    skipped, so optional arguments can be passed as they are. `error` is the exception
    type raised (a `SemarflowError`; the command line prints it as one line).
    """
    ins = [(Path(p), _real(p)) for p in inputs if p is not None]
    outs = [(Path(p), _real(p)) for p in outputs if p is not None]
    for shown, out in outs:
        for ishown, inp in ins:
            if _same(out, inp):
                raise error(f"{shown}: output is the input {ishown}; refusing to "
                                 "overwrite it (choose another output path)")
            if inp.is_relative_to(out):
                raise error(f"{shown}: output contains the input {ishown}; refusing "
                                 "(choose an output outside the inputs)")
            if out.is_relative_to(inp):
                raise error(f"{shown}: output lies inside the input {ishown}; refusing "
                                 "(choose an output outside the inputs)")
        if kind == "file" and out.is_dir():
            raise error(f"{shown}: is a directory (give a file name)")
        if kind == "dir" and out.exists() and not out.is_dir():
            raise error(f"{shown}: exists and is not a directory")
    for i, (shown, out) in enumerate(outs):
        for oshown, other in outs[i + 1:]:
            if _same(out, other):
                raise error(f"{oshown}: the same path is given for two outputs "
                                 f"({shown}); give each output its own path")
            if out.is_relative_to(other) or other.is_relative_to(out):
                raise error(f"{oshown} and {shown}: one output lies inside the other; "
                                 "give them separate paths")


def check_distinct(paths: Iterable[PathLike], what: str = "input",
                   error: type[Exception] = InputError) -> None:
    """Refuse the same input given twice: the same path, the same file under two names
    (symlink, hard link: compared by device and inode), or one inside the other."""
    seen: list[tuple[Path, Path, tuple[int, int] | None]] = []
    for p in paths:
        real = _real(p)
        try:
            st = os.stat(real)
            ident: tuple[int, int] | None = (st.st_dev, st.st_ino)
        except OSError:
            ident = None
        for shown, other, other_id in seen:
            if real == other or (ident is not None and ident == other_id):
                raise error(f"{p}: the same {what} as {shown}, given twice; give each "
                            f"{what} once")
            if real.is_relative_to(other) or other.is_relative_to(real):
                raise error(f"{p} and {shown}: one {what} lies inside the other; give each "
                            f"{what} once")
        seen.append((Path(p), real, ident))


def check_writable(paths: Iterable[PathLike | None]) -> None:
    """Fail now, before the expensive work, if an output file cannot be created.

    Creates (and removes) a temporary file in the nearest existing directory above each
    path; creates no directories. Raises OSError naming the path (one line on the
    command line)."""
    for p in paths:
        if p is None:
            continue
        target = Path(p)
        parent = target.parent
        while not parent.exists() and parent != parent.parent:
            parent = parent.parent
        try:
            fd, probe = tempfile.mkstemp(prefix=f".{target.stem}.", suffix=".probe",
                                         dir=parent)
        except OSError as exc:
            raise _target_error(exc, target) from None
        os.close(fd)
        os.unlink(probe)


def check_replaceable(path: PathLike, force: bool, is_ours: Callable[[Path], bool],
                      what: str, error: type[Exception] = InputError) -> bool:
    """May the existing output `path` be replaced? False if it does not exist.

    Refuses without `force`, and refuses even with `force` unless `is_ours(path)` says
    it is a `what` that this command writes (never someone else's file or folder)."""
    p = Path(path)
    if not p.exists() and not p.is_symlink():
        return False
    if not force:
        raise error(f"{p}: output exists already (remove it or pass --force)")
    if not is_ours(p):
        raise error(f"{p}: exists and is not {what}; refusing to replace it even "
                         "with --force")
    return True


def refuse_existing(paths: Iterable[PathLike | None], force: bool,
                    error: type[Exception] = InputError) -> None:
    """Refuse file outputs that exist already, unless `force` (then the named file, and
    only it, is replaced). A directory there is refused even with `force`."""
    for p in paths:
        if p is None:
            continue
        path = Path(p)
        if path.is_dir():
            raise error(f"{path}: is a directory (give a file name)")
        if (path.exists() or path.is_symlink()) and not force:
            raise error(f"{path}: output exists already (remove it or pass --force)")


def staging_dir(target: PathLike) -> Path:
    """A hidden `.NAME.partial-*` sibling of `target` to build a folder in before
    `replace_dir`; it gets a normal folder's permissions (mkdtemp makes 0700, which would
    leave a finished dataset unreadable for the rest of a team)."""
    target = Path(target)
    staged = Path(tempfile.mkdtemp(prefix=f".{target.name}.partial-", dir=target.parent))
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(staged, 0o777 & ~umask)
    return staged


def replace_dir(target: PathLike, staged: PathLike, own: Iterable[str] = ()) -> list[str]:
    """Move the finished folder `staged` to `target`, keeping what the command did not write.

    Entries of an existing `target` named in `own` or present in `staged` (the command's
    own names) are replaced; every other entry (a user's notes put into an output folder)
    is moved into the new folder unchanged. Returns the names kept, sorted. The old
    folder is first renamed to a hidden `.NAME.replaced-*` sibling (never removed as a
    stale partial output), so a kill at any moment loses nothing of the user's. A symlink
    at `target` is replaced by the new folder; the folder it points to is not touched.
    """
    dst, src = Path(target), Path(staged)
    if dst.is_symlink():  # the link is replaced; the folder it points to is left alone
        dst.unlink()
    if not dst.exists():
        os.replace(src, dst)
        return []
    ours = set(own) | {p.name for p in src.iterdir()}
    kept = sorted(p.name for p in dst.iterdir() if p.name not in ours)
    old = Path(tempfile.mkdtemp(prefix=f".{dst.name}.replaced-", dir=dst.parent))
    os.replace(dst, old / "d")
    os.replace(src, dst)
    for name in kept:
        os.replace(old / "d" / name, dst / name)
    shutil.rmtree(old, ignore_errors=True)
    return kept


def report_kept(target: PathLike, kept: list[str]) -> None:
    """One stderr line naming what `--force` left in place (`replace_dir`)."""
    import sys

    if kept:
        shown = ", ".join(kept[:5]) + (f", ... ({len(kept)} in all)" if len(kept) > 5 else "")
        with contextlib.suppress(OSError):
            print(f"{target}: replaced the output; kept {len(kept)} "
                  f"entr{'y' if len(kept) == 1 else 'ies'} it did not write: {shown}",
                  file=sys.stderr, flush=True)


class LockHeld(Exception):
    """`acquire_lock_file`: another process holds the lock; `holder` is what it wrote there."""

    def __init__(self, holder: str) -> None:
        super().__init__(holder)
        self.holder = holder


def acquire_lock_file(lock: Path) -> int:
    """An exclusive, non-blocking flock on the file `lock` (created if missing): its fd,
    for `release_lock_file`. Raises LockHeld when another process holds it, OSError when
    it cannot be created. A lock file unlinked by its previous holder while we opened it
    is opened again, so two processes never both hold it."""
    import fcntl

    while True:
        fd = os.open(lock, os.O_RDWR | os.O_CREAT, 0o644)
        try:
            fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
        except BlockingIOError:
            holder = os.read(fd, 32).decode(errors="replace").strip()
            os.close(fd)
            raise LockHeld(holder) from None
        try:
            if os.stat(lock).st_ino == os.fstat(fd).st_ino:
                break
        except FileNotFoundError:
            pass
        os.close(fd)
    return fd


def release_lock_file(lock: Path, fd: int) -> None:
    """Remove the lock file and drop the lock taken by `acquire_lock_file`."""
    with contextlib.suppress(OSError):
        lock.unlink()
    os.close(fd)


@contextlib.contextmanager
def exclusive_output(target: PathLike) -> Iterator[None]:
    """Hold a lock for writing `target` and remove partial outputs of killed runs.

    Writers stage `target` in hidden `.NAME.partial-*` siblings; a run killed by SIGKILL
    cannot remove its own. While this lock (an flock on `.NAME.lock` beside the target)
    is held no other semarflow command is writing `target`, so any such sibling is stale
    and removed. A second command writing the same output meanwhile is refused.
    """

    t = Path(target)
    parent = t.parent
    try:
        parent.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise _target_error(exc, t) from None
    lock = parent / f".{t.name}.lock"
    try:
        fd = acquire_lock_file(lock)
    except LockHeld:
        raise InputError(f"{t}: another semarflow command is writing this output "
                         "right now") from None
    except OSError as exc:
        raise _target_error(exc, t) from None
    try:
        for stale in glob.glob(os.path.join(glob.escape(str(parent)),
                                            f".{glob.escape(t.name)}.partial-*")):
            shutil.rmtree(stale, ignore_errors=True)
        yield
    finally:
        release_lock_file(lock, fd)
