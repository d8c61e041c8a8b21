"""Writing outputs so that nothing is ever half-written: temporary file or folder, then rename."""

from __future__ import annotations

import contextlib
import glob
import json
import math
import os
import shutil
import signal
import sys
import tempfile
import threading
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

from fleetform._text import first_few
from fleetform.errors import InputError

__all__ = [
    "OUT_MARK",
    "DuplicateKeyError",
    "STOP_SIGNALS",
    "atomic_dir",
    "check_distinct",
    "check_not_an_input",
    "check_out_dir",
    "check_outputs",
    "check_suffix",
    "check_writable",
    "figure_format",
    "check_one_from_stdin",
    "check_one_on_stdout",
    "exit_on_signals",
    "is_stdout",
    "picture_suffix",
    "read_json",
    "unique_keys",
    "write_bytes_atomic",
    "write_json_atomic",
]


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def _target(path: Path) -> Path:
    """Where writing ``path`` lands: through symbolic links to their final target."""
    return Path(os.path.realpath(path))


def _special(path: Path) -> bool:
    """An existing path that is not a regular file or a folder: a device (/dev/stdout, /dev/null),
    a FIFO, a socket. Such a path is written into, never replaced."""
    return path.exists() and not path.is_file() and not path.is_dir()


def _probe(folder: Path, shown: Path) -> None:
    """Raise InputError unless a file can really be created in ``folder``, which must exist: an
    output's missing folders are not made (a typo in a folder's name would otherwise make a new
    tree and write there, and say nothing). A test file is created and removed: permission bits
    alone mislead (root, /proc)."""
    if not folder.exists():
        missing = Path(shown).parent if not Path(shown).parent.exists() else folder
        raise InputError(f"{shown}: cannot write there (folder {missing} does not exist)")
    try:
        if not folder.is_dir():
            raise NotADirectoryError(20, "Not a directory")
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".fleetform-", suffix=".probe")
        os.close(fd)
        os.unlink(probe)
    except OSError as exc:
        raise InputError(f"{shown}: cannot write there ({exc.strerror or exc})") from None


def is_stdout(path: Path | None) -> bool:
    """``-``: the output goes to standard output."""
    return path is not None and str(path) == "-"


def check_one_on_stdout(**outputs: Path | bool | None) -> bool:
    """InputError when more than one document would go to standard output; else whether one does.

    Each keyword names an option (``o`` for ``-o``, ``json`` for ``--json``, ``save_scene`` for
    ``--save-scene``) and gives its path (``-``: standard output; None: not given) or, for a flag
    that prints a document (``--json``), whether it was given. When one does, standard output
    holds that document alone, a picture's bytes or a JSON text alike: the command writes every
    line meant for a person to stderr (``typer.echo(line, err=True)``), whichever output it is
    about.
    """
    on = [
        ("-o" if k == "o" else "--" + k.replace("_", "-"))
        for k, v in outputs.items()
        if (v if isinstance(v, bool) else is_stdout(v))
    ]
    if len(on) > 1:
        shown = " and ".join(n if n == "--json" else f"{n} -" for n in on)
        raise InputError(f"{shown}: only one of them can go to standard output")
    return bool(on)


def check_writable(path: Path) -> None:
    """Raise InputError unless the file ``path`` can be written: a file can be created where it
    lands (through symbolic links; its folder must exist), or it is a device or FIFO that opens
    for writing, or it is ``-`` (standard output)."""
    if is_stdout(path):
        return
    path = Path(path)
    target = _target(path)
    if target.is_dir():
        raise InputError(f"{path}: is a folder, expected a file name")
    if _special(target):
        if not os.access(target, os.W_OK):
            raise InputError(f"{path}: cannot write there (permission denied)")
        return
    _probe(target.parent, path)


def check_outputs(*paths: Path | None) -> None:
    """`check_distinct` and `check_writable` for the output files a command was given (None: not
    given), before any work, so that a command writes all of them or none."""
    check_distinct(*paths)
    for path in paths:
        if path is not None:
            check_writable(path)


