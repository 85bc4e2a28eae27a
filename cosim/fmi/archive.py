"""Checked reading of the zip archives a user hands over (FMUs, SSPs).

Nothing is opened that is not a regular file (a FIFO blocks ``open`` for
ever, ``/dev/zero`` reads without end), and nothing is written before the
whole member list was checked: every name stays inside the extraction
folder, no name occurs twice (a zip may hold two members of one name and
tools disagree on which one counts), and the declared sizes stay within
limits on the total and on the compression ratio (a zip bomb is a few
kilobytes that expand to gigabytes).  The limits are generous and set by
the environment variables :data:`MAX_BYTES_VAR` and :data:`MAX_RATIO_VAR`.
"""
from __future__ import annotations

import os
import re
import shutil
import stat
import zipfile
import zlib
from pathlib import Path, PurePosixPath
from typing import BinaryIO

from ..errors import CosimError

#: total uncompressed size an extraction may write, in bytes
MAX_BYTES_VAR = "AUV_MAX_EXTRACT_BYTES"
DEFAULT_MAX_BYTES = 2 << 30
#: largest uncompressed / compressed size of one member above RATIO_FLOOR bytes
MAX_RATIO_VAR = "AUV_MAX_EXTRACT_RATIO"
DEFAULT_MAX_RATIO = 200.0
#: small members may compress far better than any binary or source file
#: (a file of one repeated line): only larger ones are held to the ratio
RATIO_FLOOR = 1 << 20

_CHUNK = 1 << 20


class ArchiveError(CosimError):
    """An archive that is not a regular file, not a readable zip, or that
    would write outside its folder or more than the limits allow."""


def _kind(mode: int) -> str:
    for test, kind in ((stat.S_ISDIR, "a directory"), (stat.S_ISFIFO, "a FIFO (named pipe)"),
                       (stat.S_ISCHR, "a character device"), (stat.S_ISBLK, "a block device"),
                       (stat.S_ISSOCK, "a socket")):
        if test(mode):
            return kind
    return "not a regular file"


def regular_file(path: Path, what: str = "archive") -> os.stat_result:
    """``os.stat`` of ``path`` (symbolic links followed), refusing anything
    but a regular file before it is opened."""
    try:
        st = os.stat(path)
    except FileNotFoundError:
        raise ArchiveError(f"{path}: the {what} file does not exist") from None
    except OSError as exc:
        raise ArchiveError(f"{path}: cannot read the {what} file ({exc.strerror})") from None
    if not stat.S_ISREG(st.st_mode):
        raise ArchiveError(f"{path} is {_kind(st.st_mode)}, not a regular file: give the "
                           f"{what} as a file (a zip archive)")
    return st


def _limit(var: str, default: float, kind: type) -> float:
    text = os.environ.get(var)
    if text is None or not text.strip():
        return default
    try:
        value = kind(text)
    except ValueError:
        value = None
    if value is None or not value > 0:
        raise ArchiveError(f"environment variable {var}={text!r} is not a positive "
                           f"{'integer' if kind is int else 'number'} (unset it for the "
                           f"default, {default:.15g})")
    return value


def max_bytes() -> int:
    """The limit on what one extraction may write: ``$AUV_MAX_EXTRACT_BYTES`` or 2 GiB."""
    return int(_limit(MAX_BYTES_VAR, DEFAULT_MAX_BYTES, int))


def max_ratio() -> float:
    """The limit on one member's compression ratio: ``$AUV_MAX_EXTRACT_RATIO`` or 200."""
    return _limit(MAX_RATIO_VAR, DEFAULT_MAX_RATIO, float)


def _parts(name: str) -> tuple[str, ...]:
    return tuple(p for p in PurePosixPath(name.replace("\\", "/")).parts if p not in ("", "."))


def _escape_reason(info: zipfile.ZipInfo) -> str | None:
    name = info.filename
    if name.startswith(("/", "\\")) or re.match(r"^[A-Za-z]:", name):
        return "it is an absolute path"
    if ".." in _parts(name):
        return "it climbs out with '..'"
    if stat.S_ISLNK(info.external_attr >> 16):
        return "it is a symbolic link"
    return None


def open_zip(path: Path, what: str = "archive", source: BinaryIO | None = None) -> zipfile.ZipFile:
    """The zip archive at ``path`` (a regular file), opened; ``source``: the
    file already opened from ``path``, read instead of opening it again (so
    that what was read before is what is extracted)."""
    st = regular_file(path, what) if source is None else os.fstat(source.fileno())
    try:
        zf = zipfile.ZipFile(path if source is None else source)
    except Exception as exc:  # noqa: BLE001 - a damaged central directory surfaces as many types
        raise ArchiveError(f"{path} is not a readable {what} (a zip archive): "
                           f"{type(exc).__name__}: {exc}") from None
    first = min((i.header_offset for i in zf.infolist()), default=0)
    if first != 0:
        # the directory found is not the file's own: a truncated archive ends
        # inside a member that is itself a zip (an FMU in an SSP)
        zf.close()
        raise ArchiveError(f"{path} is not a readable {what}: it is cut short or damaged (its "
                           f"{st.st_size} bytes end inside a member; the directory found "
                           f"there is an archive inside it); copy the {what} again")
    return zf


