"""The APM's slow average per *ground* cell: static texture is learnt while the camera moves.

The slow average S (``payload.apm``: "a cell must beat its own slow average") stands for
what a place usually fires. Per image cell it learns a hovering camera's background, but
under ego-motion the textured ground moves through the image cells faster than S's 2 s time
constant, so it learns nothing there, and at 5 m/s the APM keeps 16-32 % of the background
(docs/detection.md). Kept per ground cell instead, the same place is averaged wherever it is
in the image: each image cell is put on the ground plane with the pose (the tracking stage's
geolocator and telemetry, the model the detection gate uses), S is read from the ground cell
under each image cell for the package's events and sampled into it from the image cells'
windowed counts. The bar takes the larger of the ground cell's and the image cell's
averages: the image cell's has learnt a hovering camera's view from the start, the ground
cell's learns what the camera moves over, and a poor pose can only make the bar stricter
than the ground's. A walker moves on through ground cells already learnt as bare ground; a
static tree crown (above the plane) drifts slowly across cells as the camera passes.

Ground cells are the size of an image cell's footprint at the first pose's height
(``cell_px * alt / fx``, resized and relearnt after a climb or descent by a factor 1.5;
image cells serve below 2 m, e.g. before take-off), held in a toroidal grid at least four times the image map per axis
(power-of-two sides); a slot
re-entered after a whole grid of travel is taken over by the new cell (counted). The
image-to-ground table is recomputed when the pose has moved the image by ``refresh_px``.
"""

from __future__ import annotations

import math

import numpy as np
import numpy.typing as npt

from payload.apm import _kernels
from payload.clustering.ground import GroundFrame
from payload.geodesy import latlon_to_enu
from payload.geolocation.telemetry import VehiclePose

I64 = npt.NDArray[np.int64]
F64 = npt.NDArray[np.float64]

_GRID_FACTOR = 4  # toroidal grid / image map, per axis: room for tilt, height and travel
_MIN_ALT_M = 2.0  # below this (on the ground before take-off) image cells serve
_RESCALE = 1.5  # height change factor after which the ground cells are resized (and relearnt)