# Every output folder holds this file: fleetform wrote the folder, and a later --out may replace
# it whole. A folder without it is someone's own (a typo like `--out ~`) and is never replaced.
OUT_MARK = ".fleetform-out"
_MARK_TEXT = "written by fleetform: a later run given this folder as --out replaces it whole\n"
# ... followed by the files the run wrote, one per line: a later run replaces the folder only
# while it holds no other file (a file of the user's own is never deleted with it)
_MARK_FILES = "unless it holds a file not listed below (the files fleetform wrote):\n"


def _files_in(folder: Path) -> list[str]:
    """The files under ``folder`` (symbolic links included, not followed) and its folders (a
    trailing ``/``: an empty one of the user's is theirs too), as relative POSIX paths, sorted;
    the mark itself left out."""
    found = []
    for root, dirs, files in os.walk(folder):
        here = Path(root).relative_to(folder)
        links = [d for d in dirs if os.path.islink(os.path.join(root, d))]
        for name in [*files, *links]:
            found.append((here / name).as_posix())
        found += [f"{(here / d).as_posix()}/" for d in dirs if d not in links]
    return sorted(f for f in found if f != OUT_MARK)


def _mark_text(folder: Path) -> str:
    return _MARK_TEXT + _MARK_FILES + "".join(f"{f}\n" for f in _files_in(folder))


def _not_written(target: Path) -> list[str]:
    """The files in the fleetform folder ``target`` that its mark does not list (none for a
    mark of a version that listed no files: such a folder is replaced whole, as it then was)."""
    try:
        text = (target / OUT_MARK).read_text(errors="surrogateescape")
    except OSError:
        return []
    head, sep, listed = text.partition(_MARK_FILES)
    if not sep:
        return []
    written = set(listed.splitlines())
    # a folder holding a file written is written too (marks of the first version listed files)
    written |= {f"{parent.as_posix()}/" for f in written for parent in Path(f).parents[:-1]}
    return [f for f in _files_in(target) if f not in written]


def check_out_dir(out: Path) -> None:
    """Raise InputError unless the output folder ``out`` can be (re)made: it does not exist yet,
    or it is empty, or fleetform wrote it (``OUT_MARK``) and it holds no file the mark does not
    list; it is not the current folder or one
    holding it, not a mount point, not inside a folder fleetform wrote; and a folder can be
    created beside it, in a folder that exists (``out`` itself is made, or an existing one
    replaced at the end, by `atomic_dir`; the folders above it are not made); and it is not
    ``-``, which for a file means standard output and for a folder would make one named ``-``."""
    if is_stdout(out):
        raise InputError("-: a folder cannot go to standard output; give a folder name")
    out = Path(out)
    if out.exists() and not out.is_dir():
        raise InputError(f"{out}: exists and is not a folder")
    target = _target(out)
    for parent in target.parents:
        if (parent / OUT_MARK).is_file():
            raise InputError(
                f"{out}: is inside {parent}, a folder fleetform wrote, which a later run there "
                "replaces whole, this one with it; give a folder elsewhere"
            )
    if target.is_dir():
        _check_replaceable(out, target)
    _probe(target.parent, out)


def _check_replaceable(out: Path, target: Path) -> None:
    """InputError unless the existing folder ``target`` (``out`` as given) may be replaced."""
    here = Path(os.path.realpath(os.getcwd()))
    if target == here or target in here.parents:
        raise InputError(
            f"{out}: is the current folder or holds it, and would be replaced whole; "
            "give a folder inside it"
        )
    if os.path.ismount(target) or target in _mount_points():
        raise InputError(
            f"{out}: is a mount point, which cannot be replaced; give a folder inside it"
        )
    try:
        names = sorted(p.name for p in target.iterdir())
    except OSError as exc:
        raise InputError(f"{out}: cannot read ({exc.strerror or exc})") from None
    if names and OUT_MARK not in names:
        shown = first_few(names)
        raise InputError(
            f"{out}: exists without {OUT_MARK}, the mark of a folder fleetform wrote (older "
            f"versions wrote none), holds {shown} and would be replaced whole; give a new "
            "folder, or an empty one"
        )
    if names:
        extra = _not_written(target)
        if extra:
            raise InputError(
                f"{out}: holds {first_few(extra)}, which fleetform did not write and replacing "
                "the folder would delete; move them out, or give another folder"
            )


