"""Atomic writes and safe reads shared by every stage (docs/architecture.md, reliability.md).

Writes: a file is written to a temporary file in its own directory, flushed to disk and
moved into place with ``os.replace``, so a reader (or a crash) sees the old file or the
new one, never half of one. A directory output (a skill, a compile or batch job's output,
a world case) is built in a temporary directory beside its target and published with
:func:`replace_dir`, which swaps it with the old one in one ``renameat2(RENAME_EXCHANGE)``
call where the kernel has it, so a ``kill -9`` at any point leaves the old or the new
complete directory. :func:`clean_stale_siblings` removes what killed writers left
beside a target (their temporary directories); :func:`dir_lock` serialises writers of
one target; :func:`check_output_location` refuses an output path that cannot be written
*before* the work starts.

Reads: :func:`read_npz` is the one reader of ``.npz`` inputs (flow, trajectories): it
refuses a file that is not a zip archive, a corrupt (CRC) archive, an oversize one and
pickled arrays, naming the file.
"""

from __future__ import annotations

import contextlib
import ctypes
import errno
import os
import shutil
import tempfile
import uuid
import zipfile
from collections.abc import Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Any

from strep.errors import StrepInputError

if TYPE_CHECKING:
    import numpy as np

#: An ``.npz`` input whose arrays would take more than this (uncompressed) is refused.
MAX_NPZ_BYTES = 2 * 1024**3


