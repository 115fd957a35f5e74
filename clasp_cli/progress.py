"""A progress bar on stderr (rich, which typer already brings), or nothing when disabled."""

from __future__ import annotations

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


@contextmanager
def progress_bar(
    description: str, total: float, unit: str = "", enabled: bool = True, fields: str = ""
) -> Iterator[_Bar]:
    """A context manager yielding an object with `advance(n, **fields)`.

    `fields` is a format string over the task's fields (e.g. "loss {task.fields[loss]:.3f}").
    """
    if not enabled:
        yield _Bar(None, None)
        return
    columns = [TextColumn(f"{description}"), BarColumn(), MofNCompleteColumn(), TextColumn(unit), TimeRemainingColumn()]
    if fields:
        columns.append(TextColumn(fields))
    with Progress(*columns, console=Console(stderr=True), transient=False) as progress:
        task = progress.add_task(description, total=total)
        yield _Bar(progress, task)
