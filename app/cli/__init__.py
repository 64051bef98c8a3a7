"""The ``flowroute`` console script: JSON on stdout, progress on stderr, one-line errors.

Each command group lives in its own module and registers its subcommands here.
"""

from __future__ import annotations

import argparse
import sys
from collections.abc import Callable, Sequence

from app.domain.errors import FlowRouteError, Interrupted, InvalidInput

Registrar = Callable[[argparse._SubParsersAction], None]  # type: ignore[type-arg]


def build_parser() -> argparse.ArgumentParser:
    from app.cli import departures, fields, navigation, service, viewer

    parser = argparse.ArgumentParser(prog="flowroute", description="Energy-efficient vessel routing in ocean currents.")
    sub = parser.add_subparsers(dest="command", required=True)
    for register in (navigation.register, departures.register, fields.register, viewer.register, service.register):
        register(sub)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        result: int = args.handler(args)
        return result
    except InvalidInput as exc:
        print(f"flowroute: error: {exc.field}: {exc.reason}", file=sys.stderr)
        return 2
    except Interrupted as exc:
        print(f"flowroute: stopped: {exc}", file=sys.stderr)
        return 143  # 128 + SIGTERM, as if the signal had ended the process
    except FlowRouteError as exc:
        print(f"flowroute: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("flowroute: interrupted", file=sys.stderr)
        return 130
