"""Module constants derived from other constants when they are read (PEP 562 module ``__getattr__``).

The robot modules keep their primary numbers (link lengths, joint ranges,
...) as plain module attributes that a user may change; the quantities
computed from them are looked up through :func:`derived_constants`, so they
always follow the current values unless the user assigns them outright.
"""

from __future__ import annotations

__all__ = ["derived_constants"]


def derived_constants(namespace, table, module_name):
    """``(__getattr__, constant)`` for a module whose ``globals()`` are ``namespace``.

    ``table`` maps each derived name to a function of no arguments computing
    it from the module's current constants.  ``__getattr__`` serves those
    names to ``module.NAME`` and ``from module import NAME``; ``constant(name)``
    is what the module's own functions call: an assigned value if the module
    holds one, else the derived one.
    """

    def __getattr__(name):
        if name in table:
            return table[name]()
        raise AttributeError(f"module {module_name!r} has no attribute {name!r}")

    def constant(name):
        return namespace[name] if name in namespace else table[name]()

    return __getattr__, constant
