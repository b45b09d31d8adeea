"""Progress of one or several co-simulation runs: ``rich.progress`` on a terminal, a few plain lines in a log.

A run reports ``(k, n)``: k of n communication steps done. :class:`Progress` shows every named run:

- **terminal** (``stream.isatty()``): a :class:`rich.progress.Progress` display, one bar per run, redrawn
  in place and left on screen at :meth:`Progress.close`;
- **anything else** (a CI log, ``| tee``, a file): plain lines, one when the runs start, one each time
  the overall progress crosses a multiple of `plain_every` percent, one at the end (about six lines,
  no carriage return, no escape sequence); ``plain_every=None`` prints nothing.

Why not rich (or tqdm) for the log too: both redraw a line (tqdm writes carriage returns into a file,
rich's live display writes nothing until it stops), so a long study in CI would show no sign of life
for minutes; the milestone lines are the few lines of this module that neither library does.

Worker processes report through a queue (``multiprocessing`` queues pickle tuples)::

    progress = Progress(["inner", "drc_a"])
    progress.listen(queue)                      # parent: a thread drains the queue
    ...  in each worker: master.run(progress=reporter(queue, "drc_a"))
    progress.close()                            # parent: drain, final state

One run in this process: ``master.run(progress=progress.callback(name))``.
"""

from __future__ import annotations

import queue as queue_module
import sys
import threading
import time
from collections.abc import Callable, Iterable
from typing import TextIO

__all__ = ["Progress", "Reporter", "reporter"]


def reporter(queue, name: str) -> Callable[[int, int], None]:
    """A ``progress(k, n)`` callback for a worker: puts ``(name, k, n)`` on `queue`.

    Only when the whole percent changes or the run ends (a 4000-step run puts about 100
    tuples, not 4000), so the queue stays cheap whatever the master's reporting period.
    """
    last = [-1]

    def report(k: int, n: int) -> None:
        percent = int(100 * k / n) if n > 0 else 100
        if percent != last[0] or k >= n:
            last[0] = percent
            queue.put((name, int(k), int(n)))

    return report


