"""Root test configuration, loaded before any module of the package is imported.

numba's on-disk cache does not notice when a compiled function's *callees* in other modules change,
so a developer editing ``models.py`` could test a stale ``kernel.py``. The test session therefore
compiles into a fresh cache folder of its own; the CLI keeps using the normal cache.
"""

from __future__ import annotations

import atexit
import os
import shutil
import tempfile

if "NUMBA_CACHE_DIR" not in os.environ:
    # made by the process that starts the session; its pytest-xdist workers (and the commands
    # the tests start) inherit it, so that each kernel is compiled once per session; removed
    # when the session ends, so that no cache is left behind in the temporary folder
    _cache = tempfile.mkdtemp(prefix="sentencing-numba-")
    os.environ["NUMBA_CACHE_DIR"] = _cache
    atexit.register(shutil.rmtree, _cache, ignore_errors=True)

# The package pins numba's target CPU when it is imported (engine/codegen.py); a test module that
# imported numba first would get the host's code instead. Import it before any test module.
import sentencing_cli  # noqa: F401
