"""Stage 1: event rate computation (meter) and event rate control (random discard)."""

from payload.rate.control import RateController
from payload.rate.meter import RateMeter

__all__ = ["RateController", "RateMeter"]
