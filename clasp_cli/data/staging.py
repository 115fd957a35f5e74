"""Where gen-data builds a dataset: a folder beside `--out` that becomes it only when complete,
a resumable partial render for long ones, a lock that keeps a second gen-data out, and the
processes that render it."""

from __future__ import annotations

import json
import multiprocessing as mp
import os
import shutil
import signal
import sys
import threading
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

from clasp_cli.errors import ClaspError
from clasp_cli.files import atomic_folder, check_unprotected, check_writable

# What marks a folder as gen-data's own, and so replaceable with --overwrite.
SYNTHETIC_MARK = "synthetic.json"


def written_by_gen_data(folder: Path) -> bool:
    """Whether a folder is a dataset that gen-data wrote (a reacher manifest, or the mark of
    synthetic BAIR files): --overwrite replaces nothing else."""
    manifest = folder / "manifest.json"
    try:
        if manifest.is_file() and json.loads(manifest.read_text()).get("format") == "clasp-dataset":
            return True
    except (json.JSONDecodeError, UnicodeDecodeError, OSError):
        return False
    return (folder / SYNTHETIC_MARK).is_file()


@contextmanager
def staged_out(out: Path, overwrite: bool) -> Iterator[Path]:
    """A fresh temporary folder beside `out` to build a dataset in; it becomes `out` when the block
    completes, and is removed if it fails, so `out` is never half-written. A non-empty `out` is
    replaced only with `overwrite`, and only if gen-data wrote it."""
    out = Path(out)
    _check_out(out)
    with folder_lock(out):
        _check_replaceable(out, overwrite)
        with atomic_folder(out) as tmp:
            yield tmp


def _check_out(out: Path) -> None:
    """A dataset folder that may be made: not a file or link, outside the package, its parent
    made and writable."""
    if out.is_symlink() or (out.exists() and not out.is_dir()):
        raise ClaspError(f"--out {out} exists and is not a folder")
    check_unprotected(out, "--out")
    try:
        out.resolve().parent.mkdir(parents=True, exist_ok=True)
    except OSError as e:
        raise ClaspError(f"--out {out}: cannot make its folder ({e.strerror or e})") from None
    check_writable(out.resolve().parent, f"--out {out}")


def _check_replaceable(out: Path, overwrite: bool) -> None:
    if out.is_dir() and any(out.iterdir()):
        if not overwrite:
            raise ClaspError(f"--out {out} is not empty (pass --force to replace it)")
        if not written_by_gen_data(out):
            raise ClaspError(f"--out {out} holds files gen-data did not write: --force replaces only a dataset")


PROGRESS = "progress.json"  # in a partial render: its settings and the chunks finished


@contextmanager
def partial_out(out: Path, overwrite: bool, key: dict) -> Iterator[tuple[Path, set]]:
    """`staged_out` for a long render that an interrupt must not lose: the folder is built in
    `.OUT.partial` beside `out`, which an interrupt leaves in place with the chunks it finished;
    the same call (same `key`: the settings) later goes on in it. Yields (folder, finished
    chunks) and, on success, puts the folder at `out`. A partial of other settings (clasp's own
    leftover) is removed, and said."""
    out = Path(out)
    _check_out(out)
    partial = out.with_name(f".{out.name}.partial")
    with folder_lock(out):
        _check_replaceable(out, overwrite)
        done: set = set()
        if partial.is_dir():
            try:
                doc = json.loads((partial / PROGRESS).read_text())
            except (OSError, ValueError):
                doc = {}
            if doc.get("key") == key:
                done = {tuple(c) for c in doc["done"]}
            else:
                print(f"clasp: removing {partial}: a partial render of other settings", file=sys.stderr)
                shutil.rmtree(partial)
        partial.mkdir(exist_ok=True)
        mark_done(partial, key, done)
        yield partial, done
        (partial / PROGRESS).unlink()
        if out.exists():
            old = out.with_name(f".{out.name}.old{os.getpid()}")
            os.replace(out, old)
            os.replace(partial, out)  # a kill between these two renames is undone by recover_folder
            shutil.rmtree(old)
        else:
            os.replace(partial, out)


def mark_done(partial: Path, key: dict, done: set) -> None:
    """Record the finished chunks of a partial render (atomically: a kill leaves the last record)."""
    tmp = partial / f".{PROGRESS}.tmp"
    tmp.write_text(json.dumps({"key": key, "done": sorted(done)}))
    os.replace(tmp, partial / PROGRESS)


@contextmanager
def term_as_interrupt() -> Iterator[None]:
    """SIGTERM as Ctrl-C while a render runs, so that what it finished is kept either way."""

    def handle(_signum: int, _frame: object) -> None:
        raise KeyboardInterrupt

    main = threading.current_thread() is threading.main_thread()
    old = signal.signal(signal.SIGTERM, handle) if main else None
    try:
        yield
    finally:
        if main:
            signal.signal(signal.SIGTERM, old)


@contextmanager
def folder_lock(out: Path) -> Iterator[None]:
    """Hold `.OUT.lock` beside `out` while a dataset is made into it: a second gen-data into the same
    folder is refused while the first runs (so that no JSON describes data another run replaced).
    A lock whose process is gone is taken over."""
    lock = out.with_name(f".{out.name}.lock")
    for _ in range(2):
        try:
            fd = os.open(lock, os.O_CREAT | os.O_EXCL | os.O_WRONLY, 0o644)
            break
        except FileExistsError:
            try:
                pid = int(lock.read_text().strip() or 0)
            except (OSError, ValueError):
                pid = 0
            if pid and _alive(pid):
                raise ClaspError(f"--out {out} is being written by another gen-data (process {pid})") from None
            lock.unlink(missing_ok=True)  # its process is gone
    else:
        raise ClaspError(f"--out {out}: could not take its lock {lock}")
    try:
        os.write(fd, str(os.getpid()).encode())
        os.close(fd)
        yield
    finally:
        lock.unlink(missing_ok=True)


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def render_pool(
    workers: int, preload: str, initializer: Callable[..., None] | None = None, initargs: tuple = ()
) -> mp.pool.Pool:
    """A pool of fresh render processes that run functions of the module `preload`. Never forked
    from this one: after torch has started its threads (`clasp train` renders its default
    dataset), or where a GL context is open, a forked child can wait forever on a lock a thread
    held at the fork (a test run hung so). The fork server, which imports `preload` once and runs
    nothing, forks them; where there is none, they are spawned."""
    if "forkserver" not in mp.get_all_start_methods():
        return mp.get_context("spawn").Pool(workers, initializer, initargs)
    ctx = mp.get_context("forkserver")
    ctx.set_forkserver_preload([preload])  # the first pool's server serves later ones as it is
    return ctx.Pool(workers, initializer, initargs)
