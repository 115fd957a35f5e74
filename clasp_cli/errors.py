"""The one error type the CLI turns into a single stderr line and exit code 2, the signal that
stopped a training, and the check that numbers read from a file are numbers."""

import math

import numpy as np


class ClaspError(Exception):
    """A bad input or a failed precondition that the user can fix; never a bug."""


class Interrupted(Exception):
    """Training stopped by a signal after saving the step it had reached."""

    def __init__(self, signum: int, step: int, checkpoint: object) -> None:
        super().__init__(f"stopped by signal {signum} at step {step}; saved to {checkpoint}")
        self.signum, self.step, self.checkpoint = signum, step, checkpoint


def checked_numbers(values: object, what: str, lo: float = -math.inf, hi: float = math.inf) -> np.ndarray:
    """Numbers read from a file, as float64: every one finite and within [lo, hi], or one ClaspError
    naming `what` (a silent NaN in a range or a label would pass every comparison)."""
    try:
        a = np.asarray(values, dtype=np.float64)
    except (TypeError, ValueError):
        raise ClaspError(f"{what} must be numbers, got {values!r}") from None
    bad = ~np.isfinite(a) | (a < lo) | (a > hi)
    if bad.any():
        raise ClaspError(f"{what} must be finite numbers in [{lo:g}, {hi:g}], got {a[bad].ravel()[0]:g}")
    return a
