"""Files written whole or not at all (a private helper of the commands that write them)."""

from __future__ import annotations

import os
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path

from payload.errors import PayloadError


@contextmanager
def replaced_when_complete(dst: Path, tag: str,
                           inputs: Sequence[str | Path] = ()) -> Iterator[Path]:
    """Yield a hidden sibling of ``dst`` to write (``.<stem>.<tag><suffix>``: the same
    suffix, since some writers go by it; np.savez appends ".npz" to other names). When the
    block ends without an error it is renamed over ``dst``; in any case it is gone after, so
    a failed write leaves neither a partial ``dst`` nor a half-replaced old one.

    :raises PayloadError: when that sibling is one of ``inputs`` (the file being read):
        writing it would truncate the input, and the clean-up would delete it.
    """
    part = dst.with_name(f".{dst.stem}.{tag}{dst.suffix}")
    for src in inputs:
        if part.exists() and Path(src).exists() and part.samefile(src):
            raise PayloadError(f"{src}: is the temporary file {dst} is written through; "
                               "rename the input, or choose another output name")
    try:
        yield part
        os.replace(part, dst)
    finally:
        part.unlink(missing_ok=True)


def make_folder(folder: Path) -> str | None:
    """Create ``folder`` (and its parents); None when it exists or was made, else why not in
    words for the caller's error (a file in the way, no permission, a read-only disk)."""
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except (FileExistsError, NotADirectoryError) as exc:
        return f"{exc.filename} is a file, not a folder"
    except OSError as exc:
        return str(exc.strerror or exc)
    return None
