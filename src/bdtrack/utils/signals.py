"""Stopping a long loop cleanly on SIGINT (Ctrl-C) or SIGTERM (what ``timeout``, ``kill`` and schedulers send)."""

from __future__ import annotations

import contextlib
import logging
import signal
import threading
from collections.abc import Iterator

log = logging.getLogger(__name__)

STOP_SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Set by the first SIGINT or SIGTERM; the loop reads :attr:`signum` between two steps and ends."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __bool__(self) -> bool:
        return self.signum is not None

    @property
    def name(self) -> str:
        return signal.Signals(self.signum).name if self.signum is not None else ""


@contextlib.contextmanager
def stop_on_signals() -> Iterator[StopRequest]:
    """Within the block, the first SIGINT or SIGTERM only sets the yielded :class:`StopRequest` (the step
    in progress finishes); the handlers in force before are then put back, so a second signal acts as it
    would have (Ctrl-C raises KeyboardInterrupt). Outside the main thread signals cannot be caught: the
    request then never fires."""
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    previous = {s: signal.getsignal(s) for s in STOP_SIGNALS}

    def restore() -> None:
        for s, handler in previous.items():
            signal.signal(s, handler)

    def handler(signum: int, frame: object) -> None:
        request.signum = signum
        restore()
        log.warning(
            "%s received: stopping after the current step (send it again to stop at once)", signal.Signals(signum).name
        )

    for s in STOP_SIGNALS:
        signal.signal(s, handler)
    try:
        yield request
    finally:
        restore()
