"""The one rule of the project's name registries (scenarios, robot models): a class is added
under its ``name``, and a name another class holds is refused unless replaced on purpose."""

from __future__ import annotations

from typing import TypeVar

T = TypeVar("T", bound=type)

__all__ = ["add"]


def add(registry: dict[str, T], cls: T, *, register: str, replace: bool = False) -> T:
    """``cls`` added to ``registry`` under ``cls.name``; ``register`` is the public function's
    name, for the message. A name that is not a non-empty string, or one another class holds
    (``replace`` False), is a ValueError naming it and both classes: a subclass that forgets
    its own ``name`` inherits its parent's and would replace it without a word. The same
    class again changes nothing."""
    name = getattr(cls, "name", None)
    if not isinstance(name, str) or not name:
        raise ValueError(f"{cls.__qualname__}.name must be a non-empty string, got {name!r}")
    taken = registry.get(name)
    if taken is not None and taken is not cls and not replace:
        raise ValueError(f"the name {name!r} is taken by {taken.__module__}."
                         f"{taken.__qualname__}; give {cls.__qualname__} a name of its own, or "
                         f"{register}(cls, replace=True) to replace it")
    registry[name] = cls
    return cls
