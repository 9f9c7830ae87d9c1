"""``payload convert IN OUT``: any readable input (or the simulator) to any writable format.

When the input has ground truth (the simulator, or a file with a sidecar), the output gets
a ``<OUT>.truth.json`` sidecar so the converted flight replays with its truth.

A damaged input (cut mid-packet, a camera timestamp reset, a jump ahead past
``source.max_gap_s``, which ``--set`` changes for a file input too) fails the conversion and
writes nothing, unless ``partial`` is given: then every event before the damage is converted
and the damage is reported with the count.

An MCAP output records a config (metadata ``uas_payload.config``) as ``payload run``'s log
does: the simulator's resolved config, or an input log's own; a file's has none (empty).

The output (and its sidecar) gets the input's recording info without the counters of the
conversion's own read (``sidecar.READ_COUNTERS``: ``imu_samples``, ``imu_after_last_event``
...): they describe that read, and every read of the output counts its own.
"""

from __future__ import annotations

import functools
from collections.abc import Callable, Iterable, Iterator
from dataclasses import dataclass
from pathlib import Path

from payload._files import make_folder, replaced_when_complete
from payload.config import config_to_json, config_to_toml, load_config
from payload.config._loader import toml_string
from payload.errors import CorruptFileError, SourceError
from payload.events import EventBatch, Sensor
from payload.records import RecordingInfo, TelemetrySample, TruthSample
from payload.sources.base import Source
from payload.sources.file_base import FileSource
from payload.sources.formats.mcap_events import McapSource, write_mcap
from payload.sources.registry import detect_format, writer_for
from payload.sources.sidecar import sidecar_path, without_read_counters, write_sidecar


def _open_input(spec: str, config: Path | None, overrides: list[str]
                ) -> tuple[Source, tuple[str, str] | None]:
    """The source, and the config (TOML, JSON) an MCAP output records: the simulator's
    resolved config (as ``payload run`` writes it: a score of the log reads its
    ``[scoring]``, a reader its seed), a log's own, else None (a file has none)."""
    if spec == "sim":
        from payload.sources.sim import SimSource

        sim_cfg = load_config(config, overrides)
        return SimSource(sim_cfg.sim), (config_to_toml(sim_cfg), config_to_json(sim_cfg))
    # a file: its [source] settings still apply (source.max_gap_s, which the damage report
    # of a jump ahead tells to set), and the input is its source.path
    cfg = load_config(config, [*overrides, f"source.path={toml_string(spec)}"])
    fmt = detect_format(spec)
    src = fmt.open(Path(spec))
    if isinstance(src, FileSource):
        src.max_gap_us = int(cfg.source.max_gap_s * 1e6)
    if isinstance(src, McapSource) and src.reader.config_toml:
        return src, (src.reader.config_toml, src.reader.config_json)
    return src, None


def _check_output(spec: str, out: Path, force: bool) -> None:
    """Never destroy a recording: the input itself (writing it truncated the file being
    read: a 1.2 MB AEDAT4 left 773 bytes) or, without ``force``, any existing file (swapped
    arguments), the ground-truth sidecar ``OUT.truth.json`` included: the conversion writes
    it, or with ``force`` removes one that would lend the new events the old truth."""
    if not out.exists():
        side = sidecar_path(out)
        if side.exists() and not force:
            raise SourceError(f"{side}: exists (the ground truth of an earlier {out.name}?); "
                              "give --force to replace it")
        return
    if out.is_dir():
        raise SourceError(f"{out}: is a directory; give the output file's name")
    if spec != "sim" and Path(spec).exists() and out.samefile(spec):
        raise SourceError(f"{out}: is the input; write the conversion to another file")
    if not force:
        raise SourceError(f"{out}: exists; give --force to replace it")


@dataclass(frozen=True)
class ConvertResult:
    events: int
    damage: CorruptFileError | None = None  # with ``partial``: where the input stopped
    imu_samples: int = 0  # the camera's IMU samples of the input
    imu_carried: bool = False  # the output format keeps them (``FileWriter.keeps_imu``)


def convert(spec: str, out: Path, config: Path | None = None,
            overrides: list[str] | None = None, force: bool = False,
            partial: bool = False) -> ConvertResult:
    """Convert ``spec`` (a path, or ``sim``) to ``out``.

    The output is written to a temporary file beside ``out`` and renamed over it only when
    complete: a failed conversion (a corrupt input, a full disk) leaves no partial file and
    an existing ``out`` (with ``force``) as it was. With ``partial``, damage in the input
    ends the input there instead: the events before it are written, and the result says
    where it was.
    """
    writer = writer_for(out)  # fail on an unknown output format before reading anything
    _check_output(spec, out, force)
    src, recorded = _open_input(spec, config, overrides or [])
    write: Callable[[Path, Iterable[EventBatch], Sensor, RecordingInfo], int] = writer.write
    if recorded is not None and writer.name == "mcap":
        write = functools.partial(write_mcap, config_toml=recorded[0], config_json=recorded[1])
    truth: list[TruthSample] = []
    telemetry: list[TelemetrySample] = []
    n_imu = [0]

    damage: list[CorruptFileError] = []

    def collect(batches: Iterator[EventBatch]) -> Iterator[EventBatch]:
        try:
            for b in batches:
                truth.extend(b.truth)
                telemetry.extend(b.telemetry)
                n_imu[0] += len(b.imu)
                yield b
        except CorruptFileError as exc:  # every event before it was yielded
            if not partial:
                raise
            damage.append(exc)
        except OSError as exc:  # the input's disk: not to be blamed on the output below
            raise SourceError(f"{spec}: cannot be read: {exc.strerror or exc}") from None

    try:
        if isinstance(src, McapSource) and out.exists():
            # a later file of a rotated input log is IN too: replacing it cut the log there
            # (the files after it no longer read as its parts)
            for part in src.reader.paths[1:]:
                if out.samefile(part):
                    raise SourceError(f"{out}: is part of the input log {spec}; write the "
                                      "conversion to another file")
        why = make_folder(out.parent)
        if why is not None:
            raise SourceError(f"{out}: cannot create its folder {out.parent}: {why}")
        try:
            side = sidecar_path(out)
            keep_side = False
            with replaced_when_complete(out, "converting",
                                        inputs=() if spec == "sim" else (spec,)) as part:
                n = write(part, collect(iter(src)), src.sensor, without_read_counters(src.info))
                keep_side = bool(truth or telemetry or src.info.camera is not None)
                if keep_side:
                    # before OUT is replaced: a sidecar that cannot be written (a full disk)
                    # fails the conversion with the old OUT and its truth kept, instead of new
                    # events left with a cut or an old truth file (the read's counters in
                    # src.info are left out by write_sidecar)
                    write_sidecar(side, src.info, truth, telemetry)
            if not keep_side:  # one left by what --force replaced would give these events its truth
                side.unlink(missing_ok=True)
        except OSError as exc:  # no permission, disk full
            raise SourceError(f"{out}: cannot be written: {exc.strerror or exc}") from None
    finally:
        src.close()
    return ConvertResult(n, damage[0] if damage else None, n_imu[0],
                         writer.keeps_imu)