def _mount_points() -> set[Path]:
    """Every mount point, bind mounts included, which ``os.path.ismount`` misses when they are
    on the same file system (Linux's /proc/self/mountinfo; empty elsewhere)."""
    import re

    try:
        text = Path("/proc/self/mountinfo").read_text(errors="surrogateescape")
    except OSError:
        return set()
    octal = re.compile(r"\\([0-7]{3})")  # a space is \040, a backslash \134
    points = set()
    for line in text.splitlines():
        fields = line.split(" ")
        if len(fields) > 4:
            points.add(Path(octal.sub(lambda m: chr(int(m.group(1), 8)), fields[4])))
    return points


def write_bytes_atomic(path: Path, data: bytes) -> None:
    """Write ``data`` to ``path`` through a temporary file in the same folder and a rename; the
    folder must exist (InputError otherwise, as for a folder that cannot be written).

    A symbolic link is followed: its target is replaced (atomically), the link stays. A device or
    FIFO (/dev/stdout) is written into directly, never replaced; ``-`` is standard output."""
    if is_stdout(path):
        sys.stdout.buffer.write(data)
        sys.stdout.buffer.flush()
        return
    path = Path(path)
    check_writable(path)
    target = _target(path)
    if _special(target):
        try:
            # Appending: a standard output redirected to a file keeps what is already there.
            with open(target, "ab") as fh:
                fh.write(data)
        except OSError as exc:
            raise InputError(f"{path}: cannot write there ({exc.strerror or exc})") from None
        return
    try:
        fd, tmp = tempfile.mkstemp(dir=target.parent, prefix=f".{target.name}.", suffix=".tmp")
    except OSError as exc:
        raise InputError(f"{path}: cannot write there ({exc.strerror or exc})") from None
    try:
        with os.fdopen(fd, "wb") as fh:
            fh.write(data)
        os.chmod(tmp, 0o666 & ~_umask())  # mkstemp makes 0600; give the usual file mode
        os.replace(tmp, target)
    except OSError as exc:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise InputError(f"{path}: cannot write there ({exc.strerror or exc})") from None
    except BaseException:
        with contextlib.suppress(OSError):
            os.unlink(tmp)
        raise


# Pictures a user names (-o, --plot): the suffix says the format written (no suffix: PNG).
_PICTURES = {".png": ".png", ".jpg": ".jpg", ".jpeg": ".jpg", "": ".png"}
# Figures (matplotlib) can also be vector files.
_FIGURES = {".png": "png", ".jpg": "jpg", ".jpeg": "jpg", ".pdf": "pdf", ".svg": "svg", "": "png"}


def picture_suffix(path: Path) -> str:
    """The image encoding (OpenCV's ``imencode`` suffix) for a camera picture written to
    ``path``: PNG or JPEG as its suffix says; any other suffix is refused (InputError)."""
    suffix = Path(path).suffix.lower()
    if suffix not in _PICTURES:
        raise InputError(f"{path}: a picture is written as .png or .jpg, not {suffix}")
    return _PICTURES[suffix]


def figure_format(path: Path) -> str:
    """matplotlib's format for a figure written to ``path``: png, jpg, pdf or svg as its suffix
    says; any other suffix is refused (InputError)."""
    suffix = Path(path).suffix.lower()
    if suffix not in _FIGURES:
        raise InputError(f"{path}: a figure is written as .png, .jpg, .pdf or .svg, not {suffix}")
    return _FIGURES[suffix]


def check_suffix(path: Path, suffix: str, what: str) -> None:
    """InputError unless the file ``path`` ends ``suffix`` (``.npz``), the format written
    (``what``: "an M-base"), or is ``-`` (standard output): another name would say another kind
    of file than it holds, as `picture_suffix` refuses for pictures."""
    if is_stdout(path):
        return
    given = Path(path).suffix.lower()
    if given != suffix:
        raise InputError(
            f"{path}: {what} is written as {suffix}, not {given or 'a name without a suffix'}"
        )


