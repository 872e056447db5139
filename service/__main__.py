"""`python -m service`: serve the grasp API with uvicorn.

Every setting comes from GRASP_* environment variables (see service/settings.py); the flags here only cover what
one types at a shell. With no usable model the server still starts, logs why, and /readyz answers 503.
"""

from __future__ import annotations

import argparse
import signal
import textwrap
from pathlib import Path

import uvicorn
from pydantic import ValidationError

from service.access_log import configure_logging
from service.app import create_app
from service.settings import Settings, env_name


def settings_help() -> str:
    """Every GRASP_* variable with its default and help, from the settings class itself (so it cannot drift)."""
    lines = ["settings (environment variables):"]
    for name, info in Settings.model_fields.items():
        default = "(usable CPUs)" if info.default_factory is not None else info.default
        if isinstance(default, Path):
            default = default.relative_to(Path(__file__).resolve().parents[1])
        lines.append(f"  {env_name(name)} (default: {'unset' if default is None else default})")
        lines += textwrap.wrap(info.description or "", 100, initial_indent="      ", subsequent_indent="      ")
    return "\n".join(lines)


def load_settings(parser: argparse.ArgumentParser, **overrides: object) -> Settings:
    """The settings, or exit 2 with one line per bad variable (its name, the value and what it takes)."""
    try:
        return Settings(**overrides)
    except ValidationError as exc:
        lines = []
        for error in exc.errors():
            name, message = env_name(str(error["loc"][0])), error["msg"].removeprefix("Value error, ")
            lines.append(message if message.startswith(name) else f"{name}={error['input']!s}: {message}")
        parser.exit(2, "".join(f"{parser.prog}: bad setting: {line}\n" for line in lines))


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="python -m service", epilog=settings_help(), formatter_class=argparse.RawDescriptionHelpFormatter,
        description=textwrap.fill(
            "Serve POST /grasp (and /v1/grasp, /v1/models, /v2 Open Inference Protocol, /metrics) and a page to see "
            "grasps at /ui. Settings come from GRASP_* environment variables, e.g. GRASP_INTRA_OP_THREADS=2, "
            "GRASP_MAX_IN_FLIGHT=8, GRASP_API_KEY=secret, GRASP_LOG_LEVEL=debug; GRASP_VARIANT=int8 (or float32) "
            "and GRASP_DEFAULT_FOR_RGB_DEPTH=NAME pin which models answer, the same after every restart (all "
            "listed below).", 100),
    )
    parser.add_argument("--host", default="127.0.0.1", help="interface to bind (0.0.0.0 for all; default 127.0.0.1)")
    parser.add_argument("--port", type=int, default=8000, help="TCP port (default 8000)")
    parser.add_argument(
        "--models", type=Path, default=None,
        help="folder of NAME.onnx + NAME.json pairs (default: GRASP_MODEL_DIR, else the shipped service/models)",
    )
    return parser


def main(argv: list[str] | None = None) -> None:
    parser = build_parser()
    args = parser.parse_args(argv)
    settings = load_settings(parser) if args.models is None else load_settings(parser, model_dir=args.models)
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
