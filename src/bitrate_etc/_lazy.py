"""Lazy loading of a package's public names (scientific Python's SPEC 1).

:func:`attach` gives a package's ``__init__`` the module-level ``__getattr__`` and
``__dir__`` that import a public name from its module at the name's first use (and keep it
as a plain attribute after), and a subpackage or module of the package the same way, so
that importing the package, or one module of it, does not run the modules above it.
"""

from __future__ import annotations

import importlib
import importlib.util
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["attach"]


def attach(
    package: str, exports: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]], list[str]]:
    """``(__getattr__, __dir__, __all__)`` for the package named ``package``.

    Parameters
    ----------
    package : the package's ``__name__``.
    exports : public name -> the module (relative to the package) that defines it.
    namespace : the package's ``globals()``, where a loaded name is kept.
    """
    names = sorted(exports)

    def __getattr__(name: str) -> Any:
        if name in exports:
            value = getattr(importlib.import_module(f".{exports[name]}", package), name)
            namespace[name] = value  # the next lookup is a plain attribute
            return value
        if not name.startswith("_") and importlib.util.find_spec(f"{package}.{name}"):
            return importlib.import_module(f".{name}", package)
        raise AttributeError(f"module {package!r} has no attribute {name!r}")

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(names))

    return __getattr__, __dir__, names