class Progress:
    """Progress of the runs `names` on `stream` (standard error by default).

    Parameters
    ----------
    names : iterable of str
        The runs, in display order. An update for another name adds it.
    stream : text stream, optional
        Where to write; ``sys.stderr`` when omitted.
    tty : bool, optional
        Force the terminal (True) or the plain-line (False) form; default ``stream.isatty()``.
    plain_every : int or None
        Plain form: a line each time the overall progress (mean over the runs) crosses a
        multiple of this many percent [%]; None: no output in either form.
    min_interval : float
        Terminal form: least time between redraws [s].
    """

    def __init__(self, names: Iterable[str], stream: TextIO | None = None, tty: bool | None = None,
                 plain_every: int | None = 25, min_interval: float = 0.1):
        self.stream = stream if stream is not None else sys.stderr
        self._state: dict[str, tuple[int, int] | None] = {str(n): None for n in names}
        self._failed: set[str] = set()
        isatty = getattr(self.stream, "isatty", None)
        self.tty = (bool(isatty()) if callable(isatty) else False) if tty is None else bool(tty)
        if plain_every is not None and not 0 < plain_every <= 100:
            raise ValueError(f"plain_every = {plain_every!r}: must be in (0, 100] percent, or None")
        self.plain_every = plain_every
        self._lock = threading.Lock()
        self._t0 = time.monotonic()
        self._milestone = -1     # last plain milestone printed (index of plain_every steps)
        self._dirty = False
        self._closed = False
        self._listener: threading.Thread | None = None
        self._stop = threading.Event()
        self._rich = None
        self._tasks: dict[str, int] = {}
        if self.tty and plain_every is not None:
            from rich.console import Console
            from rich.progress import BarColumn, Progress as RichProgress, TaskProgressColumn, TextColumn, \
                TimeElapsedColumn

            console = Console(file=self.stream, force_terminal=True)
            self._rich = RichProgress(TextColumn("{task.description}"), BarColumn(), TaskProgressColumn(),
                                      TextColumn("{task.fields[status]}"), TimeElapsedColumn(), console=console,
                                      refresh_per_second=max(1.0, 1.0 / max(min_interval, 1e-3)), transient=False)
            for name in self._state:
                self._task(name)
            self._rich.start()

    def _task(self, name: str) -> int:
        if name not in self._tasks:
            self._tasks[name] = self._rich.add_task(name, total=None, status="queued")
        return self._tasks[name]

    # -- reporting --------------------------------------------------------------------------

    def update(self, name: str, k: int, n: int) -> None:
        """Run `name` has done `k` of `n` steps."""
        name = str(name)
        with self._lock:
            if self._closed:
                return
            state = (int(k), int(n))
            if self._state.get(name) == state:  # a repeated report (the master's final one) adds nothing
                return
            self._state[name] = state
            self._dirty = True
            if self._rich is not None:
                self._rich.update(self._task(name), completed=state[0], total=max(state[1], 1), status="")
            elif not self.tty:
                self._plain_milestone()

    def fail(self, name: str) -> None:
        """Mark run `name` as stopped early: it shows "failed" and counts as finished."""
        name = str(name)
        with self._lock:
            self._failed.add(name)
            self._state.setdefault(name, None)
            self._dirty = True
            if self._rich is not None:
                self._rich.update(self._task(name), status="failed")

    def callback(self, name: str) -> Callable[[int, int], None]:
        """``progress(k, n)`` for a run in this process, as ``Master.run`` takes it."""
        return lambda k, n: self.update(name, k, n)

    def listen(self, queue) -> None:
        """Drain ``(name, k, n)`` tuples from `queue` in a daemon thread until :meth:`close`."""
        if self._listener is not None:
            raise RuntimeError("Progress.listen: already listening to a queue")

        def drain() -> None:
            while True:
                try:
                    name, k, n = queue.get(timeout=0.05)
                except queue_module.Empty:
                    if self._stop.is_set():
                        return
                    continue
                except (EOFError, OSError, ValueError):  # the queue was closed under us
                    return
                self.update(name, k, n)

        self._listener = threading.Thread(target=drain, name="progress", daemon=True)
        self._listener.start()

    def close(self) -> None:
        """Drain the queue (if listening), write the final state. Idempotent."""
        if self._listener is not None:
            self._stop.set()
            self._listener.join(timeout=5)
            self._listener = None
        with self._lock:
            if self._closed:
                return
            self._closed = True
            if self._rich is not None:
                self._rich.stop()
            elif not self.tty and self.plain_every is not None and self._dirty:
                self._write(self.line(plain=True) + "\n")

    def __enter__(self) -> Progress:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    # -- text -------------------------------------------------------------------------------

    def fraction(self) -> float:
        """Overall progress in [0, 1]: the mean over the runs (a failed run counts as done)."""
        if not self._state:
            return 0.0
        parts = [1.0 if name in self._failed else (0.0 if s is None else min(1.0, s[0] / s[1]) if s[1] > 0 else 1.0)
                 for name, s in self._state.items()]
        return sum(parts) / len(parts)

    def _status(self, name: str) -> str:
        s = self._state[name]
        if name in self._failed:
            return "failed"
        if s is None:
            return "queued"
        k, n = s
        return f"{100.0 * k / n:.0f} %" if n > 0 else "done"

    def line(self, plain: bool = False) -> str:
        """The state of every run as one line (``plain``: with the elapsed time in front)."""
        names = list(self._state)
        if len(names) == 1:
            (name,) = names
            s = self._state[name]
            text = f"{name}: {self._status(name)}" if s is None else f"{name}: step {s[0]}/{s[1]} ({self._status(name)})"
        else:
            text = "  ".join(f"{n} {self._status(n)}" for n in names)
        return f"[{time.monotonic() - self._t0:6.1f} s] {text}" if plain else text

    def _plain_milestone(self) -> None:
        if self.plain_every is None:
            return
        milestone = int(100.0 * self.fraction() // self.plain_every)
        if milestone > self._milestone:
            self._milestone = milestone
            self._write(self.line(plain=True) + "\n")
            self._dirty = False

    def _write(self, text: str) -> None:
        try:
            self.stream.write(text)
            self.stream.flush()
        except (OSError, ValueError):  # a closed pipe or stream must not stop a run
            pass


class Reporter:
    """What a library call reports through: lines for a person, and the progress of its runs.

    The library functions the ``drc-cosim`` commands call (the paper job, the study, the FMU builds)
    print nothing themselves; they take a reporter. ``Reporter(quiet=True)`` keeps warnings only.

    Parameters
    ----------
    quiet : bool
        No information lines and no progress; warnings still go out.
    stream : text stream, optional
        Where to write (default ``sys.stderr``: standard output stays for the command's result).
    """

    def __init__(self, quiet: bool = False, stream: TextIO | None = None):
        self.quiet = bool(quiet)
        self._stream = stream

    @property
    def stream(self) -> TextIO:
        return self._stream if self._stream is not None else sys.stderr

    def info(self, text: str) -> None:
        """A line of information (``built fmus/X.fmu``); nothing when quiet."""
        if not self.quiet:
            print(text, file=self.stream, flush=True)

    def warning(self, text: str) -> None:
        """A line a person must see, quiet or not."""
        print(f"warning: {text}", file=self.stream, flush=True)

    def progress(self, names: Iterable[str]) -> Progress:
        """A :class:`Progress` for the runs `names` (silent when quiet)."""
        return Progress(names, stream=self.stream, **({"tty": False, "plain_every": None} if self.quiet else {}))
