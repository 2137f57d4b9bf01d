"""A package's public names, each imported from its module on first use (PEP 562).

``seamag`` and ``seamag.workflow`` keep their APIs flat without importing every module at once:
``import seamag`` and ``seamag --help`` stay fast, and a command imports the steps it runs.
"""

from __future__ import annotations

import importlib
from collections.abc import Callable, Mapping
from typing import Any

__all__ = ["lazy_attributes"]


def lazy_attributes(
    package: str, exports: Mapping[str, str], namespace: dict[str, Any]
) -> tuple[Callable[[str], Any], Callable[[], list[str]]]:
    """The ``__getattr__`` and ``__dir__`` of ``package`` for the names in ``exports``.

    Parameters
    ----------
    package : str
        The package's ``__name__``.
    exports : mapping
        Public name → the module that defines it, relative to ``package`` (``"_calibrate"`` or
        ``"._read"``, ``".._calibrate"``).
    namespace : dict
        The package's ``globals()``: a name, once imported, is kept there (the next use is a plain lookup).
    """

    def __getattr__(name: str) -> Any:
        module = exports.get(name)
        if module is None:
            raise AttributeError(f"module {package!r} has no attribute {name!r}")
        value = getattr(importlib.import_module(module if module.startswith(".") else f".{module}", package), name)
        namespace[name] = value
        return value

    def __dir__() -> list[str]:
        return sorted(set(namespace) | set(exports))

    return __getattr__, __dir__
