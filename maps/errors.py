"""The one error of the map files."""

from __future__ import annotations


class MapError(ValueError):
    """A map file that is missing, unreadable or malformed; the message is one readable line
    naming the file."""
