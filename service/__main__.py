"""`python -m service`: serve the grasp API with uvicorn.

Every setting comes from GRASP_* environment variables (see service/settings.py); the flags here only cover what
one types at a shell. With no usable model the server still starts, logs why, and /readyz answers 503.
"""

from __future__ import annotations

import argparse
import signal
from pathlib import Path

import uvicorn

from service.access_log import configure_logging
from service.app import create_app
from service.settings import Settings


def parse_args(argv: list[str] | None = None) -> argparse.Namespace:
    parser = argparse.ArgumentParser(
        prog="python -m service",
        description="Serve POST /grasp (and /v1/grasp, /v1/models, /v2 Open Inference Protocol, /metrics) and a page "
        "to see grasps at /ui. "
        "Settings come from GRASP_* environment variables, e.g. GRASP_INTRA_OP_THREADS=2, "
        "GRASP_MAX_IN_FLIGHT=8, GRASP_API_KEY=secret, GRASP_LOG_LEVEL=debug.",
    )
    parser.add_argument("--host", default="127.0.0.1", help="interface to bind (0.0.0.0 for all; default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    parser.add_argument(
        "--models", type=Path, default=None,
        help="folder of NAME.onnx + NAME.json pairs (default: GRASP_MODEL_DIR, else the shipped service/models)",
    )
    return parser.parse_args(argv)


def main(argv: list[str] | None = None) -> None:
    args = parse_args(argv)
    settings = Settings() if args.models is None else Settings(model_dir=args.models)
    configure_logging(settings.log_level)
    # uvicorn drains in-flight requests on SIGTERM, then re-raises the signal to the previous handler; a no-op
    # handler turns that into a clean exit 0 for orchestrators instead of death by signal.
    signal.signal(signal.SIGTERM, lambda *_: None)
    uvicorn.run(
        create_app(settings), host=args.host, port=args.port, log_config=None, access_log=False,
        log_level=settings.log_level.lower(), timeout_graceful_shutdown=20,
    )


if __name__ == "__main__":
    main()
