"""Noise filters ahead of the APM: the background-activity (nearest-neighbour) filter.

``BackgroundActivityFilter(cfg.noise_filter, sensor).process(batch)`` keeps an event when at
least ``min_support`` of its 8 neighbours fired within ``window_us`` before it. Issue 7 uses
the same stage as the plain BA baseline; ``noise_filter.enabled = false`` passes everything.
"""

from payload.noisefilter.filter import BackgroundActivityFilter

__all__ = ["BackgroundActivityFilter"]
