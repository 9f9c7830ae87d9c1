"""Stage 2: closed-loop event packaging."""

from payload.packaging.packager import Packager

__all__ = ["Packager"]
