"""Where clasp keeps what it makes unasked, and how it writes: atomically, so that a reader (or a
`kill -9`) never sees half a file or folder.

Everything clasp writes goes through these two helpers: a file is written to a temporary sibling
and renamed onto its name; a folder is built under a temporary name and renamed at the end. A
folder that replaces an older one is swapped in by two renames; `recover_folder` undoes the one
moment between them in which only the old folder, under its aside name, exists.
"""

from __future__ import annotations

import hashlib
import json
import os
import shutil
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path

from clasp_cli.errors import ClaspError


@contextmanager
def atomic_path(path: Path) -> Iterator[Path]:
    """Yield a temporary sibling of `path` (same suffix) and rename it onto `path` on success.

    A failure leaves no file behind: a reader never sees a half-written output.
    """
    path = Path(path)
    tmp = path.with_name(f".{path.stem}.tmp{os.getpid()}{path.suffix}")
    try:
        yield tmp
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def _aside(path: Path) -> list[Path]:
    """Older copies of a folder moved aside by an interrupted swap, newest first."""
    return sorted(path.parent.glob(f".{path.name}.old*"), key=lambda p: p.stat().st_mtime, reverse=True)


def recover_folder(path: Path) -> None:
    """If a swap was cut between its two renames (`path` missing, its old copy aside), put the old
    copy back; leftovers of such swaps beside an existing `path` are removed (clasp wrote them)."""
    path = Path(path)
    aside = _aside(path) if path.parent.is_dir() else []
    if aside and not path.exists():
        os.replace(aside.pop(0), path)
    for old in aside:
        shutil.rmtree(old, ignore_errors=True)


@contextmanager
def atomic_folder(path: Path) -> Iterator[Path]:
    """Yield a fresh temporary folder beside `path`; on success it becomes `path`, replacing an
    existing folder (the caller decides whether that may be replaced). A failure leaves `path`
    as it was and no temporary behind."""
    path = Path(path)
    tmp = path.with_name(f".{path.name}.tmp{os.getpid()}")
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir(parents=True)
    try:
        yield tmp
        if path.exists():
            old = path.with_name(f".{path.name}.old{os.getpid()}")
            if old.exists():  # left by an earlier process of the same id
                shutil.rmtree(old)
            os.replace(path, old)
            os.replace(tmp, path)  # a kill between these two renames is undone by recover_folder
            shutil.rmtree(old)
        else:
            os.replace(tmp, path)
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)


def sha256_file(path: Path, chunk: int = 1 << 24) -> str:
    """Hex SHA-256 of a file, streamed."""
    h = hashlib.sha256()
    with open(path, "rb") as fh:
        while block := fh.read(chunk):
            h.update(block)
    return h.hexdigest()


def free_name(path: Path) -> Path:
    """`path`, or `path-2`, `path-3`, ...: the first that does not exist (nothing is overwritten)."""
    candidate, i = Path(path), 1
    while candidate.exists():
        i += 1
        candidate = Path(path).with_name(f"{Path(path).name}-{i}")
    return candidate


def clasp_home() -> Path:
    """Where clasp keeps what it makes for the user unasked (the default dataset, decoded video
    caches): $CLASP_HOME, else $XDG_CACHE_HOME/clasp, else ~/.cache/clasp."""
    if os.environ.get("CLASP_HOME"):
        return Path(os.environ["CLASP_HOME"])
    return Path(os.environ.get("XDG_CACHE_HOME") or Path.home() / ".cache") / "clasp"


def read_json(path: Path, what: str) -> object:
    """A JSON file's contents, or one ClaspError naming `what` the file was to be."""
    path = Path(path)
    if not path.is_file():
        raise ClaspError(f"{what} not found: {path}")
    try:
        return json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as e:
        raise ClaspError(f"{what} {path} is not valid JSON ({e})") from None
