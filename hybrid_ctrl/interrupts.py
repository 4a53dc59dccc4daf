"""Ctrl-C and SIGTERM end a command the same way: as a ``KeyboardInterrupt``.

:func:`install` (the command line calls it) makes SIGTERM raise :class:`Terminated`, a
``KeyboardInterrupt``, so every ``except KeyboardInterrupt`` / ``finally`` that keeps finished
work and stops workers on Ctrl-C does the same on SIGTERM. :func:`exit_code` turns a command's
exit status into the shell's convention for a signal once one arrived: 130 (SIGINT) or 143
(SIGTERM, 128 + 15).
"""

from __future__ import annotations

import signal
import threading

SIGINT_EXIT, SIGTERM_EXIT = 130, 143


class Terminated(KeyboardInterrupt):
    """SIGTERM arrived."""


_received: list = []


def _on_sigterm(signum, frame):
    if not _received:
        _received.append(signum)
        raise Terminated()


def install() -> None:
    """SIGTERM -> :class:`Terminated` (main thread only; elsewhere a no-op)."""
    if threading.current_thread() is threading.main_thread():
        signal.signal(signal.SIGTERM, _on_sigterm)


def terminated() -> bool:
    return bool(_received)


def exit_code(code: int, interrupted: bool = False) -> int:
    """``code``, or 143 once SIGTERM arrived, or 130 for an interrupt (``interrupted``)."""
    if _received:
        return SIGTERM_EXIT
    return SIGINT_EXIT if interrupted else code
