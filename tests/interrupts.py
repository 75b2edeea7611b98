"""A shared probe: Ctrl-C during a long call must raise KeyboardInterrupt quickly."""

from __future__ import annotations

import os
import signal
import threading
import time
from collections.abc import Callable

import pytest


def seconds_to_stop_after_ctrl_c(call: Callable[[], object], after: float) -> float:
    """Send SIGINT `after` seconds into `call`; return how long `call` took to raise
    KeyboardInterrupt after it. Python's own handler is installed for the duration:
    a background job of a shell starts with SIGINT ignored, and earlier code may
    have replaced it."""
    fired = {}

    def interrupt():
        time.sleep(after)
        fired["at"] = time.perf_counter()
        os.kill(os.getpid(), signal.SIGINT)

    previous = signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        threading.Thread(target=interrupt, daemon=True).start()
        with pytest.raises(KeyboardInterrupt):
            call()
    finally:
        signal.signal(signal.SIGINT, previous)
    return time.perf_counter() - fired["at"]
