"""``hhmm``'s entry point: parse, run the command, map exceptions to exit codes."""

from __future__ import annotations

import contextlib
import sys
import traceback
from collections.abc import Sequence

from .common import (
    EXIT_BAD_INPUT,
    EXIT_INTERNAL,
    EXIT_OK,
    MissingDependency,
    _bad_input_types,
    _logging,
    _one_line,
)
from .parser import build_parser


def main(argv: Sequence[str] | None = None) -> int:
    """Run ``hhmm`` with ``argv`` (default ``sys.argv[1:]``); returns the exit code.

    Parameters
    ----------
    argv : sequence of str, optional

    Returns
    -------
    int
        0 on success, 2 on bad input, 1 on an internal error, 130 if interrupted.
    """
    parser = build_parser()
    try:
        args = parser.parse_args(argv)
    except SystemExit as exc:  # --help, --version, or a one-line usage error
        return int(exc.code or 0)
    if getattr(args, "run", None) is None:
        sys.stderr.write(
            "hhmm: error: a command is required: demo, simulate, track, train, infer, "
            "evaluate, stream or draw (see hhmm --help)\n"
        )
        return EXIT_BAD_INPUT
    with _logging(args.quiet, args.debug):
        try:
            return args.run(args)
        except KeyboardInterrupt:
            sys.stderr.write("\nhhmm: interrupted\n")
            return 130
        except BrokenPipeError:  # `hhmm stream ... | head`
            with contextlib.suppress(OSError):
                sys.stderr.close()
            return EXIT_OK
        except Exception as exc:
            if isinstance(exc, _bad_input_types()):
                if args.debug:
                    traceback.print_exc()
                sys.stderr.write(f"hhmm {args.command}: error: {_one_line(exc)}\n")
                return EXIT_BAD_INPUT
            if args.debug:
                traceback.print_exc()
            if isinstance(exc, MissingDependency):
                sys.stderr.write(f"hhmm {args.command}: error: {exc}\n")
                return EXIT_INTERNAL
            sys.stderr.write(
                f"hhmm {args.command}: internal error: {type(exc).__name__}: {_one_line(exc)} "
                "(run with --debug for the traceback)\n"
            )
            return EXIT_INTERNAL
