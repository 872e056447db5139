"""Cores: a lone inference gets every core, concurrent ones one each, and together they never exceed the cores."""

from __future__ import annotations

import threading
import time

from service.cores import Cores


def test_a_lone_request_gets_every_core():
    cores = Cores(2)
    with cores.request(), cores.claim() as threads:
        assert threads == 2


def test_with_another_request_in_progress_an_inference_gets_one_core():
    cores = Cores(2)
    with cores.request(), cores.request(), cores.claim() as threads:
        assert threads == 1


def test_concurrent_inferences_never_hold_more_threads_than_cores():
    cores, held, peak, lock = Cores(2), [0], [0], threading.Lock()

    def one() -> None:
        with cores.request(), cores.claim() as threads:
            with lock:
                held[0] += threads
                peak[0] = max(peak[0], held[0])
            time.sleep(0.01)
            with lock:
                held[0] -= threads

    workers = [threading.Thread(target=one) for _ in range(8)]
    for w in workers:
        w.start()
    for w in workers:
        w.join(10)
    assert peak[0] <= 2 and cores.free == 2 and cores.requests == cores.claimants == 0
