"""The terminal side of long runs: a progress bar and a gentle Ctrl-C. A leaf: imports nothing of the package.

Examples
--------
>>> bar = ProgressBar(10, "periods")
>>> bar.show(5); bar.close()        # draws only on a terminal, after 2 s
"""

import signal
import sys
import time

__all__ = ["ProgressBar", "CtrlC"]

#: A bar appears only once a run has lasted this long (s): short runs stay quiet.
SHOW_AFTER = 2.0


class ProgressBar:
    """A progress bar on stderr (done/total, elapsed, time to go), drawn only on a terminal.

    Parameters
    ----------
    total : float
        The amount of work, in `unit`.
    unit : str
        What is counted (shown after the numbers).
    """

    def __init__(self, total, unit):
        self.total, self.unit, self.shown = total, unit, False
        self.tty = sys.stderr.isatty()
        self.start = time.perf_counter()

    def show(self, done):
        """Redraw the bar with `done` of the total finished."""
        el = time.perf_counter() - self.start
        if not self.tty or el < SHOW_AFTER or not done > 0:
            return
        f = min(done / self.total, 1.0)
        sys.stderr.write(f"\r[{'#' * int(30 * f):<30}] {done:g}/{self.total:g} {self.unit}, {el:6.1f} s, "
                         f"{el / f * (1 - f):6.1f} s to go")
        sys.stderr.flush()
        self.shown = True

    def close(self):
        """End the bar's line if one was drawn."""
        if self.shown:
            sys.stderr.write("\n")
            sys.stderr.flush()


class CtrlC:
    """While active (a ``with`` block), a first Ctrl-C only sets ``pressed``; a second one interrupts.

    Work done in pieces checks ``pressed`` between them and stops cleanly,
    keeping what it wrote: an interrupt raised inside compiled code would
    instead leave a half-written state (or a SystemError) behind.
    """

    def __enter__(self):
        self.pressed = False
        self._old = signal.signal(signal.SIGINT, self._handler)
        return self

    def _handler(self, signum, frame):
        if self.pressed:
            raise KeyboardInterrupt
        self.pressed = True

    def __exit__(self, *exc):
        signal.signal(signal.SIGINT, self._old)
        return False
