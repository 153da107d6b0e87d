"""The signals that end a run: SIGINT, SIGTERM and SIGHUP all end it the same way, by `Interrupted`
(a KeyboardInterrupt that knows which signal it was).

Inside `ending_signals()` (the CLI's live runs install it; it does nothing outside the main thread)
a signal raises `Interrupted` at once, unless a live transport defers it (`defer()`): then it is only
noted, and the transport raises it at its next safe point (`raise_pending()`, between two packets,
never in the middle of writing the tlog), after which the run ends like an interrupted one: the
buffered tlog records written, the peers told, the run directory marked INCOMPLETE with the signal's
name.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

ENDING_SIGNALS = tuple(s for s in (signal.SIGINT, getattr(signal, "SIGTERM", None), getattr(signal, "SIGHUP", None))
                       if s is not None)


class Interrupted(KeyboardInterrupt):
    """The run was ended by a signal (`signal_name`: SIGINT, SIGTERM or SIGHUP)."""

    def __init__(self, signal_name: str) -> None:
        super().__init__(signal_name)
        self.signal_name = signal_name


class _State:
    depth = 0  # deferral nesting (defer / undefer)
    pending = ""  # the name of a signal noted meanwhile


def _handler(signum: int, _frame: FrameType | None) -> None:
    name = signal.Signals(signum).name
    if _State.depth:
        _State.pending = _State.pending or name
        return
    raise Interrupted(name)


@contextmanager
def ending_signals() -> Iterator[None]:
    """SIGINT, SIGTERM and SIGHUP raise `Interrupted` (or are deferred) while inside; restored after."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return
    saved = {s: signal.getsignal(s) for s in ENDING_SIGNALS}
    for s in ENDING_SIGNALS:
        signal.signal(s, _handler)
    try:
        yield
    finally:
        for s, old in saved.items():
            signal.signal(s, old)


def defer() -> None:
    """From now on an ending signal is only noted, until as many `undefer()` calls (see `raise_pending`)."""
    _State.depth += 1


def undefer() -> str:
    """End one `defer()`; at the last, a signal noted and not raised is forgotten: its name is returned."""
    _State.depth = max(0, _State.depth - 1)
    name = ""
    if not _State.depth:
        name, _State.pending = _State.pending, ""
    return name


def raise_pending() -> None:
    """Raise `Interrupted` for a signal noted while deferred (once)."""
    name, _State.pending = _State.pending, ""
    if name:
        raise Interrupted(name)
