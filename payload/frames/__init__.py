"""Event frames (seed 000): events accumulated over 33 ms into ON/OFF coloured images, with
track boxes for the operator view. See :class:`payload.frames.renderer.EventFrameRenderer`."""

from payload.frames.renderer import EventFrameRenderer, Frame

__all__ = ["EventFrameRenderer", "Frame"]
