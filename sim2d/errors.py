"""The one error type of map code."""

from __future__ import annotations

import os


class MapError(ValueError):
    """A map file, or a query on a map, that cannot be used.

    Attributes:
        source: the file (or map name) the problem is in.
        reason: what is wrong with it, in words.
    """

    def __init__(self, source: str | os.PathLike, reason: str):
        self.source = str(source)
        self.reason = reason
        super().__init__(f"{self.source}: {reason}")