def check_distinct(*paths: Path | None) -> None:
    """InputError when two of the outputs a command was given (None: not given) are one file:
    the second would silently overwrite the first; or two are ``-``: standard output would hold
    both, run together (a picture's bytes and a JSON document)."""
    if sum(path is not None and is_stdout(path) for path in paths) > 1:
        raise InputError("two outputs are '-': only one of them can go to standard output")
    seen: dict[Path, Path] = {}
    for path in paths:
        if path is None or str(path) == "-":
            continue
        target = _target(Path(path))
        if target == Path(os.devnull):
            continue  # (what goes there is thrown away: twice is as well as once)
        if target in seen:
            raise InputError(f"{seen[target]} and {path} are the same file: give two names")
        seen[target] = Path(path)


def _same_file(a: Path, b: Path) -> bool:
    """``a`` and ``b`` are one file: the same path through links, or one inode (a hard link)."""
    if _target(a) == _target(b):
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet): they are not one file
        return False


def check_not_an_input(option: str, output: Path | None, *inputs: Path | None) -> None:
    """InputError when the output file ``option`` was given is one of the command's input files
    (None: not given): writing it would replace the input before anyone saw it
    (``vision recognize IMG.png --annotate IMG.png`` overwrote the picture, ``localize R.json -o
    R.json`` the reports). ``-`` and devices (/dev/stdout, a FIFO) are written into, never
    replaced: never the same file as an input."""
    if output is None or is_stdout(output) or _special(_target(Path(output))):
        return
    for source in inputs:
        if source is not None and not is_stdout(source) and _same_file(Path(output), Path(source)):
            raise InputError(
                f"{option} {output}: is the input file {source}; give another name (it would be "
                "overwritten)"
            )


def _no_negative_zero(obj: Any) -> Any:
    if isinstance(obj, float):
        return obj + 0.0  # -0.0 -> 0.0
    if isinstance(obj, dict):
        return {k: _no_negative_zero(v) for k, v in obj.items()}
    if isinstance(obj, list | tuple):
        return [_no_negative_zero(v) for v in obj]
    return obj


def write_json_atomic(path: Path, obj: Any) -> None:
    """Write ``obj`` as indented JSON to ``path`` atomically (a -0.0 written as 0.0)."""
    text = json.dumps(_no_negative_zero(obj), indent=2, allow_nan=False)
    write_bytes_atomic(path, (text + "\n").encode())


def check_one_from_stdin(*inputs: tuple[str, Path | None]) -> None:
    """InputError when two of a command's inputs are ``-``: standard input holds one document,
    and the second read would find it used up. Each input is its name as the user gave it
    (``"REPORTS.json"``, ``"--rescans"``) and its path (None: not given)."""
    on = [name for name, path in inputs if is_stdout(path)]
    if len(on) > 1:
        raise InputError(f"{' and '.join(f'{n} -' for n in on)}: only one input can be '-'")


class DuplicateKeyError(ValueError):
    """A JSON object that gives one key twice (``key``: that key)."""

    def __init__(self, key: str) -> None:
        super().__init__(f"key {key!r:.80} appears twice in one object")
        self.key = key


def unique_keys(pairs: list[tuple[str, Any]]) -> dict[str, Any]:
    """``json.loads``'s ``object_pairs_hook`` that refuses a key given twice in one object
    (DuplicateKeyError): JSON itself keeps the last one without a word, so that a file with
    ``"spacing"`` twice planned with whichever came last."""
    obj = dict(pairs)
    if len(obj) != len(pairs):
        seen: set[str] = set()
        for key, _value in pairs:
            if key in seen:
                raise DuplicateKeyError(key)
            seen.add(key)
    return obj


def input_name(path: Path | str) -> str:
    """How a message names an input file: its path, or "standard input" for ``-``."""
    return "standard input" if str(path) == "-" else str(path)


