"""Attention priority map (APM) filter: keep the events of regions that fire denser than the scene.

Seed 002 (IV-B) defines the APM as a matrix Omega, raised in a window around each event, with
old contributions removed, and keeps an event when its (normalised) Omega exceeds omega in
[0, 1]. The exact choices here, and why (docs/detection.md has the long form):

- **Window**: a coarse map of ``cell_px`` x ``cell_px`` cells (4 px); an event's window is
  the (2r+1)^2 cells around its own (r = ``window_cells`` = 1, i.e. a 12 px box, the size of a
  person at 6 cm/px), and its value W is exactly the number of events inside that box. The
  map stores each cell's own count and reads W as the sum of the 9 cells: one add and 9
  independent loads per event, which gives the same W as raising the 9 cells (the paper's
  wording) without 9 read-modify-write chains, and costs far less than (2r+1)^2 = 169 pixel
  updates.
- **Decay**: exponential with time constant ``decay_us`` (30 ms), exact per event (each event
  adds ``exp((t - t0)/tau)``, from two tables to within 2 ulp, to a map kept in scaled units,
  rescaled every 16 tau), so the map
  does not depend on how the stream is packaged. 30 ms covers a vibration cycle (25-40 Hz) and
  the few ms between a walking person's events at night, and forgets a target 30 ms after it
  leaves: a walker moves < 1 px, a car ~5 px, in that time.
- **Normalisation**: ``Omega = W / (W + g * mean(W) + F)`` with ``W`` the decayed window count
  of the event's cell, ``mean(W)`` the mean over all cells (the scene-wide activity, tracked
  exactly from the sum of all raises), ``g`` = ``background_gain`` and ``F`` the count an
  absolute floor rate ``floor_hz_per_px`` would give in one window over one tau. Omega is in
  [0, 1) and ``Omega > omega`` reads "the window holds more than omega/(1-omega) times the
  count expected from the scene's own activity and the sensor noise" (omega = 0.5: more than
  expected). Under ego-motion or vibration the whole textured background fires, which raises
  ``mean(W)`` and so the bar; uniform noise (day or night) gives ``W ~ mean(W)``, below the bar
  for g > 1; a compact moving target is g times denser than the scene mean and passes. The
  floor ``F`` makes a quiet scene with no target reject its sparse noise: the value is never
  normalised by the map maximum, which would pass the densest background when no target is
  present. ``mean`` and ``F`` are per cell and per pixel, so the same numbers hold at 346x260
  and at 1280x720.
- **Slow average per place** (``stationary_gain``, ``stationary_us``): a cell must also beat
  its own slow average. With a camera model and telemetry that average is kept per *ground*
  cell (``payload.apm.ground``), so the texture a moving camera passes over is learnt; without
  them, per image cell.
- **Causality**: each event is judged after its own raise, on the map of all events up to it.

Known limits: a hot pixel (200 Hz) can exceed the floor in a quiet scene and pass; the corner
stage drops it (a lone pixel has no arc). Texture much denser than the scene average (a
strongly textured strip in an otherwise smooth frame) under fast ego-motion can pass too.
"""

from payload.apm.filter import ApmFilter

__all__ = ["ApmFilter"]
