"""The one context-manager shape of drivers/: constructors do no I/O, `open()` acquires,
`close()` releases (idempotent), and `with` does both."""

from __future__ import annotations

from types import TracebackType
from typing import Self


class OpenClose:
    """Mixin: `with obj:` calls `obj.open()` on entry and `obj.close()` on exit."""

    def open(self) -> None:
        raise NotImplementedError

    def close(self) -> None:
        raise NotImplementedError

    def __enter__(self) -> Self:
        self.open()
        return self

    def __exit__(
        self,
        exc_type: type[BaseException] | None,
        exc: BaseException | None,
        tb: TracebackType | None,
    ) -> None:
        self.close()
