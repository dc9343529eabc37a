"""The compiled extension `_core`, when it is built, and why not when it is not.

`pip install -e .` builds it (Cython writes C++, so a source install needs a compiler, as
scikit-learn's does). Everything it does has a Python reference beside it, used when the
extension is missing and by the tests that check the two agree.
"""

from __future__ import annotations

from types import ModuleType

__all__ = ["IMPORT_ERROR", "core"]

core: ModuleType | None
try:
    from shared.planning import _core as core
except ImportError as exc:  # a source tree whose extension was never built
    core = None
    IMPORT_ERROR = str(exc)
else:
    IMPORT_ERROR = ""
