"""Named tables: the one shape of every registry (stages, backends, executors, probe strategies, θ methods).

A :class:`Table` maps a key to the info a plugin registered under it and remembers who registered it:
adding a key twice is a :class:`~pipeline_core.errors.PluginError` naming both plugins ("registered
twice: by X and by Y"), and looking up a missing key gives the closest installed key ("did you mean")
and the installed ones, as a :class:`UnknownName` (a ``KeyError``) or, with :meth:`Table.require`, a
:class:`~pipeline_core.errors.UserInputError` (exit 2) located at the input that named it.

A plugin that defines a registration hook of its own declares its table once, as a :class:`TableSpec`
naming the hook and the register object handed to it::

    # myplugin/hookspecs.py (added through pipeline_addhooks)
    @hookspec
    def pipeline_register_grippers(register: GripperRegister) -> None:
        "Call register.gripper(name, factory=...) per gripper."

    # myplugin/registry.py
    @dataclass(frozen=True)
    class GripperInfo:
        name: str
        factory: Callable[..., Any]
        provider: str

    class GripperRegister(TableRegister[str, GripperInfo]):
        def gripper(self, name: str, *, factory: Callable[..., Any]) -> None:
            self.add(name, GripperInfo(name, factory, self.provider))

    GRIPPERS = TableSpec("pipeline_register_grippers", "gripper", GripperRegister)

The core collects the table per plugin manager, plugin by plugin, the first time someone asks for it:
``register.table(GRIPPERS)`` inside ``pipeline_register_stages`` (a key registered twice then fails
the load) or ``plugins.registry.table(GRIPPERS)`` afterwards (a command, a stage's ``check``). There is
no process-global table: two plugin managers never see each other's entries.
"""

from __future__ import annotations

import difflib
from collections.abc import Callable, Hashable, Iterator, Mapping
from dataclasses import dataclass
from typing import Generic, TypeVar

from .errors import Issue, PluginError, UserInputError

K = TypeVar("K", bound=Hashable)
I = TypeVar("I")  # noqa: E741  # the info type a table holds


class UnknownName(KeyError):
    """A key no plugin registered; ``message`` says what is installed and the closest key."""

    def __init__(self, message: str):
        self.message = message
        super().__init__(message)

    def __str__(self) -> str:
        return self.message


def _split(key: Hashable) -> tuple[tuple[str, ...], str]:
    """``(scope, name)``: a tuple key ``(kind, name)`` is scoped by its kind; any other key is a bare name."""
    if isinstance(key, tuple) and key:
        return tuple(str(k) for k in key[:-1]), str(key[-1])
    return (), str(key)


class Table(Mapping[K, I]):
    """Registered entries of one sort, by key, in registration order.

    ``what`` names the sort in messages ("stage", "theta method"); ``sort_names`` lists installed names
    alphabetically in the "unknown" message (else in registration order). Keys are strings or
    ``(kind, name)`` tuples: a tuple key's "did you mean" looks among the names of the same kind."""

    def __init__(self, what: str, *, sort_names: bool = True):
        self.what = what
        self.sort_names = sort_names
        self._rows: dict[K, I] = {}
        self._providers: dict[K, str] = {}

    def __getitem__(self, key: K) -> I:
        return self._rows[key]

    def __iter__(self) -> Iterator[K]:
        return iter(self._rows)

    def __len__(self) -> int:
        return len(self._rows)

    def __repr__(self) -> str:
        return f"Table({self.what!r}, {list(self._rows)!r})"

    def label(self, key: K) -> str:
        """How messages name ``key``: ``kind/'name'`` for a tuple key, ``'name'`` otherwise."""
        scope, name = _split(key)
        return "/".join((*scope, repr(name)))

    def provider(self, key: K) -> str:
        """Who registered ``key`` (``name (distribution version)``)."""
        return self._providers[key]

    def add(self, key: K, info: I, provider: str) -> None:
        """Register ``info`` under ``key``; a PluginError naming both plugins if ``key`` is taken."""
        if key in self._rows:
            raise PluginError(f"{self.what} {self.label(key)} is registered twice: by {self._providers[key]} "
                              f"and by {provider}")
        self._rows[key] = info
        self._providers[key] = provider

    def names(self, scope: tuple[str, ...] = ()) -> list[str]:
        """The names registered (of kind ``scope`` for tuple keys), in the order messages list them."""
        out = [n for s, n in (_split(k) for k in self._rows) if s == scope]
        return sorted(out) if self.sort_names else out

    def unknown(self, key: K) -> str:
        """The message for a missing ``key``: ``unknown KIND WHAT 'name'; did you mean 'x'? (installed: ...)``."""
        scope, name = _split(key)
        known = self.names(scope)
        msg = f"unknown {' '.join((*scope, self.what))} {name!r}"
        close = difflib.get_close_matches(name, known, n=1)
        if close:
            msg += f"; did you mean {close[0]!r}?"
        return msg + f" (installed: {', '.join(known) or 'none'}; see `pipeline plugins`)"

    def lookup(self, key: K) -> I:
        """The entry under ``key``; else :class:`UnknownName` with :meth:`unknown`'s message."""
        try:
            return self._rows[key]
        except KeyError:
            raise UnknownName(self.unknown(key)) from None

    def require(self, key: K, where: str, file: str | None = None, line: int | None = None) -> I:
        """The entry under ``key``; else a UserInputError (exit 2) at ``file:line`` (or ``where``), field
        ``where`` (``--method``, ``stages.3.params.probe.mode``)."""
        if key in self._rows:
            return self._rows[key]
        raise UserInputError([Issue(file or where, line, None, where if file else "", self.unknown(key))])


class TableRegister(Generic[K, I]):
    """Base of the object handed to a table's registration hook. The core sets :attr:`provider` to the
    plugin being asked before each call; a subclass offers the plugin-facing method (``method(...)``,
    ``strategy(...)``), checks its arguments and calls :meth:`add`."""

    def __init__(self, table: Table[K, I]):
        self.table = table
        self.provider = "?"

    def add(self, key: K, info: I) -> None:
        self.table.add(key, info, self.provider)


@dataclass(frozen=True)
class TableSpec(Generic[K, I]):
    """A table a plugin declares: filled through hook ``hook`` (which the plugin adds in
    ``pipeline_addhooks``), each implementation called with ``register(table)``; ``what`` names an
    entry in messages. Ask for it with ``register.table(SPEC)`` or ``plugins.registry.table(SPEC)``."""

    hook: str
    what: str
    register: Callable[[Table[K, I]], TableRegister[K, I]]
    sort_names: bool = False

    def __post_init__(self) -> None:
        if not self.hook.startswith("pipeline_"):
            raise PluginError(f"table {self.what!r}: its hook {self.hook!r} must start with 'pipeline_'")


__all__ = ["Table", "TableRegister", "TableSpec", "UnknownName"]
