"""Changing several files of a dataset as one unit: after a kill at any point the dataset is its
old state or its new state, whole (`coquad check` passes on either).

No single rename covers an edit that touches a scene's `queries.json`, its annotations and the
manifest, so the edit is journalled:

1. the journal `<root>/.coquad-transaction.json` is written (atomically) in state "prepare",
   listing every staged file and its final path, and every file to remove;
2. each new file is written at its staged path, a dot-name beside its final path
   (`.<name>.coquad-txn`, or in the nearest existing folder when its own is yet to be made:
   invisible to readers, the manifest and `coquad check`);
3. the journal is rewritten in state "commit" — the commit point;
4. the staged files are renamed over their final paths, the removed files unlinked;
5. the journal is deleted.

`recover_pending(root)` finishes an interrupted edit: a "commit" journal is rolled forward
(steps 4–5, each idempotent), a "prepare" one rolled back (its staged files deleted: the old
state was never touched). Every path involved is deterministic, so nothing is left behind.
Writers hold an exclusive `flock` on the root folder, so a reader's recovery never races a live
writer.
"""

from __future__ import annotations

import contextlib
import json
import os
from collections.abc import Iterator
from pathlib import Path, PurePosixPath

from coquad.dataset.records import DatasetError

JOURNAL = ".coquad-transaction.json"
JOURNAL_FORMAT = "coquad-transaction/1"
STAGED_SUFFIX = ".coquad-txn"


_UMASK = os.umask(0o022)  # reading the umask means setting it: once, at import, as coquad.io does
os.umask(_UMASK)
_FILE_MODE = 0o666 & ~_UMASK  # staged files get the permissions of any other dataset file


def _journal_tmp(root: Path) -> Path:
    return root / (JOURNAL + ".tmp")


def staged_path(root: Path, final_rel: str) -> str:
    """The staged name of a final file (relative to the root): a dot-name in its folder, or, where
    that folder does not exist yet, in the nearest one that does (`.masks~q1.json.coquad-txn`),
    so that a kill before the commit point leaves no new folder behind."""
    parts = PurePosixPath(final_rel).parts
    k = len(parts) - 1
    while k > 0 and not (root / PurePosixPath(*parts[:k])).is_dir():
        k -= 1
    return str(PurePosixPath(*parts[:k], f".{'~'.join(parts[k:])}{STAGED_SUFFIX}"))


def _safe_rel(root: Path, rel: object, where: str) -> Path:
    """A journal path as an absolute path inside `root`; a path that leaves it is refused (a
    planted journal must not rename files elsewhere)."""
    if not isinstance(rel, str) or not rel:
        raise DatasetError(f"{where}: a path must be a non-empty string")
    p = PurePosixPath(rel)
    if p.is_absolute() or ".." in p.parts or "\\" in rel:
        raise DatasetError(f"{where}: unsafe path {rel!r}")
    return root / p


def _fsync_dir(path: Path) -> None:
    # a rename is durable once its folder is synced (power loss; a kill needs no sync)
    with contextlib.suppress(OSError):
        fd = os.open(path, os.O_RDONLY)
        try:
            os.fsync(fd)
        finally:
            os.close(fd)


def _write_durable(path: Path, data: bytes) -> None:
    """Write `data` at exactly `path` (no temporary name: the path itself is the staged one)."""
    fd = os.open(path, os.O_WRONLY | os.O_CREAT | os.O_TRUNC, _FILE_MODE)
    try:
        view = memoryview(data)
        while view:
            n = os.write(fd, view)
            view = view[n:]
        os.fsync(fd)
    finally:
        os.close(fd)


def _write_journal(root: Path, journal: dict) -> None:
    tmp = _journal_tmp(root)
    _write_durable(tmp, (json.dumps(journal, indent=1, sort_keys=True) + "\n").encode())
    os.replace(tmp, root / JOURNAL)
    _fsync_dir(root)


@contextlib.contextmanager
def dataset_lock(root: str | os.PathLike) -> Iterator[None]:
    """An exclusive `flock` on the dataset root folder (released when the process dies), held by a
    writer for its whole edit and by a recovery; a no-op where `fcntl` is missing."""
    try:
        import fcntl
    except ImportError:  # not POSIX: no lock, recovery still works after a crash
        yield
        return
    fd = os.open(root, os.O_RDONLY)
    try:
        fcntl.flock(fd, fcntl.LOCK_EX)
        yield
    finally:
        os.close(fd)  # closing the descriptor releases the lock