def check_members(zf: zipfile.ZipFile, path: Path, what: str = "archive") -> list[zipfile.ZipInfo]:
    """The members of ``zf`` once every name, the duplicates and the sizes
    were checked (nothing is read or written)."""
    infos = zf.infolist()
    seen: set[tuple[str, ...]] = set()
    for info in infos:
        why = _escape_reason(info)
        if why:
            raise ArchiveError(f"{path}: archive member {info.filename!r} would be written outside "
                               f"the extraction folder ({why}); the {what} was refused and "
                               f"nothing was extracted: rebuild it with member paths relative to "
                               f"its root")
        key = _parts(info.filename)
        if key in seen and not info.is_dir():
            raise ArchiveError(f"{path}: member {info.filename!r} occurs twice in the {what} "
                               f"(tools disagree on which copy counts, so it was refused): "
                               f"rebuild it with each member written once")
        seen.add(key)
    # zipfile never returns more than a member's declared size (a lying
    # header fails its CRC instead), so the declared sizes bound the writing
    limit = max_bytes()
    total = sum(i.file_size for i in infos)
    if total > limit:
        raise ArchiveError(f"{path}: extracting the {what} would write {total} bytes, over the "
                           f"limit of {limit} bytes; if it is trusted, raise the limit with the "
                           f"environment variable {MAX_BYTES_VAR}=<bytes> "
                           f"(e.g. {MAX_BYTES_VAR}={2 * total})")
    ratio_limit = max_ratio()
    for info in infos:
        if info.file_size > RATIO_FLOOR:
            ratio = info.file_size / max(info.compress_size, 1)
            if ratio > ratio_limit:
                raise ArchiveError(
                    f"{path}: member {info.filename!r} expands {ratio:.0f} times "
                    f"({info.compress_size} bytes to {info.file_size}), over the compression "
                    f"ratio limit of {ratio_limit:g} (the mark of a zip bomb); if the {what} "
                    f"is trusted, raise the limit with the environment variable "
                    f"{MAX_RATIO_VAR}=<ratio> (e.g. {MAX_RATIO_VAR}={ratio * 2:.0f})")
    return infos


def member_names(path: Path, what: str = "archive") -> list[str]:
    """The checked member names of the archive at ``path``."""
    with open_zip(path, what) as zf:
        return [i.filename for i in check_members(zf, path, what)]


def extract_checked(path: Path, dest: Path, what: str = "archive",
                    source: BinaryIO | None = None) -> list[Path]:
    """Extract the archive at ``path`` (read from ``source``, the file opened
    from it, if given) into the existing folder ``dest`` after
    :func:`check_members`; returns the files written.  A damaged member (bad
    CRC, truncated data) raises :class:`ArchiveError` naming it; what was
    written by then stays in ``dest`` for the caller to remove."""
    dest = Path(dest).resolve()
    with open_zip(path, what, source) as zf:
        infos = check_members(zf, path, what)
        written: list[Path] = []
        for info in infos:
            target = dest.joinpath(*_parts(info.filename)) if _parts(info.filename) else dest
            if not target.resolve().is_relative_to(dest):
                raise ArchiveError(f"{path}: archive member {info.filename!r} would be written "
                                   f"outside the extraction folder (it resolves to "
                                   f"{target.resolve()})")
            try:
                if info.is_dir():
                    target.mkdir(parents=True, exist_ok=True)
                    continue
                target.parent.mkdir(parents=True, exist_ok=True)
                with zf.open(info) as src, open(target, "xb") as dst:
                    shutil.copyfileobj(src, dst, _CHUNK)
            except (zipfile.BadZipFile, zlib.error, EOFError) as exc:
                raise ArchiveError(f"{path}: member {info.filename!r} is damaged "
                                   f"({type(exc).__name__}: {exc}); the {what} is corrupt or "
                                   f"truncated: copy it again or rebuild it") from None
            except OSError as exc:
                raise ArchiveError(f"{path}: extracting member {info.filename!r} to {target} "
                                   f"failed ({exc.strerror or exc})") from None
            except (RuntimeError, NotImplementedError) as exc:  # encrypted, unknown compression
                raise ArchiveError(f"{path}: member {info.filename!r} cannot be extracted "
                                   f"({exc})") from None
            written.append(target)
    return written