def read_json(path: Path) -> Any:
    """Read a JSON file, ``-`` standard input, turning a missing, unreadable or malformed file
    into an InputError (empty standard input too, and an object that gives a key twice). UTF-8,
    with or without a byte-order mark (Windows PowerShell writes one: "Unexpected UTF-8 BOM"
    refused its files)."""
    path = Path(path)
    try:
        if is_stdout(path):
            text = sys.stdin.read().removeprefix("\ufeff")
        else:
            text = path.read_text(encoding="utf-8-sig")
    except OSError as exc:
        raise InputError(f"{path}: cannot read ({exc.strerror})") from None
    except UnicodeDecodeError:
        raise InputError(f"{path}: not a text file") from None
    if is_stdout(path) and not text.strip():
        # a pipe's stage that failed wrote nothing: "Expecting value" did not say so
        raise InputError("standard input is empty (did the command before it fail?)")
    try:
        return json.loads(text, object_pairs_hook=unique_keys)
    except json.JSONDecodeError as exc:
        raise InputError(f"{path}: malformed JSON at line {exc.lineno}: {exc.msg}") from None
    except DuplicateKeyError as exc:
        raise InputError(f"{path}: {exc} (JSON would keep only the last; give it once)") from None
    except RecursionError:  # (a traceback, "maximum recursion depth exceeded while decoding")
        raise InputError(
            f"{path}: JSON nested too deeply (no fleetform file nests more than a few levels)"
        ) from None


# A signal that comes again within this long is the same one sent twice: coreutils' `timeout`
# sends it to the command and then to its whole process group, so the command has it twice,
# microseconds apart, and the second ended at once the clean-up the first began (fleet up wrote
# nothing). A person's second Ctrl-C comes later, and still ends the clean-up at once.
REPEAT_S = 0.5


@contextlib.contextmanager
def exit_on_signals(
    signals: tuple[signal.Signals, ...] = (signal.SIGTERM,),
    *,
    replace: bool = False,
    interrupt: bool = False,
) -> Iterator[None]:
    """While inside, each of ``signals`` raises SystemExit(128 + signum) in the main thread, as
    Ctrl-C does, so that clean-up runs (SIGTERM's default action ends the process on the spot).
    With ``interrupt``, SIGINT raises KeyboardInterrupt as Python's own handler does. A signal
    that comes again within ``REPEAT_S`` of the last is the same one, sent twice, and is let
    pass. A handler set before is kept unless ``replace`` (SIGINT's: unless it is Python's
    own), and put back after; outside the main thread nothing changes."""
    if threading.current_thread() is not threading.main_thread():
        yield
        return

    def _repeat(signum: int) -> bool:
        # (module-wide: a context nested in another, exited as its clean-up began, took the
        # memory of the first copy with it, and the second copy ended the outer clean-up)
        now = time.monotonic()
        again = now - _LAST_SIGNAL.get(signum, -math.inf) < REPEAT_S
        _LAST_SIGNAL[signum] = now
        return again

    def _exit(signum: int, _frame: object) -> None:
        if _repeat(signum):
            return
        _STOPS.append(signum)  # (for ``stops_seen``: the raise below can be swallowed)
        raise SystemExit(128 + signum)

    def _interrupt(signum: int, _frame: object) -> None:
        if _repeat(signum):
            return
        raise KeyboardInterrupt

    old = {}
    for sig in signals:
        if replace or signal.getsignal(sig) is signal.SIG_DFL:
            old[sig] = signal.signal(sig, _exit)
    if interrupt and signal.getsignal(signal.SIGINT) is signal.default_int_handler:
        old[signal.SIGINT] = signal.signal(signal.SIGINT, _interrupt)
    _DEPTH[0] += 1
    try:
        yield
    finally:
        _DEPTH[0] -= 1
        for sig, handler in old.items():
            signal.signal(sig, handler)
        if old and not _DEPTH[0]:  # (the outermost: a nested one keeps what the outer saw)
            _STOPS.clear()


# The stop signals ``exit_on_signals`` turned into SystemExit, while inside it.
_STOPS: list[int] = []
# When each signal last came (``REPEAT_S``), and how many ``exit_on_signals`` are open.
_LAST_SIGNAL: dict[int, float] = {}
_DEPTH = [0]


def stops_seen() -> tuple[int, int | None]:
    """How many stop signals ``exit_on_signals`` turned into SystemExit, and the last one.

    Such a SystemExit can be lost: Python ignores an exception raised where it cannot propagate
    (an at-fork hook, such as logging's, when the signal comes as a worker process is forked),
    and a study then waited on its workers for ever. A long wait in the main thread compares
    the count with the one when it began."""
    return len(_STOPS), (_STOPS[-1] if _STOPS else None)