def _read_journal(root: Path) -> dict:
    p = root / JOURNAL
    try:
        j = json.loads(p.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as e:
        raise DatasetError(f"{p}: unreadable journal of an interrupted write ({e})") from None
    if not isinstance(j, dict) or j.get("format") != JOURNAL_FORMAT or j.get("state") not in ("prepare", "commit"):
        raise DatasetError(f"{p}: not a {JOURNAL_FORMAT} journal in state 'prepare' or 'commit'")
    if not isinstance(j.get("renames"), list) or not isinstance(j.get("removes"), list):
        raise DatasetError(f"{p}: 'renames' and 'removes' must be lists")
    for i, r in enumerate(j["renames"]):
        if not (isinstance(r, list) and len(r) == 2):
            raise DatasetError(f"{p}: renames[{i}] must be [staged, final]")
        staged = _safe_rel(root, r[0], f"{p}: renames[{i}]")
        _safe_rel(root, r[1], f"{p}: renames[{i}]")
        if not staged.name.startswith(".") or not staged.name.endswith(STAGED_SUFFIX):
            raise DatasetError(f"{p}: renames[{i}]: {r[0]!r} is not a staged name (.NAME{STAGED_SUFFIX})")
    for i, r in enumerate(j["removes"]):
        _safe_rel(root, r, f"{p}: removes[{i}]")
    return j


def _roll_forward(root: Path, j: dict) -> None:
    """Steps 4–5; each step can be repeated (a staged file already renamed is simply absent)."""
    touched = set()
    for staged_rel, final_rel in j["renames"]:
        staged, final = root / staged_rel, root / final_rel
        if staged.exists():
            final.parent.mkdir(parents=True, exist_ok=True)
            os.replace(staged, final)
            touched.add(final.parent)
    for rel in j["removes"]:
        p = root / rel
        with contextlib.suppress(FileNotFoundError):
            p.unlink()
        touched.add(p.parent)
    for d in sorted(touched):
        _fsync_dir(d)
    (root / JOURNAL).unlink()
    _fsync_dir(root)


def _roll_back(root: Path, j: dict | None) -> None:
    for staged_rel, _ in (j or {}).get("renames", []):
        with contextlib.suppress(FileNotFoundError):
            (root / staged_rel).unlink()
    with contextlib.suppress(FileNotFoundError):
        (root / JOURNAL).unlink()


def _recover_locked(root: Path) -> bool:
    """`recover_pending` for a caller that holds `dataset_lock(root)`."""
    did = False
    tmp = _journal_tmp(root)
    if tmp.exists():  # a journal that was being written: its edit had not started
        tmp.unlink()
        did = True
    if not (root / JOURNAL).exists():
        return did
    j = _read_journal(root)
    if j["state"] == "commit":
        _roll_forward(root, j)
    else:
        _roll_back(root, j)
    return True


def recover_pending(root: str | os.PathLike) -> bool:
    """Finish an edit of the dataset at `root` that a kill interrupted (module docstring).

    Returns True when there was one (rolled forward from a "commit" journal, or rolled back from
    a "prepare" one), False when there was nothing to do — the usual case, two `stat`s and no
    lock. Raises `DatasetError` (one line) when a committed edit cannot be completed (a
    read-only dataset, a malformed journal); a "prepare" journal that cannot be cleaned up is
    left alone, since the old state it protects is intact.
    """
    root = Path(root)
    if not (root / JOURNAL).exists() and not _journal_tmp(root).exists():
        return False
    try:
        with dataset_lock(root):  # waits for a writer that is still running
            return _recover_locked(root)
    except DatasetError:
        raise
    except OSError as e:
        j = root / JOURNAL
        with contextlib.suppress(DatasetError, OSError):
            if j.exists() and _read_journal(root)["state"] == "prepare":
                return False  # only leftovers of an edit that never committed: the data are whole
        raise DatasetError(
            f"{j}: an interrupted write of this dataset cannot be completed "
            f"({e.strerror or e}{': ' + str(e.filename) if e.filename else ''}); rerun with write access"
        ) from None


class Transaction:
    """Stage files, then `commit()` them as one unit (module docstring); used inside
    `dataset_lock(root)`. Paths are relative to the root, POSIX-style."""

    def __init__(self, root: str | os.PathLike):
        self.root = Path(root)
        self._new: dict[str, bytes] = {}  # in the order given: the order of the renames
        self._removes: list[str] = []

    def write(self, rel: str, data: bytes) -> None:
        _safe_rel(self.root, rel, "transaction")
        self._new[rel] = bytes(data)

    def remove(self, rel: str) -> None:
        _safe_rel(self.root, rel, "transaction")
        self._removes.append(rel)

    def commit(self) -> None:
        """Steps 1–5 of the module docstring. On an exception before the commit point the staged
        files are removed; after it the edit is completed by the next `recover_pending`."""
        if set(self._new) & set(self._removes):
            raise DatasetError("transaction: a path is both written and removed")
        renames = [[staged_path(self.root, rel), rel] for rel in self._new]
        journal = {"format": JOURNAL_FORMAT, "state": "prepare", "renames": renames, "removes": self._removes}
        _write_journal(self.root, journal)
        try:
            for staged_rel, final_rel in renames:
                _write_durable(self.root / staged_rel, self._new[final_rel])
            _fsync_dir(self.root)
            _write_journal(self.root, {**journal, "state": "commit"})
        except BaseException:
            with contextlib.suppress(OSError):
                _roll_back(self.root, journal)
            raise
        committed = {**journal, "state": "commit"}
        try:
            _roll_forward(self.root, committed)
        except BaseException:
            # Ctrl-C / SIGTERM or an error half-way: finish now if we can (every step repeats
            # safely), else the journal stays for the next `recover_pending`
            with contextlib.suppress(Exception):
                _roll_forward(self.root, committed)
            raise
