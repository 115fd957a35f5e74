"""Which torch device a command runs on, and on how many CPU threads."""

from collections.abc import Iterator
from contextlib import contextmanager

import torch

from clasp_cli.errors import ClaspError


def resolve_device(name: str) -> torch.device:
    """'auto' (CUDA when present), 'cpu' or 'cuda'; asking for an absent GPU is a clear error."""
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name not in ("cpu", "cuda"):
        raise ClaspError(f"unknown device {name!r}: choose auto, cpu or cuda")
    if name == "cuda" and not torch.cuda.is_available():
        raise ClaspError("--device cuda asked for, but no CUDA device is available")
    return torch.device(name)


@contextmanager
def threads(n: int) -> Iterator[None]:
    """Run a block on `n` CPU threads (0: torch's default, one per core), then restore the count.

    Small work (fitting the maps, one transplant, one plan) runs on one thread: torch's threads
    spin-wait on tiny operations, and beside another busy process two threads took 7× longer than
    one. Training and the evaluations' large batches keep one thread per core.
    """
    before = torch.get_num_threads()
    if n > 0:
        torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(before)
