"""The ``mlvq`` command line.

Each subcommand lives in its own module under :mod:`compressor.commands`
(``synth``, ``resample``, ``info``, ``compress``, ``decode``, ``render``,
``evaluate``, ``demo``) exposing ``register(subparsers)``; the module is only
imported when present, so heavy imports (OpenCL, Mitsuba) stay out of the
commands that do not need them.

Bad input never produces a traceback: :class:`~btfcore.errors.BTFFormatError`
and :class:`~btfcore.errors.ConfigError` print ``mlvq: error: <message>``
and exit with status 2; Ctrl-C exits with 130 after the command's own cleanup,
and so does SIGTERM (``kill``, a batch system's stop), which every command
turns into the same interrupt, so atomic writers delete their temporary files.
"""
from __future__ import annotations

import argparse
import importlib
import os
import signal
import sys
import threading

from btfcore.atomic import DiskFullError, terminate_as_interrupt
from btfcore.errors import BTFFormatError, ConfigError

COMMANDS = ("synth", "resample", "info", "compress", "decode", "render", "evaluate", "demo")


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="mlvq",
        description="Compress measured BTFs with multi-level vector quantization and render them in Mitsuba 3.")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for name in COMMANDS:
        try:
            mod = importlib.import_module(f"compressor.commands.{name}")
        except ModuleNotFoundError as e:
            if e.name == f"compressor.commands.{name}":
                continue
            raise
        mod.register(sub)
    return parser


def main(argv=None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    main_thread = threading.current_thread() is threading.main_thread()  # only it may set handlers
    previous = signal.signal(signal.SIGTERM, terminate_as_interrupt) if main_thread else None
    try:
        rc = args.func(args)
    except (BTFFormatError, ConfigError, FileNotFoundError, IsADirectoryError, PermissionError,
            DiskFullError) as e:
        msg = str(e)
        if isinstance(e, OSError) and e.filename is not None:
            msg = f"{e.filename}: {e.strerror}"
        print(f"mlvq: error: {msg}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("mlvq: interrupted", file=sys.stderr)
        return 130
    except BrokenPipeError:
        # the reader of our output went away (``mlvq info f.mlvq | head``): stop quietly, as cat does;
        # stdout is pointed at /dev/null so that the interpreter's final flush cannot fail again
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 141
    finally:
        if main_thread:
            signal.signal(signal.SIGTERM, previous)
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
