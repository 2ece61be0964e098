"""What refdem says while it works: its loggers, and the progress bars on stderr.

Library code never prints (outside the command, refdem/cli, and the reports of the
bench studies, refdem/studies; tests/test_progress.py checks the source). It says what
it has to say in three ways:

* **progress and notes** (a bed settling, a sweep's points done, a stale lock taken
  over, a radius left out of a figure) go to the logger of the module that says them,
  ``logging.getLogger(__name__)``: the hierarchy under ``"refdem"`` (``refdem.run.sweep``,
  ``refdem.run.packing``, ``refdem.figures.paper``, ...), at INFO. As a library should,
  refdem attaches no handler but a ``NullHandler``: an application shows them with its
  own logging configuration, or with :func:`log_to_stderr`, which is what the
  ``refdem`` command does (so the lines a user sees on the terminal are the message
  alone, one per line, as before);
* **things a user must act on** are ``warnings.warn`` (a RuntimeWarning naming the
  cause: a bad cache entry, an unwritable cache), shown by Python's warnings machinery;
* **progress bars** (the shaking of a run, the settling of a bed) are drawn on stderr by
  :class:`ProgressBar` when a function is called with ``progress=True``: tqdm's bar
  (rate, time left; clean in a notebook and in a log file) when tqdm is installed
  (``pip install refdem[progress]``), else refdem's own text bar; each bar ends with a
  newline.

Log lines that :class:`StderrHandler` writes while a bar is drawn are written above it
(tqdm.write, or the text bar's line cleared first and drawn again at its next update),
so a note never lands in the middle of a bar.
"""

from __future__ import annotations

import logging
import math
import sys
import time

#: The root of refdem's loggers.
LOGGER_NAME = "refdem"

#: Seconds of wall time between two draws of a bar (its ``every``, by default) on a
#: terminal or in a notebook, where a draw replaces the last one.
REDRAW_EVERY = 1.0
#: ... and when stderr is a file or a pipe (a log), where every draw stays: a 10 min run
#: redrawn each second left 600 copies of its bar on one line of the log, now 20.
LOG_REDRAW_EVERY = 30.0


def _draws_in_place(stream) -> bool:
    """Whether a draw on ``stream`` replaces the last one: a terminal, or a Jupyter
    kernel's stderr (ipykernel's OutStream, which the notebook renders with the \r's)."""
    try:
        if stream.isatty():
            return True
    except (AttributeError, ValueError):   # no isatty, or closed
        return False
    return type(stream).__module__.split(".")[0] == "ipykernel"


def default_every(stream=None) -> float:
    """A bar's seconds between draws on ``stream`` (default sys.stderr): REDRAW_EVERY where
    a draw replaces the last one, else LOG_REDRAW_EVERY."""
    return REDRAW_EVERY if _draws_in_place(sys.stderr if stream is None else stream) \
        else LOG_REDRAW_EVERY

#: The bars being drawn now (at most one in practice), so a log line can step around them.
_open_bars: list["ProgressBar"] = []


def _tqdm():
    """tqdm's class, or None when tqdm is not installed (the text bar is used then)."""
    try:
        # tqdm's own (text) bar, not tqdm.auto's widget: the same on a terminal, in a log
        # file and in a notebook, and no ipywidgets needed
        from tqdm import tqdm
    except ImportError:
        return None
    return tqdm


def write_line(text: str) -> None:
    """Write one line to stderr above the bar being drawn, if any."""
    bars = [b for b in _open_bars if b.visible]
    if bars and bars[-1].tqdm is not None:
        bars[-1].tqdm.write(text, file=sys.stderr)
        return
    for bar in bars:
        bar.clear()
    sys.stderr.write(text + "\n")
    sys.stderr.flush()


class StderrHandler(logging.Handler):
    """A logging handler that writes each record's message, alone, as one line on the
    stderr of the moment (``sys.stderr`` when the record is emitted, so it follows a
    redirection, pytest's capture or a notebook's stream), above any progress bar."""

    def __init__(self, level=logging.NOTSET):
        super().__init__(level)
        self.setFormatter(logging.Formatter("%(message)s"))

    def emit(self, record):
        try:
            write_line(self.format(record))
        except Exception:     # logging's convention: a failing handler never stops the program
            self.handleError(record)


def log_to_stderr(level: int = logging.INFO) -> StderrHandler:
    """Show refdem's messages (the ``"refdem"`` logger and its children) at ``level`` and
    above on stderr, one line each, the message alone; returns the handler (pass it to
    :func:`stop_logging_to_stderr` to undo). Calling it again replaces the earlier handler,
    so lines are never doubled. The ``refdem`` command calls it for every command; in a
    script or a notebook, ``refdem.log_to_stderr()`` shows the progress lines of a sweep or
    a figure (``logging.basicConfig(level=logging.INFO)`` does too, with its own format)."""
    logger = logging.getLogger(LOGGER_NAME)
    previous = logger.level
    for old in [h for h in logger.handlers if isinstance(h, StderrHandler)]:
        previous = getattr(old, "_refdem_previous_level", previous)   # the level before any
        logger.removeHandler(old)
    handler = StderrHandler()
    handler._refdem_previous_level = previous
    logger.addHandler(handler)
    logger.setLevel(level)
    return handler


def stop_logging_to_stderr(handler: StderrHandler) -> None:
    """Undo :func:`log_to_stderr`: remove its handler and restore the logger's level."""
    logger = logging.getLogger(LOGGER_NAME)
    if handler in logger.handlers:
        logger.removeHandler(handler)
        logger.setLevel(getattr(handler, "_refdem_previous_level", logging.NOTSET))


