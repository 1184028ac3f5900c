"""Progress for output that is not a terminal: a plain line on stderr at a steady interval.

A log file or a pipe shows a progress bar only when the work ends (or not at all); a 40-minute
reconfiguration in a log should say how it goes. :class:`ProgressLines` is rich's ``Progress``
(the same ``add_task``/``update``/``advance``) without its live display: a ticker thread prints
every task's state every ``interval_s`` seconds. The CLI picks it when stderr is not a terminal
(``catomnav.console.progress``); benchmarks use it directly.
"""

from __future__ import annotations

import sys
import threading
from dataclasses import dataclass

from rich.console import Console
from rich.progress import Progress, ProgressColumn, Task
from rich.text import Text


@dataclass(frozen=True)
class ProgressConfig:
    """How long commands report progress when stderr is not a terminal (a log file, a pipe)."""

    interval_s: float = 10.0  # seconds between two progress lines

    def __post_init__(self) -> None:
        if not 0.0 < self.interval_s <= 86_400.0:
            raise ValueError(f"the progress interval must be in (0, 86400] seconds, got {self.interval_s}")


def _duration(seconds: float) -> str:
    whole = int(seconds)
    return f"{whole // 3600}:{whole // 60 % 60:02d}:{whole % 60:02d}"


def _fields(task: Task) -> list[str]:
    return [f"{key} {value:,}" if isinstance(value, int) else f"{key} {value}" for key, value in task.fields.items()]


class FieldsColumn(ProgressColumn):
    """A bar's column of the task's fields as in a progress line (``up 12, processes 4``): for tasks whose fields
    change from one phase to the next."""

    def render(self, task: Task) -> Text:
        return Text(", ".join(_fields(task)))


def progress_line(task: Task) -> str:
    """One task's state for a log: done/total (share), its fields, elapsed time and an estimate of the rest."""
    parts = [task.description]
    if task.total:
        parts[0] += f" {task.completed:,.0f}/{task.total:,.0f} ({task.completed / task.total:.0%})"
    elif task.completed:
        parts[0] += f" {task.completed:,.0f}"
    parts += _fields(task)
    elapsed = task.elapsed or 0.0
    parts.append(f"elapsed {_duration(elapsed)}")
    if task.total and 0 < task.completed < task.total:
        recent = task.time_remaining  # at the speed of the last 30 s, when known (right after a resume too)
        left = recent if recent is not None else elapsed * (task.total - task.completed) / task.completed
        parts.append(f"about {_duration(left)} left")
    return ", ".join(parts)


class ProgressLines(Progress):
    """rich's Progress without a live display: every ``interval_s``, one plain line per task on stderr.

    For output that is not a terminal, where a bar would show nothing until the end; a last line
    when the work ends, if any line was printed before.
    """

    def __init__(self, *columns: str | ProgressColumn, interval_s: float, console: Console | None = None) -> None:
        super().__init__(*columns, console=console, disable=True)
        self.interval_s = interval_s
        self.lines = 0
        self._stop = threading.Event()
        self._ticker: threading.Thread | None = None

    def start(self) -> None:
        super().start()
        self._stop.clear()
        self._ticker = threading.Thread(target=self._tick, name="catomnav-progress", daemon=True)
        self._ticker.start()

    def stop(self) -> None:
        self._stop.set()
        if self._ticker is not None:
            self._ticker.join()
            self._ticker = None
            if self.lines:
                self.print_lines()
        super().stop()

    def _tick(self) -> None:
        while not self._stop.wait(self.interval_s):
            self.print_lines()

    def print_lines(self) -> None:
        with self._lock:
            lines = [progress_line(task) for task in self.tasks if task.visible]
        for line in lines:
            print(f"catomnav: progress: {line}", file=sys.stderr, flush=True)
        self.lines += len(lines)
