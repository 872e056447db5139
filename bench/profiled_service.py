"""`python -m bench.profiled_service STATS_FILE [service flags]`: the service with its main thread under cProfile.

Used by `stages` to see where the event loop spends its time while requests are served: profiling starts on
SIGUSR1 (sent once the server is ready, so start-up and model loading stay out of it) and the statistics are
written on SIGUSR2. cProfile sees only the main thread, i.e. the event loop, not the pipeline's worker threads.
"""
from __future__ import annotations

import cProfile
import signal
import sys

from service.__main__ import main as service_main


def main() -> None:
    if len(sys.argv) < 2:
        raise SystemExit("usage: python -m bench.profiled_service STATS_FILE [python -m service flags]")
    stats_file, argv = sys.argv[1], sys.argv[2:]
    profiler = cProfile.Profile()

    def stop(*_: object) -> None:
        profiler.disable()
        profiler.dump_stats(stats_file)

    signal.signal(signal.SIGUSR1, lambda *_: profiler.enable())
    signal.signal(signal.SIGUSR2, stop)
    service_main(argv)


if __name__ == "__main__":
    main()
