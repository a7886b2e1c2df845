"""Small frozen records without the ``dataclasses`` module, for the classes on a one-shot prediction's path.

``@dataclass(frozen=True)`` costs a fresh process the module's import (it loads ``inspect``, which loads
``ast`` and ``dis``: some 10 ms on a loaded 2-core machine) and about a millisecond for each class it makes
(it compiles five or six methods); ``daq predict`` paid both before its first value.  ``Frozen`` gives the
classes on that path (``models.registry``'s ``Column``, ``Options`` and ``Evaluation``,
``models.prediction.Prediction``) what the decorator gave them: the fields are set once, by the class's own
``__init__`` (``_set``); assigning or deleting an attribute raises ``FrozenRecordError`` (an
``AttributeError``, as ``dataclasses.FrozenInstanceError``); ``==``, ``hash`` and ``repr`` go by the fields'
values in their order (``_fields``; ``repr`` shows ``_shown``); and ``replace`` is ``dataclasses.replace``
(a new record through ``__init__``, so its checks run again).  Defaults are plain class attributes, so
``Options.resolution`` is the default resolution, as it was on the dataclass.
"""

from __future__ import annotations

from typing import TYPE_CHECKING, Any, ClassVar

if TYPE_CHECKING:
    from typing import Self


class FrozenRecordError(AttributeError):
    """An attribute of a frozen record was assigned or deleted."""


class Frozen:
    """Base of a frozen record: a subclass names its fields in ``_fields`` and sets them in ``__init__``."""

    __slots__ = ()
    _fields: ClassVar[tuple[str, ...]] = ()
    _shown: ClassVar[tuple[str, ...] | None] = None  # the fields ``repr`` shows (None: every field)

    def _set(self, **values: Any) -> None:
        """Set the fields (the one way in: ``__setattr__`` refuses)."""
        self.__dict__.update(values)

    def _values(self) -> tuple[Any, ...]:
        return tuple(self.__dict__[name] for name in self._fields)

    def __setattr__(self, name: str, value: Any) -> None:
        raise FrozenRecordError(f"cannot assign to field {name!r} of a frozen {type(self).__name__}")

    def __delattr__(self, name: str) -> None:
        raise FrozenRecordError(f"cannot delete field {name!r} of a frozen {type(self).__name__}")

    def __eq__(self, other: object) -> bool:
        if other.__class__ is not self.__class__:
            return NotImplemented
        return self._values() == other._values()

    def __hash__(self) -> int:
        return hash(self._values())

    def __repr__(self) -> str:
        shown = self._fields if self._shown is None else self._shown
        return f"{type(self).__qualname__}({', '.join(f'{n}={self.__dict__[n]!r}' for n in shown)})"

    def replace(self, **changes: Any) -> Self:
        """A copy with the named fields changed (``dataclasses.replace``); TypeError for a name that is no field."""
        unknown = sorted(set(changes) - set(self._fields))
        if unknown:
            raise TypeError(f"{type(self).__name__} has no field(s) {unknown}; its fields are {list(self._fields)}")
        return type(self)(**{**{n: self.__dict__[n] for n in self._fields}, **changes})
