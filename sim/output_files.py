"""Result files written atomically: a unique temporary file beside the target, renamed into place.

Readers never see a half-written file; two writers of one path never share a temporary file (the
last rename wins, whole); the file gets the mode a plain ``open`` would give it (0o666 less the
umask), or keeps the mode of the file it replaces; after any error nothing is left behind.
Every package may import this module: it depends on the standard library only.
"""

from __future__ import annotations

import csv
import json
import os
import stat
import tempfile
from collections.abc import Iterator, Mapping, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import IO, Any

_MODES = ("w", "wb")


def current_umask() -> int:
    """The process's umask, read without changing it (Linux's /proc), else by a set-and-restore."""
    try:
        with open("/proc/self/status", encoding="ascii") as status:
            for line in status:
                if line.startswith("Umask:"):
                    return int(line.split()[1], 8)
    except (OSError, ValueError, IndexError):
        pass
    mask = os.umask(0o077)
    os.umask(mask)
    return mask


def _final_mode(target: Path) -> int:
    try:
        return stat.S_IMODE(os.stat(target).st_mode) & 0o777
    except FileNotFoundError:
        return 0o666 & ~current_umask()


@contextmanager
def atomic_output(path: str | os.PathLike[str], mode: str = "w", *, make_dirs: bool = True) -> Iterator[IO[Any]]:
    """Open a unique temporary file beside ``path`` (text in UTF-8 for ``"w"``, bytes for ``"wb"``).

    On success the data is flushed to disk and renamed over ``path``; on any error the temporary
    file is removed and ``path`` is untouched. ``make_dirs`` creates missing parent folders first.
    """
    if mode not in _MODES:
        raise ValueError(f"atomic_output mode must be one of {', '.join(_MODES)}, not {mode!r}")
    target = Path(path)
    if make_dirs:
        target.parent.mkdir(parents=True, exist_ok=True)
    final_mode = _final_mode(target)
    try:
        fd, temporary = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as error:
        raise _about(target, error) from None
    try:
        with os.fdopen(fd, mode, **({} if "b" in mode else {"encoding": "utf-8"})) as handle:
            yield handle
            handle.flush()
            os.fchmod(handle.fileno(), final_mode)
            os.fsync(handle.fileno())
        os.replace(temporary, target)
    except OSError as error:
        Path(temporary).unlink(missing_ok=True)
        raise _about(target, error) from None
    except BaseException:
        Path(temporary).unlink(missing_ok=True)
        raise


def _about(target: Path, error: OSError) -> OSError:
    """The same error, naming the file the user asked for rather than its temporary stand-in."""
    return type(error)(error.errno, error.strerror or str(error), str(target))


def write_bytes(path: str | os.PathLike[str], data: bytes) -> None:
    with atomic_output(path, "wb") as handle:
        handle.write(data)


def write_json(path: str | os.PathLike[str], data: Any) -> None:
    """``data`` as JSON indented by one space, with a final newline; serialised before the file is opened."""
    text = json.dumps(data, indent=1) + "\n"
    with atomic_output(path) as handle:
        handle.write(text)


def _flat(row: Mapping[str, Any], prefix: str = "") -> dict[str, Any]:
    """Nested objects become ``outer.inner`` columns; lists and booleans their JSON text; null an empty cell."""
    out: dict[str, Any] = {}
    for key, value in row.items():
        name = f"{prefix}{key}"
        if isinstance(value, Mapping):
            out.update(_flat(value, f"{name}."))
        elif isinstance(value, list | tuple | bool):
            out[name] = json.dumps(value, separators=(",", ":"))  # true/false as in the JSON
        else:
            out[name] = "" if value is None else value
    return out


def write_csv(path: str | os.PathLike[str], rows: Sequence[Mapping[str, Any]]) -> None:
    """``rows`` as a CSV file (written atomically): the union of their keys as columns, in first-seen order.

    A nested object becomes one column per inner key (``messages.total``), a list its JSON text,
    null an empty cell; a row without some column leaves it empty.
    """
    flat = [_flat(r) for r in rows]
    columns = list(dict.fromkeys(k for r in flat for k in r))
    with atomic_output(path, "w") as handle:
        writer = csv.DictWriter(handle, fieldnames=columns, restval="", lineterminator="\n")
        writer.writeheader()
        writer.writerows(flat)
