"""The ``artimodel`` command: one sub-command per verb (DESIGN.md "Command-line contract").

Every sub-command module ``artimodel.cli.<name>`` defines ``register(subparsers, parents)`` (adds
its parser with the shared ``parents`` options and returns it) and ``run(args) -> Output``. Exit
codes: 0 success, 2 bad input (message only, traceback with ``--debug``), 1 any other failure.
With ``--json`` exactly one JSON document goes to stdout; progress, logs and anything a C library
prints (pybullet's banner) go to stderr.
"""

from __future__ import annotations

import argparse
import contextlib
import importlib
import os
import sys
import traceback
from collections.abc import Iterator

from .. import __version__
from ..errors import ArtimodelError, InputError
from .common import Output, dumps

__all__ = ["main", "build_parser", "COMMANDS"]

#: Sub-command modules, in the order ``--help`` lists them.
COMMANDS = [
    "simulate",
    "skeleton",
    "fit-trajectory",
    "model",
    "recognize",
    "plan",
    "execute",
    "export-urdf",
    "store",
    "evaluate",
    "import-bag",
    "import-depth",
    "demo",
]


class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # argparse's own usage errors: exit code 2 as well
        self.print_usage(sys.stderr)
        self.exit(2, f"{self.prog}: error: {message}\n")


def build_parser() -> argparse.ArgumentParser:
    parser = _Parser(
        prog="artimodel",
        description="Model articulated objects from depth images and kinesthetic demonstrations.",
    )
    parser.add_argument("--version", action="version", version=f"artimodel {__version__}")
    common = argparse.ArgumentParser(add_help=False)
    common.add_argument("--json", action="store_true", help="print one JSON document on stdout")
    common.add_argument("--debug", action="store_true", help="show tracebacks")
    common.add_argument("--quiet", action="store_true", help="no progress output on stderr")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    sub.required = True
    for name in COMMANDS:
        module = importlib.import_module(f"artimodel.cli.{name.replace('-', '_')}")
        p = module.register(sub, [common])
        p.set_defaults(_run=module.run)
    return parser


@contextlib.contextmanager
def _stdout_to_stderr() -> Iterator[int]:
    """Send file descriptor 1 to stderr while a command runs (C libraries print there too);
    yields a duplicate of the real stdout."""
    sys.stdout.flush()
    saved = os.dup(1)
    os.dup2(2, 1)
    try:
        yield saved
    finally:
        sys.stdout.flush()
        os.dup2(saved, 1)
        os.close(saved)


def main(argv: list[str] | None = None) -> int:
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # usage errors (2) and --help / --version (0) as a return code
        return int(exc.code or 0)
    from threadpoolctl import threadpool_limits

    try:
        # one BLAS thread: the arrays here are small and tall, where OpenBLAS's threads cost far
        # more than they bring (a (300k, 3) x (3, 3) product: 2 ms single, 120 ms threaded under
        # load)
        with _stdout_to_stderr(), threadpool_limits(1):
            out: Output = args._run(args)
    except InputError as exc:
        if args.debug:
            traceback.print_exc()
        print(f"artimodel {args.command}: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted", file=sys.stderr)
        return 130
    except (ArtimodelError, Exception) as exc:  # noqa: BLE001 - the CLI's last line of defence
        if args.debug:
            traceback.print_exc()
        print(
            f"artimodel {args.command}: failed: {type(exc).__name__}: {exc} (run with --debug for "
            "the traceback)",
            file=sys.stderr,
        )
        return 1
    if args.json:
        sys.stdout.write(dumps(out.data) + "\n")
    elif out.text:
        sys.stdout.write(out.text.rstrip("\n") + "\n")
    sys.stdout.flush()
    return 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