class ProgressBar:
    """A progress bar on stderr over a quantity (here a simulated time, in s) that goes
    from 0 to ``total``; nothing is drawn when ``enabled`` is False.

    tqdm's bar when tqdm is installed and ``use_tqdm`` is not False, otherwise a text bar
    ``LABEL[#####.....]  50.0%  t = 1.500/3.000 s  elapsed 20 s  left 20 s`` redrawn in
    place (``\\r``) at most once per ``every`` seconds (default :func:`default_every`:
    REDRAW_EVERY on a terminal or in a notebook, LOG_REDRAW_EVERY into a log file). ``update(done)`` moves it,
    ``set_total`` changes the end when it is an estimate (a bed's settling),
    ``set_note`` shows a short text after it; ``close()`` draws it a last time and ends
    its line with a newline (also on an error: use it in a ``finally``, or as a context
    manager). ``start`` (a time.perf_counter() value) is when its clock started: the
    rate and the time left are measured from it. ``origin`` is the quantity's value at
    the bar's 0: a run continued from a state at t0 (refdem.studies.stepped starts at
    t0 <= 0) counts its simulated time from t0, ``update(t)`` drawing t - t0.
    """

    def __init__(self, total: float, label: str = "", enabled: bool = True,
                 every: float | None = None, unit: str = "s", use_tqdm: bool | None = None,
                 origin: float = 0.0):
        every = default_every() if every is None else every
        self.total, self.label, self.enabled, self.every = float(total), label, enabled, every
        self.origin = float(origin)
        self.unit = unit
        self.start = time.perf_counter()
        self.last = -math.inf
        self.done = 0.0
        self.note = ""
        self.closed = False
        self._width = 0            # of the text bar's line on screen (0: nothing drawn)
        self._drawn = None         # what the text bar showed last
        cls = _tqdm() if enabled and use_tqdm is not False else None
        self.tqdm = None
        if cls is not None:
            self.tqdm = cls(total=self.total, desc=label.rstrip(": ") or None, unit=unit,
                            unit_scale=False, file=sys.stderr, mininterval=every, leave=True,
                            # tqdm's monitor thread redraws a bar idle for maxinterval (10 s)
                            maxinterval=max(every, 10.0),
                            dynamic_ncols=True,
                            bar_format="{l_bar}{bar}| {n:.3f}/{total:.3f} " + unit
                                       + " [{elapsed}<{remaining}{postfix}]")
        if enabled:
            _open_bars.append(self)

    @property
    def visible(self) -> bool:
        return self.enabled and not self.closed

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()

    def set_total(self, total: float):
        """A new end (an estimate that changed)."""
        self.total = float(total)
        if self.tqdm is not None:
            self.tqdm.total = self.total

    def set_note(self, text: str):
        """A short text shown after the bar (after the rate in tqdm's)."""
        self.note = text

    def _rate(self) -> str:
        """The rate since the clock started, in ms of the quantity (simulated time) per s
        of wall time: tqdm's own would print its inverse, "275 s/s", for a slow run."""
        elapsed = time.perf_counter() - self.start
        if elapsed <= 0 or self.done <= 0:
            return ""
        return f"{1e3 * self.done / elapsed:.3g} m{self.unit}/s"

    def update(self, done: float, force: bool = False):
        """The quantity reached, ``done`` (drawn at most once per ``every`` s unless
        ``force``)."""
        if not self.visible:
            return
        self.done = float(done) - self.origin
        if self.tqdm is not None:   # tqdm draws at most once per ``every`` s itself
            self.tqdm.set_postfix_str(", ".join(x for x in (self._rate(), self.note) if x),
                                      refresh=False)
            self.tqdm.update(min(self.done, self.total) - self.tqdm.n)
            return
        now = time.perf_counter()
        if not force and now - self.last < self.every:
            return
        self.last = now
        self._draw(now)

    def _draw(self, now):
        frac = min(max(self.done / self.total, 0.0), 1.0) if self.total > 0 else 1.0
        elapsed = now - self.start
        left = elapsed * (1 - frac) / frac if frac > 0 else float("nan")
        n = int(30 * frac)
        text = (f"{self.label}[{'#' * n}{'.' * (30 - n)}] {100 * frac:5.1f}%  "
                f"t = {self.done:.3f}/{self.total:.3f} {self.unit}  elapsed {elapsed:.0f} s  "
                f"left {left:.0f} s" + (f"  {self.note}" if self.note else ""))
        self._drawn = (self.done, self.total, self.note)
        pad = " " * max(0, self._width - len(text))
        sys.stderr.write("\r" + text + pad)
        sys.stderr.flush()
        self._width = len(text)

    def clear(self):
        """Wipe the text bar's line (a log line is written there; the bar is drawn again
        at its next update)."""
        if self._width:
            sys.stderr.write("\r" + " " * self._width + "\r")
            sys.stderr.flush()
            self._width = 0
            self.last = -math.inf
            self._drawn = None

    def close(self):
        """Draw the bar a last time and end its line (a newline); idempotent."""
        if not self.visible:
            return
        self.closed = True
        if self in _open_bars:
            _open_bars.remove(self)
        if self.tqdm is not None:
            self.tqdm.set_postfix_str(", ".join(x for x in (self._rate(), self.note) if x),
                                      refresh=False)
            self.tqdm.update(min(self.done, self.total) - self.tqdm.n)
            self.tqdm.close()
            return
        if self._drawn != (self.done, self.total, self.note):   # not twice the same line
            self._draw(time.perf_counter())
        sys.stderr.write("\n")
        sys.stderr.flush()
        self._width = 0
