"""Root test configuration, loaded before any module of the package is imported.

numba's on-disk cache does not notice when a compiled function's *callees* in other modules change,
so a developer editing ``models.py`` could test a stale ``kernel.py``. The test session therefore
compiles into a fresh cache folder of its own; the CLI keeps using the normal cache.
"""

from __future__ import annotations

import os
import tempfile

os.environ.setdefault("NUMBA_CACHE_DIR", tempfile.mkdtemp(prefix="sentencing-numba-"))

# The package pins numba's target CPU when it is imported (engine/codegen.py); a test module that
# imported numba first would get the host's code instead. Import it before any test module.
import sentencing_cli  # noqa: F401