def _remove_abandoned(out: Path) -> None:
    """Remove the temporary folders beside ``out`` that a writer killed by SIGKILL (no clean-up
    possible) left behind: those whose writer's pid is no longer running."""
    aside = [*out.parent.glob(f".{glob.escape(out.name)}.*-*.tmp")]
    aside += out.parent.glob(f".{glob.escape(out.name)}.*-*.old")  # emptied only: see below
    for tmp in aside:
        pid = tmp.name[len(out.name) + 2 :].split("-", 1)[0]
        if not pid.isdigit() or not tmp.is_dir() or int(pid) == os.getpid():
            continue
        try:
            os.kill(int(pid), 0)
        except ProcessLookupError:
            if tmp.suffix == ".tmp":
                shutil.rmtree(tmp, ignore_errors=True)
            else:  # a previous output set aside is never deleted, its empty folder is
                with contextlib.suppress(OSError):
                    tmp.rmdir()
        except OSError:
            pass  # running, as another user


#: The signals that ask a process to stop (a job scheduler's SIGTERM, a closed terminal's SIGHUP)
#: where the platform has them: each command cleans up on them as on Ctrl-C.
STOP_SIGNALS = tuple(getattr(signal, n) for n in ("SIGTERM", "SIGHUP") if hasattr(signal, n))


@contextlib.contextmanager
def atomic_dir(out: Path) -> Iterator[Path]:
    """Yield a temporary folder beside ``out``; on success it replaces ``out``, on error it vanishes.

    The folder holds ``OUT_MARK``, which lists the files written; an existing ``out`` must be
    empty or hold it too, and no file it does not list (`check_out_dir`, when the command
    starts), and is replaced only once everything was written. SIGTERM or SIGHUP
    meanwhile ends the process with exit code 143 or 129 and no temporary folder left behind.
    """
    shown = Path(out)
    check_out_dir(shown)
    out = _target(shown)  # a symbolic link to a folder: the folder is replaced, the link stays
    try:
        _remove_abandoned(out)
        # the writer's pid in the name: a later run removes the folder if its writer was killed
        prefix = f".{out.name}.{os.getpid()}-"
        tmp = Path(tempfile.mkdtemp(dir=out.parent, prefix=prefix, suffix=".tmp"))
        os.chmod(tmp, 0o777 & ~_umask())  # mkdtemp makes 0700; give the usual folder mode
    except OSError as exc:
        raise InputError(f"{shown}: cannot write there ({exc.strerror or exc})") from None
    try:
        (tmp / OUT_MARK).write_text(_MARK_TEXT)
        # SIGTERM (a job scheduler's stop) and SIGHUP (the terminal closed) clean up as Ctrl-C
        with exit_on_signals(STOP_SIGNALS):
            yield tmp
    except BaseException:
        shutil.rmtree(tmp, ignore_errors=True)
        raise
    old: Path | None = None
    try:
        (tmp / OUT_MARK).write_text(_mark_text(tmp))  # the files written, for the next run
        added = _not_written(out) if out.is_dir() else []
        if added:
            # a file the user put in the folder while the command ran: the previous folder is
            # kept whole beside the new one, under a name of its own, rather than deleted
            kept = Path(tempfile.mkdtemp(dir=out.parent, prefix=f"{out.name}.kept-"))
            os.replace(out, kept)  # onto the empty folder just made
            print(
                f"fleetform: warning: {shown}: {first_few(added)} appeared in it while the command ran; "
                f"the previous folder, with them, is kept as {kept}",
                file=sys.stderr,
            )
        if out.exists():
            # the old folder goes aside under a fresh name (never a folder of the user's own)
            old = Path(tempfile.mkdtemp(dir=out.parent, prefix=prefix, suffix=".old"))
            os.replace(out, old)  # onto the empty folder just made
            os.replace(tmp, out)
            shutil.rmtree(old, ignore_errors=True)
        else:
            os.replace(tmp, out)
    except OSError as exc:
        shutil.rmtree(tmp, ignore_errors=True)
        if old is not None and old.exists():
            with contextlib.suppress(OSError):
                if out.exists():
                    old.rmdir()  # still the empty folder made for the move
                else:
                    os.replace(old, out)  # the previous output back in its place
        raise InputError(f"{shown}: cannot replace it ({exc.strerror or exc})") from None