def atomic_write_text(path: str | os.PathLike[str], text: str) -> None:
    """Write ``text`` (UTF-8, ``\\n`` newlines) to ``path`` through a temporary file and
    ``os.replace``. Creates the parent directory; keeps an existing file's permissions
    (a new file gets 0o644)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix=f".{path.name}.", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "w", encoding="utf-8", newline="\n") as fh:
            fh.write(text)
            fh.flush()
            os.fsync(fh.fileno())
        if path.exists():
            os.chmod(tmp, path.stat().st_mode & 0o777)
        else:
            os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        Path(tmp).unlink(missing_ok=True)
        raise


def write_text_output(path: str | os.PathLike[str], text: str, *, what: str) -> None:
    """:func:`atomic_write_text`, with a path that cannot be written reported as bad input
    (StrepInputError naming the file and the reason, exit 2) instead of an ``OSError``."""
    try:
        atomic_write_text(path, text)
    except OSError as exc:
        raise StrepInputError(f"{path}: cannot write the {what}: {exc.strerror or exc}") from None


# --------------------------------------------------------------------------- directories

_RENAME_EXCHANGE = 2
_AT_FDCWD = -100


def _exchange(a: Path, b: Path) -> bool:
    """Atomically swap two existing paths (Linux ``renameat2``); False if unsupported."""
    try:
        fn = ctypes.CDLL(None, use_errno=True).renameat2
    except (AttributeError, OSError):
        return False
    fn.argtypes = [ctypes.c_int, ctypes.c_char_p, ctypes.c_int, ctypes.c_char_p, ctypes.c_uint]
    rc = fn(_AT_FDCWD, os.fsencode(a), _AT_FDCWD, os.fsencode(b), _RENAME_EXCHANGE)
    if rc == 0:
        return True
    err = ctypes.get_errno()
    if err in (errno.ENOSYS, errno.EINVAL, errno.ENOTSUP, errno.EOPNOTSUPP):
        return False
    raise OSError(err, os.strerror(err), str(a))


def replace_dir(tmp: str | os.PathLike[str], final: str | os.PathLike[str]) -> None:
    """Move the finished directory ``tmp`` to ``final`` (same filesystem, usually siblings).

    An existing ``final`` is swapped with ``tmp`` in one atomic exchange, then deleted
    (from ``tmp``'s name). Without kernel support it is first moved aside to
    ``.<name>.old-<pid>-<random>`` and deleted once ``tmp`` is in place; if that move
    fails it is put back (and :func:`clean_stale_siblings` puts it back after a crash
    in between). So ``final`` is always the old directory or the new one, and a failure
    never loses the old one. A writer that put another ``final`` in place meanwhile is
    replaced (the last writer wins, whole).
    """
    tmp, final = Path(tmp), Path(final)
    if not tmp.is_dir():
        raise FileNotFoundError(errno.ENOENT, "no directory to publish", str(tmp))
    for _ in range(8):
        if not final.exists():
            try:
                os.rename(tmp, final)
                return
            except OSError as exc:  # another writer got there first: swap with theirs
                if exc.errno not in (errno.ENOTEMPTY, errno.EEXIST) or not final.exists():
                    raise
        if _exchange(tmp, final):
            shutil.rmtree(tmp, ignore_errors=True)
            return
        old = final.with_name(f".{final.name}.old-{os.getpid()}-{uuid.uuid4().hex[:8]}")
        try:
            os.replace(final, old)
        except FileNotFoundError:
            continue
        try:
            os.replace(tmp, final)
        except BaseException:
            os.replace(old, final)
            raise
        shutil.rmtree(old, ignore_errors=True)
        return
    raise OSError(errno.EBUSY, "could not publish: the target keeps changing", str(final))


def _pid_alive(pid: int) -> bool:
    if pid == os.getpid():
        return True
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def _writer_pid(name: str, marker: str) -> int | None:
    """The pid in ``.<target>.<marker>-<pid>[-...]`` names, else None."""
    tail = name.rsplit(marker, 1)[-1]
    digits = tail.split("-", 1)[0]
    return int(digits) if digits.isdigit() else None


def clean_stale_siblings(final: str | os.PathLike[str]) -> list[Path]:
    """Remove the temporary directories that killed writers left beside ``final``.

    Entries named ``.<name>.tmp-<pid>...``, ``.<name>.old-<pid>...`` and
    ``.<name>.new-...`` whose writer process is gone are removed; a moved-aside
    ``.old-`` directory is put back as ``final`` when ``final`` itself is missing (a
    crash between the two renames of the fallback path), so a good output is never
    lost. Returns the paths removed or restored.
    """
    final = Path(final)
    parent = final.parent
    if not parent.is_dir():
        return []
    done: list[Path] = []
    prefix = f".{final.name}."
    for entry in sorted(parent.iterdir()):
        if not entry.name.startswith(prefix) or not entry.is_dir() or entry.is_symlink():
            continue
        rest = entry.name[len(prefix) :]
        kind = rest.split("-", 1)[0]
        if kind not in ("tmp", "old"):
            continue
        pid = _writer_pid(rest, f"{kind}-")
        if pid is None or _pid_alive(pid):
            continue
        if kind == "old" and not final.exists():
            with contextlib.suppress(OSError):
                os.rename(entry, final)
                done.append(entry)
                continue
        shutil.rmtree(entry, ignore_errors=True)
        done.append(entry)
    return done


@contextlib.contextmanager
def dir_lock(final: str | os.PathLike[str]) -> Iterator[None]:
    """Hold an exclusive ``flock`` on the directory holding ``final`` (blocks until free).

    Serialises the decide-and-publish step of writers of outputs in one folder, so two
    concurrent compiles into one OUT end with one complete output chosen by the rules
    (a failed plan never replaces a good one), never a mix. The lock is on the folder
    itself: no lock file is left behind, and a killed holder's lock dies with it.
    """
    import fcntl

    parent = Path(final).absolute().parent
    parent.mkdir(parents=True, exist_ok=True)
    fd = os.open(parent, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        try:
            yield
        finally:
            fcntl.flock(fd, fcntl.LOCK_UN)
    finally:
        os.close(fd)


def check_output_location(
    out: str | os.PathLike[str], *, what: str = "output directory", inside: bool = False
) -> None:
    """Refuse (StrepInputError, exit 2) an output directory that cannot be created or written.

    Called before the work starts: a path under a regular file, or in a directory this
    process may not write, fails at once with the path and the reason, not after the
    whole compile. The folder that must be writable is ``out``'s parent (outputs are
    built beside ``out`` and renamed into place) or, with ``inside``, ``out`` itself when
    it exists (a batch writes its jobs into it). Creates nothing (the probe is removed).
    """
    out = Path(out).absolute()
    if out.exists() and not out.is_dir():
        raise StrepInputError(f"{out}: the {what} exists and is not a directory")
    probe_in = out if inside and out.is_dir() else out.parent
    while not probe_in.exists():
        probe_in = probe_in.parent
    if not probe_in.is_dir():
        raise StrepInputError(
            f"{out}: cannot create the {what}: {probe_in} is a file, not a directory"
        )
    try:
        probe = tempfile.mkdtemp(prefix=".strep-probe-", dir=probe_in)
    except OSError as exc:
        raise StrepInputError(
            f"{out}: cannot write the {what}: {probe_in}: {exc.strerror or exc}"
        ) from None
    os.rmdir(probe)


# --------------------------------------------------------------------------- npz inputs


def read_npz(
    path: str | os.PathLike[str], *, what: str, max_bytes: int = MAX_NPZ_BYTES
) -> dict[str, np.ndarray]:
    """Every array of an ``.npz`` input, or StrepInputError naming ``path`` and the fault.

    Refused: a missing file, a file that is not a zip archive (e.g. text saved as
    ``.npz``), a corrupt archive (bad CRC, truncated), arrays whose uncompressed size
    exceeds ``max_bytes``, members that are not ``.npy`` arrays and object (pickled)
    arrays. ``what`` names the file's role in messages ("flow file").
    """
    import numpy as np

    p = Path(path)
    if not p.is_file():
        raise StrepInputError(f"{p}: {what} not found")
    try:
        with open(p, "rb") as fh:
            magic = fh.read(4)
    except OSError as exc:
        raise StrepInputError(f"{p}: cannot read the {what}: {exc.strerror or exc}") from None
    if magic[:2] != b"PK":
        raise StrepInputError(
            f"{p}: the {what} is not a readable .npz: not a zip archive (text or another "
            "format saved as .npz?)"
        )
    out: dict[str, Any] = {}
    try:
        with zipfile.ZipFile(p) as zf:
            infos = zf.infolist()
            total = sum(i.file_size for i in infos)
            if total > max_bytes:
                raise StrepInputError(
                    f"{p}: the {what} unpacks to {total / 1e9:.1f} GB; above "
                    f"{max_bytes / 1e9:.1f} GB is refused"
                )
            bad = zf.testzip()
            if bad is not None:
                raise StrepInputError(f"{p}: the {what} is corrupt (bad CRC in {bad})")
            for info in infos:
                if not info.filename.endswith(".npy"):
                    raise StrepInputError(
                        f"{p}: the {what} holds {info.filename!r}, which is not an .npy array"
                    )
                with zf.open(info) as member:
                    arr = np.lib.format.read_array(member, allow_pickle=False)
                out[info.filename[: -len(".npy")]] = arr
    except StrepInputError:
        raise
    except ValueError as exc:
        if "allow_pickle" in str(exc) or "pickled" in str(exc):
            raise StrepInputError(
                f"{p}: the {what} holds an object (pickled) array; strep reads numeric arrays only"
            ) from None
        raise StrepInputError(f"{p}: the {what} holds a malformed array: {exc}") from None
    except (OSError, EOFError, zipfile.BadZipFile, zipfile.LargeZipFile, SyntaxError) as exc:
        raise StrepInputError(f"{p}: the {what} is not a readable .npz: {exc}") from None
    except (NotImplementedError, RuntimeError, KeyError, TypeError, OverflowError) as exc:
        raise StrepInputError(f"{p}: the {what} is not a readable .npz: {exc}") from None
    return out


def read_npy(
    path: str | os.PathLike[str], *, what: str, max_bytes: int = MAX_NPZ_BYTES
) -> np.ndarray:
    """The array of an ``.npy`` input, or StrepInputError naming ``path``: not an ``.npy``
    (no magic), a truncated or malformed header or body, an oversize or object array."""
    import numpy as np

    p = Path(path)
    if not p.is_file():
        raise StrepInputError(f"{p}: {what} not found")
    try:
        with open(p, "rb") as fh:
            if fh.read(6) != b"\x93NUMPY":
                raise StrepInputError(f"{p}: the {what} is not a readable .npy: no .npy header")
            fh.seek(0)
            version = np.lib.format.read_magic(fh)
            if version in ((1, 0), (2, 0)):  # the header, before any allocation
                read_header = (
                    np.lib.format.read_array_header_1_0
                    if version == (1, 0)
                    else np.lib.format.read_array_header_2_0
                )
                shape, _, dtype = read_header(fh)
                if dtype.hasobject:
                    raise StrepInputError(f"{p}: the {what} holds an object (pickled) array")
                if float(np.prod(shape, dtype=np.float64)) * dtype.itemsize > max_bytes:
                    raise StrepInputError(
                        f"{p}: the {what} is larger than {max_bytes / 1e9:.1f} GB"
                    )
            fh.seek(0)
            return np.lib.format.read_array(fh, allow_pickle=False)
    except StrepInputError:
        raise
    except (OSError, ValueError, EOFError, SyntaxError, TypeError, OverflowError) as exc:
        raise StrepInputError(f"{p}: the {what} is not a readable .npy: {exc}") from None
