"""Where the packaged checkpoints live: installed beside the package, or in the source tree."""

from __future__ import annotations

import os
from pathlib import Path

from clasp_cli.errors import ClaspError


def checkpoint_roots() -> list[Path]:
    """Folders searched for a packaged checkpoint name, in order."""
    here = Path(__file__).resolve().parent
    roots = [here / "checkpoints", here.parent / "checkpoints"]
    if os.environ.get("CLASP_CHECKPOINTS"):
        roots.insert(0, Path(os.environ["CLASP_CHECKPOINTS"]))
    return roots


def resolve_checkpoint(spec: Path | str | None, default: str = "reacher-clasp") -> Path:
    """A checkpoint folder from a path, a packaged name, or the default packaged one."""
    if spec is not None and Path(spec).exists():
        return Path(spec)
    name = str(spec) if spec is not None else default
    for root in checkpoint_roots():
        if (root / name).is_dir():
            return root / name
    if spec is not None:
        raise ClaspError(f"checkpoint not found: {spec}")
    raise ClaspError(f"the packaged checkpoint {default!r} is not installed; pass --checkpoint")
