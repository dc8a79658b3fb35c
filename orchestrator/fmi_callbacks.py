"""The FMI 2.0 callback structure a host hands to ``fmi2Instantiate``, with a Python logger.

Used by the master algorithm and the FMU checks, which both keep an instance's log messages.
"""

from __future__ import annotations

from collections.abc import Callable


def logging_callbacks(on_message: Callable[[int, str], None]):
    """``fmi2CallbackFunctions`` whose logger calls ``on_message(status, text)``.

    The returned structure holds the ctypes callbacks: keep it alive as long as the FMU instance.
    """
    from fmpy.fmi2 import (
        calloc,
        fmi2CallbackAllocateMemoryTYPE,
        fmi2CallbackFreeMemoryTYPE,
        fmi2CallbackFunctions,
        fmi2CallbackLoggerTYPE,
        free,
    )

    def logger(env, inst, status, category, message):
        on_message(int(status), (message or b"").decode(errors="replace"))

    cb = fmi2CallbackFunctions()
    cb.logger = fmi2CallbackLoggerTYPE(logger)
    cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
    cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
    return cb
