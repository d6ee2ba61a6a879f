"""Objects named by strings: the one place sb3-aen turns ``"package.module:Attribute"`` into the attribute.

The registry names its classes this way (reading the table imports neither torch nor SB3), a team checkpoint's
manifest records its algorithm and env classes this way (``"sb3_aen.aen_td3.aen_td3:AENTD3"``), and
``make_team("TQC")`` reaches ``sb3_contrib`` only when it is named.
"""

from __future__ import annotations

import importlib
from typing import Any


def import_object(spec: str) -> Any:
    """The object ``spec`` names.

    :param spec: ``"package.module:Attribute"`` (the attribute may be a dotted qualname, ``"module:Outer.Inner"``),
        or the dotted form ``"package.module.Attribute"`` (the longest importable prefix is the module).
    :raises ModuleNotFoundError: the module (or a package it needs) is not installed; the message names both.
    :raises AttributeError: the module has no such attribute; the message names the module and the attribute.
    """
    if not isinstance(spec, str) or not spec.strip(":."):
        raise ValueError(f"expected 'package.module:Attribute' or 'package.module.Attribute', got {spec!r}")
    if ":" in spec:
        module_name, _, qualname = spec.partition(":")
        module = _import_module(module_name, spec)
    else:
        module_name, qualname, module = _longest_module(spec)
    obj: Any = module
    seen = module_name
    for part in qualname.split(".") if qualname else ():
        try:
            obj = getattr(obj, part)
        except AttributeError:
            raise AttributeError(f"cannot import {spec!r}: {seen!r} has no attribute {part!r}") from None
        seen = f"{seen}.{part}" if seen != module_name else f"{module_name}:{part}"
    return obj


def _import_module(name: str, spec: str) -> Any:
    try:
        return importlib.import_module(name)
    except ModuleNotFoundError as exc:
        missing = exc.name or name
        if name == missing or name.startswith(f"{missing}."):  # the module (or a package above it) does not exist
            raise ModuleNotFoundError(f"cannot import {spec!r}: no module named {missing!r}", name=missing) from exc
        raise ModuleNotFoundError(  # it exists, but needs a package that is not installed
            f"cannot import {spec!r}: {name!r} needs {missing!r}, which is not installed", name=missing) from exc


def _longest_module(spec: str) -> tuple[str, str, Any]:
    """``("a.b", "C.D", <module a.b>)`` for ``"a.b.C.D"``: the longest prefix that is a module."""
    parts = spec.split(".")
    for i in range(len(parts), 0, -1):
        name = ".".join(parts[:i])
        try:
            return name, ".".join(parts[i:]), importlib.import_module(name)
        except ModuleNotFoundError as exc:
            # only "this prefix is not a module" means: try a shorter one; a module that exists but needs a
            # missing package is an error of its own
            if exc.name is None or not (name == exc.name or name.startswith(f"{exc.name}.")):
                raise ModuleNotFoundError(
                    f"cannot import {spec!r}: {name!r} needs {exc.name!r}, which is not installed", name=exc.name
                ) from exc
    raise ModuleNotFoundError(f"cannot import {spec!r}: no module named {parts[0]!r}", name=parts[0])
