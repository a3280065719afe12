"""Every public module, class and function has a docstring, and so has every public method.

Public means no leading underscore, in a public module of ``dip_env``, ``controllers`` or
``dip_swingup`` (no part of its dotted name starts with one). A module's public names are its
``__all__`` when it has one (the functions and classes in it; constants carry ``#:`` comments
instead), otherwise the functions and classes it defines at its top level. A public class's
public methods and properties are the ones it defines itself; one that overrides a documented
method of a base class inherits that documentation, as the API reference shows it. The
reference (``docs/api/``) is built from these docstrings.
"""

from __future__ import annotations

import dataclasses
import importlib
import inspect
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("dip_env", "controllers", "dip_swingup")


def _public_modules() -> list[str]:
    """Dotted names of the public modules of the three packages, from the source tree."""
    names = []
    for package in PACKAGES:
        for path in sorted((ROOT / package).rglob("*.py")):
            parts = list(path.relative_to(ROOT).with_suffix("").parts)
            if parts[-1] == "__init__":
                parts = parts[:-1]
            if not any(part.startswith("_") for part in parts):
                names.append(".".join(parts))
    return names


def _import(name: str):
    if name == "controllers.rl" or name.startswith("controllers.rl."):
        # The optional rl extra: without it these modules are documented but not tested here.
        pytest.importorskip("torch", reason="controllers.rl needs the rl extra (torch)")
    return importlib.import_module(name)


def _has_doc(doc) -> bool:
    return isinstance(doc, str) and bool(doc.strip())


def _is_function(obj) -> bool:
    return inspect.isfunction(inspect.unwrap(obj)) if callable(obj) else False


def _generated_doc(cls) -> str | None:
    """The docstring Python writes for an undocumented dataclass or named tuple, if any."""
    if dataclasses.is_dataclass(cls):
        try:
            return cls.__name__ + str(inspect.signature(cls)).replace(" -> None", "")
        except (TypeError, ValueError):
            return None
    if issubclass(cls, tuple) and hasattr(cls, "_fields"):
        return f"{cls.__name__}({', '.join(cls._fields)})"
    return None


def _class_documented(cls) -> bool:
    doc = cls.__dict__.get("__doc__")
    return _has_doc(doc) and doc != _generated_doc(cls)


def _method_function(attr):
    """The function behind a method, static or class method, or property; None otherwise."""
    if isinstance(attr, (staticmethod, classmethod)):
        return attr.__func__
    if isinstance(attr, property):
        return attr.fget
    if inspect.isfunction(attr):
        return attr
    return None


def _inherits_doc(cls, name: str) -> bool:
    for base in cls.__mro__[1:]:
        if name in base.__dict__:
            function = _method_function(base.__dict__[name])
            if function is not None and _has_doc(function.__doc__):
                return True
    return False


def _undocumented_methods(cls) -> list[str]:
    missing = []
    for name, attr in cls.__dict__.items():
        if name.startswith("_"):
            continue
        function = _method_function(attr)
        if function is None or _has_doc(function.__doc__) or _inherits_doc(cls, name):
            continue
        missing.append(f"{cls.__qualname__}.{name}")
    return missing


def _public_objects(module) -> dict[str, object]:
    """The module's public functions and classes by name."""
    names = getattr(module, "__all__", None)
    if names is None:
        names = [name for name, value in vars(module).items()
                 if not name.startswith("_")
                 and (inspect.isclass(value) or _is_function(value))
                 and getattr(value, "__module__", None) == module.__name__]
    return {name: getattr(module, name) for name in names
            if inspect.isclass(getattr(module, name)) or _is_function(getattr(module, name))}


def undocumented(module) -> list[str]:
    """The public names of ``module`` (module, functions, classes, methods) without a docstring."""
    missing = [] if _has_doc(module.__doc__) else ["(the module)"]
    for name, obj in _public_objects(module).items():
        if inspect.isclass(obj):
            if not _class_documented(obj):
                missing.append(name)
            missing.extend(_undocumented_methods(obj))
        elif not _has_doc(inspect.unwrap(obj).__doc__):
            missing.append(name)
    return missing


def test_modules_are_found():
    modules = _public_modules()
    assert {"dip_env.env", "controllers.optimal.swingup", "dip_swingup.catalog"} <= set(modules)
    assert not [name for name in modules if "._" in name]


@pytest.mark.parametrize("name", _public_modules())
def test_public_names_have_docstrings(name):
    module = _import(name)
    missing = undocumented(module)
    assert not missing, f"{name}: no docstring on {', '.join(missing)}"


def test_detects_missing_docstrings():
    """The checks themselves: an undocumented function, dataclass and method are caught."""
    import types

    module = types.ModuleType("example", "A module.")

    def documented():
        """Documented."""

    def bare():
        pass

    @dataclasses.dataclass
    class Record:
        value: int = 0

        def method(self):
            pass

    class Child(Record):
        """A subclass."""

        def method(self):
            pass

    for obj in (documented, bare, Record, Child):
        obj.__module__ = "example"
        setattr(module, obj.__name__, obj)
    assert undocumented(module) == ["bare", "Record", f"{Record.__qualname__}.method",
                                    f"{Child.__qualname__}.method"]
