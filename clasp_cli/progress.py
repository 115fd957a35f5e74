"""Progress on stderr: a rich bar on a terminal, a plain line every few percent in a log file."""

from __future__ import annotations

import sys
import time
from collections.abc import Iterator
from contextlib import contextmanager

from rich.console import Console
from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeRemainingColumn


class _Bar:
    def __init__(self, progress: Progress | None, task: int | None) -> None:
        self._progress, self._task = progress, task

    def advance(self, n: float = 1, **fields: object) -> None:
        """Move the bar by n; keyword fields update the text columns."""
        if self._progress is not None:
            self._progress.update(self._task, advance=n, **fields)


class _LogBar(_Bar):
    """Rich draws nothing until the end when stderr is not a terminal: print plain lines instead."""

    def __init__(self, description: str, total: float, unit: str, fields: str, initial: dict) -> None:
        super().__init__(None, None)
        self.description, self.total, self.unit, self.fields = description, total, unit, fields
        self.values = dict(initial)
        self.done, self.t0, self.last_print = 0.0, time.perf_counter(), 0.0

    def advance(self, n: float = 1, **fields: object) -> None:
        self.done += n
        self.values.update(fields)
        now = time.perf_counter()
        if now - self.last_print >= 30 or self.done >= self.total:
            self.last_print = now
            task = type("T", (), {"fields": self.values})
            extra = self.fields.format(task=task) if self.fields else ""
            print(
                f"{self.description} {self.done:.0f}/{self.total:.0f} {self.unit} {now - self.t0:.0f}s {extra}",
                file=sys.stderr,
                flush=True,
            )


@contextmanager
def progress_bar(
    description: str, total: float, unit: str = "", enabled: bool = True, fields: str = "", **initial: object
) -> Iterator[_Bar]:
    """A context manager yielding an object with `advance(n, **fields)`.

    `fields` is a format string over the task's fields (e.g. "loss {task.fields[loss]:.3f}"),
    whose starting values are the keyword arguments.
    """
    if not enabled:
        yield _Bar(None, None)
        return
    if not sys.stderr.isatty():
        yield _LogBar(description, total, unit, fields, initial)
        return
    columns = [TextColumn(description), BarColumn(), MofNCompleteColumn(), TextColumn(unit), TimeRemainingColumn()]
    if fields:
        columns.append(TextColumn(fields))
    with Progress(*columns, console=Console(stderr=True), transient=False) as progress:
        task = progress.add_task(description, total=total, **initial)
        yield _Bar(progress, task)


def progress_iter(items: list, description: str, unit: str = "episodes") -> Iterator:
    """Iterate over a list with a progress bar on stderr."""
    with progress_bar(description, len(items), unit) as bar:
        for item in items:
            yield item
            bar.advance(1)
