"""How the CPU cores are shared between inferences running at the same time.

On a small CPU one lone request is fastest when its inference uses every core, while several requests at once are
served fastest as concurrent single-thread inferences (no thread hand-offs inside ORT, each core busy with one
frame). `Cores` decides per inference, from how many requests are in progress, and never hands out more threads
than there are cores, so the two kinds of inference cannot oversubscribe the CPU.
"""

from __future__ import annotations

import threading
from collections.abc import Iterator
from contextlib import contextmanager


class Cores:
    def __init__(self, cores: int) -> None:
        self.cores = cores
        self.free = cores
        self.requests = 0  # in progress anywhere in the service: decoding, waiting for a core or inferring
        self.claimants = 0  # waiting for a core or inferring
        self._changed = threading.Condition()

    @contextmanager
    def request(self) -> Iterator[None]:
        """Marks one request in progress for its whole life, so inferences know that others will follow."""
        with self._changed:
            self.requests += 1
        try:
            yield
        finally:
            with self._changed:
                self.requests -= 1

    @contextmanager
    def claim(self) -> Iterator[int]:
        """Threads for one inference: all cores when nothing else is in progress, otherwise one."""
        with self._changed:
            self.claimants += 1
            self._changed.wait_for(lambda: self.free > 0)
            alone = max(self.requests, self.claimants) <= 1 and self.free == self.cores
            threads = self.cores if alone else 1
            self.free -= threads
        try:
            yield threads
        finally:
            with self._changed:
                self.free += threads
                self.claimants -= 1
                self._changed.notify_all()
