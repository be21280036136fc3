"""A spy for the tests: wrap a method or function so every call's result is kept."""

from __future__ import annotations

from typing import Any


def spy(monkeypatch: Any, owner: Any, name: str) -> list[tuple[tuple[Any, ...], Any]]:
    """Replace ``owner.name`` (through ``monkeypatch``) by a wrapper that calls the real
    one and appends ``(args, result)`` to the list it returns, one entry per call."""
    calls: list[tuple[tuple[Any, ...], Any]] = []
    real = getattr(owner, name)

    def wrapper(*args: Any, **kwargs: Any) -> Any:
        out = real(*args, **kwargs)
        calls.append((args, out))
        return out

    monkeypatch.setattr(owner, name, wrapper)
    return calls
