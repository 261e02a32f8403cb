"""Test-only: marks the moment a phase of a command begins, so a test can signal inside that phase.

On this folder's ``PYTHONPATH`` (tests/cli/test_signals.py puts it there for the command it starts only),
Python imports this module at start-up. With ``MOSAIC_TEST_PHASE=module:function`` and
``MOSAIC_TEST_MARKER=path`` set, it wraps that function wherever the package has bound it: the first
call, in any of the command's processes, creates the marker file, waits ``MOSAIC_TEST_HOLD`` seconds
(so a short phase is still running when the signal lands) and then runs the function itself.
"""

import os

_PHASE, _MARKER = os.environ.get("MOSAIC_TEST_PHASE"), os.environ.get("MOSAIC_TEST_MARKER")

if _PHASE and _MARKER:
    import functools
    import importlib
    import sys
    import time

    module_name, _, attribute = _PHASE.partition(":")
    owner, _, method = attribute.partition(".")
    target = importlib.import_module(module_name)
    holder = getattr(target, owner) if method else target
    original = getattr(holder, method or owner)
    hold = float(os.environ.get("MOSAIC_TEST_HOLD", "0"))

    @functools.wraps(original)
    def _marked(*args, **kwargs):
        try:
            os.close(os.open(_MARKER, os.O_CREAT | os.O_EXCL | os.O_WRONLY))
            time.sleep(hold)
        except FileExistsError:
            pass
        return original(*args, **kwargs)

    setattr(holder, method or owner, _marked)
    if not method:  # rebind the name in every module of the package that imported it by name
        for name, module in list(sys.modules.items()):
            if name.startswith("mosaic_drake") and getattr(module, owner, None) is original:
                setattr(module, owner, _marked)
