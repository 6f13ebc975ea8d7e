"""`ast.parse` with the garbage collector held off.

CPython 3.11 counts the AST constructor's recursion depth in one per-interpreter counter: a
collection that runs inside `ast.parse` can run a finalizer (an aiomqtt/paho client or an
asyncio Task left by an earlier test in the same process) that logs an exception, and the
traceback's caret anchors parse source again, so the outer parse ends with `SystemError: AST
constructor recursion depth mismatch` (python/cpython#106905 is one such path). Seen in
tests/test_safety_doc.py on an xdist worker right after tests/host_mqtt."""

from __future__ import annotations

import ast
import gc


def parse(source: str) -> ast.Module:
    """`ast.parse(source)` with no garbage collection during it."""
    enabled = gc.isenabled()
    gc.disable()
    try:
        return ast.parse(source)
    finally:
        if enabled:
            gc.enable()
