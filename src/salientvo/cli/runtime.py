"""Process-level settings for the command-line tools (never applied on import).

glibc's malloc returns large freed blocks to the operating system and faults fresh pages
in on the next allocation. PyTorch's CPU kernels allocate megabyte-sized temporaries on
every call, so with the default settings the BA runs up to 2× slower on the CPU. The CLI
raises glibc's trim and mmap thresholds once at start-up; libraries are left alone.

On CUDA, the tools run under ``torch.use_deterministic_algorithms(True)``, so that the same
input gives the same trajectory there too (:func:`deterministic_cuda`).
"""

from __future__ import annotations

import argparse
import contextlib
import ctypes
import ctypes.util
import os
import re
import signal
import sys
import textwrap
import threading
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

import torch

from salientvo.nn.determinism import CUBLAS_WORKSPACE

_M_TRIM_THRESHOLD = -1
_M_MMAP_THRESHOLD = -3
#: bytes of freed memory malloc keeps before returning it to the system
MALLOC_RETAIN_BYTES = 1 << 30


def tune_allocator() -> bool:
    """Apply the malloc settings above on Linux with glibc; return whether they were applied."""
    if not sys.platform.startswith("linux"):
        return False
    name = ctypes.util.find_library("c")
    if name is None:
        return False
    try:
        libc = ctypes.CDLL(name)
        mallopt = libc.mallopt
    except (OSError, AttributeError):
        return False
    mallopt.argtypes = [ctypes.c_int, ctypes.c_int]
    mallopt.restype = ctypes.c_int
    ok_trim = mallopt(_M_TRIM_THRESHOLD, MALLOC_RETAIN_BYTES) == 1
    ok_mmap = mallopt(_M_MMAP_THRESHOLD, MALLOC_RETAIN_BYTES // 32) == 1
    return ok_trim and ok_mmap


def deterministic_cuda(device: str) -> bool:
    """On a CUDA device: deterministic algorithms for the rest of the process (and cuBLAS's
    workspace setting, unless the environment sets one). Return whether they were applied."""
    if not device.startswith("cuda"):
        return False
    os.environ.setdefault("CUBLAS_WORKSPACE_CONFIG", CUBLAS_WORKSPACE)
    torch.use_deterministic_algorithms(True)
    return True


def output_path_problem(path: Path) -> str | None:
    """Why a file cannot be written at ``path`` (without creating anything), or None: it
    is a folder, or an existing file that is read-only, or its nearest existing ancestor is
    not a writable folder."""
    if path.is_dir():
        return f"{path}: is a folder, not a file"
    if path.exists():
        return None if os.access(path, os.W_OK) else f"{path}: the file is read-only"
    ancestor = path.parent
    while not ancestor.exists() and ancestor != ancestor.parent:
        ancestor = ancestor.parent
    if not ancestor.is_dir():
        return f"{path}: {ancestor} is not a folder"
    if not os.access(ancestor, os.W_OK | os.X_OK):
        return f"{path}: cannot write in {ancestor}"
    return None


class Terminated(KeyboardInterrupt):
    """SIGTERM, raised in the main thread (see :func:`interruptions_raise`): an
    interruption, like SIGINT's KeyboardInterrupt."""


#: exit statuses of every command: success, bad input or usage (argparse's too), a
#: training run stopped by its monitor, and the shell's for SIGINT and SIGTERM
EXIT_OK = 0
EXIT_INPUT = 2
EXIT_TRAINING_STOPPED = 3
EXIT_INTERRUPTED = 130
EXIT_TERMINATED = 143


def input_error(command: str, message: str) -> int:
    """Print ``<command>: error: <message>`` on stderr; the bad-input exit status."""
    print(f"{command}: error: {message}", file=sys.stderr)
    return EXIT_INPUT


@dataclass
class ReceivedSignals:
    """The interruption received within :func:`interruptions_raise`, if any."""

    signum: int | None = None

    def raise_if_received(self) -> None:
        """Raise the interruption again: for a loop to call between its steps, because an
        exception raised while Python runs a finaliser (a ``__del__``, a weakref callback)
        is printed and dropped, and the signal with it."""
        if self.signum == signal.SIGTERM:
            raise Terminated
        if self.signum == signal.SIGINT:
            raise KeyboardInterrupt


@contextlib.contextmanager
def _signals_handled(raise_first: bool) -> Iterator[ReceivedSignals]:
    """SIGINT and SIGTERM recorded in the yielded :class:`ReceivedSignals` within the
    block, raised at once (``raise_first``) or from the second one on; the previous
    handlers restored after. Outside the main thread signals cannot be handled: nothing
    changes there."""
    received = ReceivedSignals()
    if threading.current_thread() is not threading.main_thread():
        yield received
        return

    def handler(signum: int, _frame: object) -> None:
        again = received.signum is not None
        received.signum = signum
        if raise_first or again:
            received.raise_if_received()

    previous = {s: signal.signal(s, handler) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        yield received
    finally:
        for signum, old in previous.items():
            signal.signal(signum, old)


def interruptions_raise() -> contextlib.AbstractContextManager[ReceivedSignals]:
    """Within the block, SIGINT raises KeyboardInterrupt and SIGTERM :class:`Terminated`
    (so that finished work can be written) instead of ending the process, and each is
    recorded in the yielded :class:`ReceivedSignals`; the previous handlers are restored
    after. Outside the main thread signals cannot be handled: nothing changes there."""
    return _signals_handled(raise_first=True)


def interruptions_recorded() -> contextlib.AbstractContextManager[ReceivedSignals]:
    """Within the block, the first SIGINT or SIGTERM is only recorded in the yielded
    :class:`ReceivedSignals`, for a loop that asks between its steps and stops cleanly
    (training: its checkpoint written); a second one raises as in
    :func:`interruptions_raise`. The previous handlers are restored after; outside the
    main thread nothing changes."""
    return _signals_handled(raise_first=False)


def interruption_status(signum: int | None) -> int:
    """The exit status of a command ended by this signal (SIGTERM's, else SIGINT's)."""
    return EXIT_TERMINATED if signum == signal.SIGTERM else EXIT_INTERRUPTED


#: reStructuredText markup of docstrings: ``literal``, :role:`target` and `interpreted`
_RST_MARKUP = re.compile(r"(?::[a-z]+:)?`{1,2}([^`]+)`{1,2}")


def plain_text(text: str) -> str:
    """Docstring text without its reStructuredText markup (``x``, :func:`x`, `x` → x)."""
    return _RST_MARKUP.sub(r"\1", text)


class HelpFormatter(argparse.ArgumentDefaultsHelpFormatter):
    """Help of every command: defaults shown (where there is one to show), docstring markup
    removed, and paragraphs with indented lines (examples, lists, tables) kept as written
    while the others are wrapped."""

    def _get_help_string(self, action: argparse.Action) -> str | None:
        help_text = action.help or ""
        default = action.default
        unset = default is None or default is False or default == argparse.SUPPRESS
        if unset or "default" in help_text:
            return help_text
        if action.option_strings or action.nargs in (argparse.OPTIONAL, argparse.ZERO_OR_MORE):
            return f"{help_text} (default: %(default)s)" if help_text else "default: %(default)s"
        return help_text

    def _fill_text(self, text: str, width: int, indent: str) -> str:
        paragraphs = re.split(r"\n\s*\n", textwrap.dedent(plain_text(text)).strip("\n"))
        filled = []
        for paragraph in paragraphs:
            lines = paragraph.splitlines()
            if any(line.startswith(" ") for line in lines[1:]) or lines[0].startswith(" "):
                filled.append("\n".join(indent + line for line in lines))
            else:
                words = " ".join(paragraph.split())
                filled.append(
                    textwrap.fill(
                        words,
                        width,
                        initial_indent=indent,
                        subsequent_indent=indent,
                        break_on_hyphens=False,
                    )
                )
        return "\n\n".join(filled)


class CommandParser(argparse.ArgumentParser):
    """The parser of the command and of every sub-command (they inherit its class): the
    project's :class:`HelpFormatter`."""

    def __init__(self, *args: object, **kwargs: object) -> None:
        kwargs.setdefault("formatter_class", HelpFormatter)
        super().__init__(*args, **kwargs)  # type: ignore[arg-type]
