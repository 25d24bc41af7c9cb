"""A name -> object table for the extension points (surfaces, fractional operators)."""

from __future__ import annotations


class Registry:
    """Objects by name, in registration order; a name once taken keeps its object."""

    def __init__(self, kind: str):
        self.kind = kind  # what the entries are, for messages ("surface", ...)
        self._entries: dict[str, object] = {}

    def add(self, name, entry, describe=repr):
        """Register ``entry`` as ``name`` (again the same entry is fine); returns it."""
        if not isinstance(name, str) or not name.isidentifier():
            raise ValueError(f"{self.kind} name = {name!r}; allowed: a Python identifier")
        known = self._entries.get(name)
        if known is not None and known is not entry:
            raise ValueError(
                f"{self.kind} {name!r} is already registered ({describe(known)}); allowed: a "
                f"new name, not one of {list(self._entries)}"
            )
        self._entries[name] = entry
        return entry

    def get(self, name):
        """The entry called ``name``; ``ValueError`` naming the registered ones."""
        try:
            return self._entries[name]
        except (KeyError, TypeError):
            raise ValueError(
                f"unknown {self.kind} {name!r}; allowed: one of {list(self._entries)}"
            ) from None

    def names(self) -> tuple[str, ...]:
        """Every registered name, in registration order."""
        return tuple(self._entries)
