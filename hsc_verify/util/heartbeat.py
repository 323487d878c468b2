"""A progress line every few seconds while a long step runs, and the step's wall time.

``with Heartbeat("evaluate") as hb: ...`` prints ``reproduce: evaluate running,
20 s`` on stderr every ``every`` seconds (default :data:`HEARTBEAT_S`) from a
daemon thread until the block ends, then ``hb.seconds`` is the block's wall time.
A step that prints its own progress bar on a terminal needs no heartbeat; a
run whose stderr is a file or a pipe (a CI log, ``nohup``) otherwise shows
nothing for minutes, which a reader cannot tell from a hang.
"""

from __future__ import annotations

import sys
import threading
import time
from types import TracebackType
from typing import TextIO

__all__ = ["HEARTBEAT_S", "Heartbeat"]

#: Seconds between two progress lines.
HEARTBEAT_S = 10.0


class Heartbeat:
    """Print ``{prefix}: {step} running, N s`` every ``every`` s while the block runs.

    Parameters
    ----------
    step
        What runs (the line names it).
    prefix
        The command's name at the start of each line.
    every
        Seconds between lines (> 0).
    stream
        Where the lines go (default: ``sys.stderr`` at the time of entry).
    enabled
        False: print nothing (the wall time is still measured).
    """

    def __init__(self, step: str, prefix: str = "reproduce", every: float = HEARTBEAT_S,
                 stream: TextIO | None = None, enabled: bool = True) -> None:
        if not every > 0:
            raise ValueError(f"every = {every}: must be > 0")
        self.step, self.prefix, self.every = step, prefix, float(every)
        self.stream, self.enabled = stream, enabled
        #: Wall time of the block, s (set when it ends).
        self.seconds: float | None = None
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._t0 = 0.0

    def _beat(self, stream: TextIO) -> None:
        while not self._stop.wait(self.every):
            try:
                stream.write(f"{self.prefix}: {self.step} running, "
                             f"{time.perf_counter() - self._t0:.0f} s\n")
                stream.flush()
            except (OSError, ValueError):  # the stream closed: stop beating
                return

    def __enter__(self) -> Heartbeat:
        self._t0 = time.perf_counter()
        if self.enabled:
            stream = self.stream if self.stream is not None else sys.stderr
            self._thread = threading.Thread(target=self._beat, args=(stream,), daemon=True,
                                            name=f"heartbeat-{self.step}")
            self._thread.start()
        return self

    def __exit__(self, exc_type: type[BaseException] | None, exc: BaseException | None,
                 tb: TracebackType | None) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join()
        self.seconds = time.perf_counter() - self._t0