class GroundAnchor:
    """Image cells -> ground cells at the current pose, and the ground cells' slow average.

    :param frame: the tracking stage's geolocator + telemetry (``TrackingStage.ground_frame``).
    :param rows, cols: the APM map's size in cells.
    :param cell_px: the APM's cell size (px).
    :param refresh_px: image motion (px) after which the table is recomputed.
    :param width_px, height_px: the sensor's size (default: ``cols x cell_px``,
        ``rows x cell_px``); a last column or row of cells that is only partly on the sensor
        is put on the ground at the centre of its pixels on the sensor.
    """

    def __init__(self, frame: GroundFrame, rows: int, cols: int, cell_px: int,
                 refresh_px: float, width_px: int | None = None,
                 height_px: int | None = None) -> None:
        self.frame = frame
        self.rows, self.cols = rows, cols
        self.cell_px = cell_px
        self.refresh_px = float(refresh_px)
        geo = frame.geolocator
        self._fx = float(geo.camera.fx_px)
        sensor_w = cols * cell_px if width_px is None else width_px
        sensor_h = rows * cell_px if height_px is None else height_px
        # centre of each cell's pixels on the sensor (pixel i spans [i, i + 1)): a partial
        # last cell (346 px = 86.5 cells of 4) is centred on the pixels it has
        c = np.arange(cols) * cell_px
        r = np.arange(rows) * cell_px
        u = 0.5 * (c + np.minimum(c + cell_px, sensor_w))
        v = 0.5 * (r + np.minimum(r + cell_px, sensor_h))
        uu, vv = np.meshgrid(u, v)
        self._n_xy = geo.normalised(np.stack([uu.ravel(), vv.ravel()], axis=1))
        # per image cell (flat): its ground cell's slot in the toroidal grid (-1: no ground)
        # and the cell's key (x * 2^32 + y), set when the table is refreshed, so the
        # per-package kernels need no modulo
        self.slot = np.full(rows * cols, -1, dtype=np.int64)
        self.key = np.full(rows * cols, _kernels.NO_CELL, dtype=np.int64)
        # power-of-two sides >= _GRID_FACTOR x the map: the kernel wraps with a mask
        self._bits = (math.ceil(math.log2(_GRID_FACTOR * rows)),
                      math.ceil(math.log2(_GRID_FACTOR * cols)))
        n_slots = 1 << (self._bits[0] + self._bits[1])
        self.s_ground = np.zeros(n_slots, dtype=np.float64)
        self.tag = np.full(n_slots, _kernels.NO_CELL, dtype=np.int64)
        self.t_first = np.zeros(n_slots, dtype=np.int64)
        self.t_last = np.zeros(n_slots, dtype=np.int64)
        self.cell_m = 0.0  # set from the first pose above _MIN_ALT_M
        self._alt_ref_m = 0.0
        self.resizes = 0
        self._pose: VehiclePose | None = None
        self.valid = False  # the table is for a usable pose
        self.refreshes = 0
        self.taken_over = 0
        self.no_pose = 0
        self.dirty = True  # the table or an average changed since the last gather

    def _moved_px(self, a: VehiclePose, b: VehiclePose) -> float:
        """Image motion (px) between two poses, to first order: attitude x focal plus
        horizontal travel and height change scaled by focal / height."""
        att = max(abs(a.roll_rad - b.roll_rad), abs(a.pitch_rad - b.pitch_rad),
                  abs(math.remainder(a.yaw_rad - b.yaw_rad, 2 * math.pi)))
        h = max(min(a.alt_m, b.alt_m), 1.0)
        de, dn = latlon_to_enu(a.lat_deg, a.lon_deg, b.lat_deg, b.lon_deg)
        half_diag = 0.5 * math.hypot(self.cols, self.rows) * self.cell_px
        return (att * self._fx * (1.0 + (half_diag / self._fx) ** 2)
                + math.hypot(de, dn) * self._fx / h + abs(a.alt_m - b.alt_m) / h * half_diag)

    def update_table(self, t_us: int) -> bool:
        """Bring the image-to-ground table to the pose at ``t_us``; False without a usable
        pose (the caller then uses the image-cell average)."""
        frame = self.frame
        pose = frame.history.pose_at(t_us) if frame.active else None
        if pose is None or pose.gap_us > frame.geolocator.cfg.max_telemetry_gap_us:
            self.no_pose += 1
            self.valid = False
            return False
        if pose.alt_m < _MIN_ALT_M:
            self.valid = False  # a ground cell would be a few cm: no footprint to learn
            return False
        if self.valid and self._pose is not None and \
                self._moved_px(pose, self._pose) < self.refresh_px:
            return True
        if self.cell_m <= 0.0 or not (self._alt_ref_m / _RESCALE <= pose.alt_m
                                      <= self._alt_ref_m * _RESCALE):
            # first pose, or a climb / descent by half or more (take-off, a new leg): cells
            # one image cell wide at this height, learnt afresh (the grid must span the view)
            self.cell_m = self.cell_px * pose.alt_m / self._fx
            self._alt_ref_m = pose.alt_m
            self.tag[:] = _kernels.NO_CELL
            self.resizes += 1
        R, east, north = frame.geolocator.camera_in_world(pose)
        _kernels.ground_cells(self._n_xy, np.ascontiguousarray(R), east, north, pose.alt_m,
                              frame.geolocator.cos_max_off_nadir, self.cell_m, self._bits[0],
                              self._bits[1], self.slot, self.key)
        self._pose = pose
        self.valid = True
        self.refreshes += 1
        self.dirty = True
        return True

    def gather(self, fallback: F64, out: F64) -> int:
        """Per image cell into ``out`` (rows, cols): the larger of the slow average of the
        ground cell under it and ``fallback`` (the image cell's own average), ``fallback``
        where the ground cell is not known yet."""
        self.dirty = False
        return int(_kernels.gather_ground(self.slot, self.key, self.s_ground, self.tag,
                                          fallback.ravel(), out.ravel()))

    def sample(self, windowed: F64, scale: float, prior: F64, now_us: int, tau_us: int,
               min_tau_us: int, bar_s: F64 | None = None, scene_count: float = 0.0,
               gain: float = 0.0, keep_ratio: float = math.inf,
               salient_fraction: float = 1.0) -> None:
        """One sample of the image cells' windowed counts into their ground cells; a cell
        seen for the first time starts from ``prior`` (the image cell's average). Cells above
        the filter's bar (``bar_s``: the slow average it read, ``scene_count``, ``gain``,
        ``keep_ratio``) learn at ``salient_fraction`` of the rate."""
        self.dirty = True
        bar = prior if bar_s is None else bar_s
        self.taken_over += int(_kernels.update_ground(
            self.slot, self.key, windowed.ravel(), scale, prior.ravel(), now_us, tau_us,
            min_tau_us, self.s_ground, self.tag, self.t_first, self.t_last, bar.ravel(),
            scene_count, gain, keep_ratio, salient_fraction))


def compile_kernels() -> None:
    """Compile (or load) the ground-cell kernels on tiny inputs: a pipeline warmed up without
    a camera model (``payload.warmup``) would otherwise compile them at the first package
    with a pose, mid-flight."""
    slot = np.zeros(1, dtype=np.int64)
    key = np.zeros(1, dtype=np.int64)
    one = np.zeros(1, dtype=np.float64)
    _kernels.ground_cells(np.zeros((1, 2)), np.eye(3), 0.0, 0.0, 20.0, 0.2, 0.25, 1, 1, slot,
                          key)
    _kernels.gather_ground(slot, key, one.copy(), key.copy(), one, one.copy())
    _kernels.update_ground(slot, key, one, 1.0, one, 0, 1, 0, one.copy(), key.copy(),
                           key.copy(), key.copy(), one, 0.0, 2.0, 1.0, 1.0)
