"""The one error type the CLI turns into a single stderr line and exit code 2."""


class ClaspError(Exception):
    """A bad input or a failed precondition that the user can fix; never a bug."""


class Interrupted(Exception):
    """Training stopped by a signal after saving the step it had reached."""

    def __init__(self, signum: int, step: int, checkpoint: object) -> None:
        super().__init__(f"stopped by signal {signum} at step {step}; saved to {checkpoint}")
        self.signum, self.step, self.checkpoint = signum, step, checkpoint
