"""The `vibsand` command line: one entry point, one subcommand per job.

Each subcommand lives in its own module exposing ``register(subparsers)``, all imported here to build
the parser; none imports the library it runs at module level, but takes it from vibsand.cli.libs as a lazy
module (``vibsand._lazy``) that its command functions call through, so that `vibsand --help` and the
theory commands start without Warp, h5py, matplotlib or xarray (tests/test_cli_startup.py). Any :class:`vibsand.errors.InputError` ends the program with one line on
stderr and exit code 2, and so does a malformed command line (argparse's own errors, kept to one
line); an I/O error (:class:`OSError`: a full disk, a file that cannot be written) ends it with
one line and exit code 1. No traceback either way.
"""
from __future__ import annotations

import argparse
import os
import sys

from vibsand._version import __version__
from vibsand.cli import plot, reproduce, run, shoot, theory, units, verify
from vibsand.errors import InputError

__all__ = ["main", "build_parser"]


class _Parser(argparse.ArgumentParser):
    """argparse with its errors on one line (``vibsand: error: ...``, exit code 2), like InputError.

    Sub-parsers are made with the class of their parent, so every subcommand inherits it.
    """

    def error(self, message):
        # on one line even when an argument holds a newline
        self.exit(2, f"vibsand: error: {_one_line(message)} (see `{self.prog} --help`)\n")


def _one_line(s) -> str:
    return " ".join(str(s).split())


# modules that provide register(subparsers); order is the order in --help
_COMMAND_MODULES = (theory, units, run, plot, shoot, reproduce, verify)


def build_parser() -> argparse.ArgumentParser:
    """The `vibsand` argument parser with every command's subparser."""
    p = _Parser(
        prog="vibsand",
        description="Batched ensemble simulator for the Eggers-Riecke continuum model of vibrated sand.",
    )
    p.add_argument("--version", action="version", version=f"vibsand {__version__}")
    sub = p.add_subparsers(dest="command", metavar="COMMAND")
    sub.required = True
    for mod in _COMMAND_MODULES:
        mod.register(sub)
    return p


def _stdout_to_devnull() -> None:
    """Point fd 1 at /dev/null so that the interpreter's final flush of stdout cannot fail again."""
    try:
        fd = os.open(os.devnull, os.O_WRONLY)
        os.dup2(fd, sys.stdout.fileno())
        os.close(fd)
    except (OSError, ValueError):  # pragma: no cover - stdout without a descriptor (captured)
        pass


def _limits_note() -> str:
    try:
        import resource
    except ImportError:  # pragma: no cover - not POSIX
        return ""
    out = []
    for lim, name in ((resource.RLIMIT_AS, "ulimit -v"), (resource.RLIMIT_DATA, "ulimit -d")):
        soft = resource.getrlimit(lim)[0]
        if soft != resource.RLIM_INFINITY:
            out.append(f"{name} = {soft // 1024} KiB")
    return f" (process limit {', '.join(out)})" if out else ""


def _tolerant_streams() -> None:
    """Characters the terminal's encoding lacks (a non-ASCII scene name under PYTHONIOENCODING=ascii) are
    written escaped, never as a UnicodeEncodeError after the work is done."""
    for s in (sys.stdout, sys.stderr):
        try:
            s.reconfigure(errors="backslashreplace")
        except (AttributeError, ValueError, OSError):  # a stream that cannot be reconfigured (captured)
            pass


#: the stack a command runs on at least: Linux's default `ulimit -s`. Warp's CPU kernels keep their tiles on the
#: stack (a 16-cell planar run needs about 300 KiB, larger grids more) and overflow a smaller one with a bare SIGSEGV
MIN_STACK = 8 << 20


def _stack_limit():
    """The soft RLIMIT_STACK in bytes (None: unlimited or unknown)."""
    try:
        import resource

        soft = resource.getrlimit(resource.RLIMIT_STACK)[0]
    except (ImportError, OSError, ValueError):  # pragma: no cover - not POSIX
        return None
    return None if soft == resource.RLIM_INFINITY else int(soft)


def _call(fn, args):
    """fn(args), on a thread with a MIN_STACK stack where the process's stack limit (``ulimit -s``) is smaller:
    a thread's stack is mapped with the size asked, whatever RLIMIT_STACK says (glibc takes RLIMIT_STACK only as
    its default), so the kernels never overflow it. Its exception is raised here, in the calling thread. Where no
    such thread can be made: InputError naming the limit (one line, exit 2), never a SIGSEGV."""
    lim = _stack_limit()
    if lim is None or lim >= MIN_STACK:
        return fn(args)
    import threading

    box = {}

    def work():
        try:
            box["rc"] = fn(args)
        except BaseException as e:  # noqa: BLE001 - handed to the calling thread
            box["error"] = e

    try:
        old = threading.stack_size(MIN_STACK)   # every thread made from here on (a backend's too) gets it
        t = threading.Thread(target=work, name="vibsand-command", daemon=True)
        t.start()
    except (ValueError, RuntimeError, MemoryError) as e:
        raise InputError("ulimit -s", f"{lim // 1024} KiB", f"is below the {MIN_STACK >> 10} KiB Warp's CPU kernels "
                         f"may need, and no thread with a larger stack could be made ({e}): raise it") from None
    try:
        while t.is_alive():
            t.join(0.2)
    except KeyboardInterrupt:   # the work goes on in its thread: end the process (the journal keeps the members)
        print("vibsand: interrupted", file=sys.stderr)
        sys.stderr.flush()
        os._exit(130)
    finally:
        try:
            threading.stack_size(old)
        except (NameError, ValueError):  # pragma: no cover
            pass
    if "error" in box:
        raise box["error"]
    return box.get("rc")


def main(argv=None) -> int:
    """Run the command line with `argv` (None: sys.argv); returns the exit status (2 for bad input)."""
    _tolerant_streams()
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        rc = _call(args.func, args)
    except InputError as e:
        print(f"vibsand: error: {_one_line(e)}", file=sys.stderr)
        return 2
    except BrokenPipeError:  # the reader of stdout went away (`vibsand run --list | head`): stop quietly
        _stdout_to_devnull()
        return 141              # as a shell reports a process ended by SIGPIPE
    except OSError as e:  # I/O after validation: a full disk, a path that went away, ...
        where = f"{e.filename}: " if getattr(e, "filename", None) else ""
        print(f"vibsand: error: {_one_line(where + (e.strerror or str(e) or type(e).__name__))}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        print("vibsand: interrupted", file=sys.stderr)
        return 130
    except MemoryError as e:  # an allocation beyond the memory (or ulimit -v / -d) left: one line
        print(f"vibsand: error: out of memory{': ' + _one_line(e) if str(e) else ''}"
              f"{_limits_note()}; members finished so far are kept: rerun to resume", file=sys.stderr)
        return 1
    return int(rc or 0)


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
