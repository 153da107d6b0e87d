"""Run directories: where a run's tlog, CSVs and resolved experiment go, and how a run that did not
finish is marked.

A run directory holds `run.tlog`, `metrics.csv`, `timeseries.csv` and `experiment.toml`. While a
run is in progress (and forever, if it fails or is interrupted) it also holds `INCOMPLETE`, whose
text says why; `metrics.csv` and `timeseries.csv` are written only when the run has finished.
"""

from __future__ import annotations

import itertools
import os
import re
import shutil
import stat
import tempfile
from collections.abc import Callable, Iterator, Sequence
from contextlib import contextmanager
from pathlib import Path
from typing import Protocol

from rvzcli.config.experiment import Experiment, to_toml
from rvzcli.core.errors import RvzError
from rvzcli.engine.interfaces import ProgressCallback, Transport
from rvzcli.engine.results import RunResult
from rvzcli.link.tlog import TlogWriter
from rvzcli.studies.run_tables import MetricRow, read_metric_texts, write_run_tables

DEFAULT_ROOT = Path("telemetry_logs")
INCOMPLETE = "INCOMPLETE"
MARKER = ".rvz-run"
MARKER_FORMAT = 1
RUN_FILES = ("run.tlog", "metrics.csv", "timeseries.csv", "experiment.toml", INCOMPLETE, MARKER)
_UNSAFE_NAME_CHARS = re.compile(r"[^A-Za-z0-9._+-]+")
_MAX_NAME_CHARS = 100


class RunDirectoryError(RvzError):
    pass


def safe_component(text: str, fallback: str = "experiment") -> str:
    """`text` as one harmless path component: runs of other characters than letters, digits and
    `._+-` become `_`, leading dots and dashes go (no `..`, no hidden or option-like names), at most
    100 characters; `fallback` if nothing is left."""
    cleaned = _UNSAFE_NAME_CHARS.sub("_", text).lstrip(".-")[:_MAX_NAME_CHARS]
    return cleaned if cleaned.strip("_") else fallback


def fresh_directory(root: Path, name: str) -> Path:
    """`root/name`, or `root/name-2`, `-3`, ... : the first that does not exist yet (`name` is made
    one safe path component first)."""
    name = safe_component(name)
    candidate, n = root / name, 1
    while candidate.exists() or candidate.is_symlink():
        n += 1
        candidate = root / f"{name}-{n}"
    return candidate


def default_directory(prefix: str, name: str, suffix: str = "") -> Path:
    """A new `telemetry_logs/<prefix><name><suffix>[-N]`; `name` comes from a file and is made one
    safe path component (`""` becomes `experiment`)."""
    return fresh_directory(DEFAULT_ROOT, f"{prefix}{safe_component(name)}{suffix}")


def is_marked(path: Path) -> bool:
    """Whether rvz created `path` (a real directory holding rvz's marker file)."""
    marker = path / MARKER
    try:
        return (path.is_dir() and not path.is_symlink() and marker.is_file() and not marker.is_symlink()
                and marker.read_text(encoding="utf-8").startswith("rvz "))
    except (OSError, UnicodeDecodeError):
        return False


def mark_directory(path: Path, kind: str) -> None:
    """Write rvz's marker into `path` (a directory rvz has just created)."""
    (path / MARKER).write_text(f"rvz {kind} directory, format {MARKER_FORMAT}: written by rvz, which may "
                               "replace it (--force); delete this file to keep rvz from doing so\n",
                               encoding="utf-8")


def _entries(path: Path, limit: int = 3) -> str:
    names = sorted(p.name for p in itertools.islice(path.iterdir(), 50))
    shown = ", ".join(names[:limit])
    return shown + (", ..." if len(names) > limit else "")


def _refuse_dangerous(path: Path) -> None:
    """Refuse targets no run may ever replace: the working directory or one above it, the home
    directory, a symbolic link, anything that is not a directory."""
    if str(path).strip() in ("", "."):
        raise RunDirectoryError(f"--out {str(path)!r}: the current directory cannot be a run directory; "
                                "name a new directory")
    if path.is_symlink():
        raise RunDirectoryError(f"{path}: is a symbolic link; rvz writes runs only into real directories")
    if path.exists() and not path.is_dir():
        raise RunDirectoryError(f"{path}: exists and is not a directory")
    resolved, cwd = path.resolve(), Path.cwd().resolve()
    if resolved == cwd or resolved in cwd.parents or resolved == Path.home().resolve():
        raise RunDirectoryError(f"{path}: is the current, a parent or the home directory; name a new directory")


def check_target(path: Path, force: bool) -> bool:
    """Whether `path` may be used: False if it is absent or an empty directory (written in place),
    True if it is an rvz directory that `force` allows to replace; RunDirectoryError otherwise."""
    _refuse_dangerous(path)
    if not path.exists():
        return False
    try:
        if not any(path.iterdir()):
            return False
    except OSError as exc:
        raise RunDirectoryError(f"{path}: cannot be read: {exc.strerror}") from None
    if not is_marked(path):
        raise RunDirectoryError(f"{path}: not a directory rvz created (it holds {_entries(path)}); rvz "
                                "replaces only its own run directories, even with --force: choose another --out")
    if not force:
        raise RunDirectoryError(f"{path}: already holds a run or results written by rvz; choose another --out "
                                "or pass --force")
    return True


def claim_directory(path: Path, force: bool = False, kind: str = "run") -> Path:
    """Create `path` (or take an empty directory) as a marked rvz directory and return it. An rvz
    directory already there is never replaced here (that is `output_directory`'s job, at the end
    of a run): with or without `force`, anything in the way is a RunDirectoryError."""
    if check_target(path, force):
        raise RunDirectoryError(f"{path}: already holds a run or results written by rvz; choose another --out")
    try:
        path.mkdir(parents=True, exist_ok=True)
        mark_directory(path, kind)
    except OSError as exc:
        raise RunDirectoryError(f"{path}: cannot create the run directory: {exc.strerror}") from None
    return path


def make_inner_directory(path: Path, kind: str = "run") -> Path:
    """A run directory inside one rvz owns (a comparison's, a sweep's runs/): an earlier attempt of
    the same run left there by an interruption is rvz's and is replaced; anything else is refused."""
    if path.exists() or path.is_symlink():
        if not is_marked(path):
            raise RunDirectoryError(f"{path}: in the way and not written by rvz (it holds {_entries(path)})")
        shutil.rmtree(path)
    path.mkdir(parents=True)
    mark_directory(path, kind)
    return path


def _only_marker(path: Path) -> bool:
    return path.is_dir() and {p.name for p in path.iterdir()} <= {MARKER}


def _swap_in(new: Path, target: Path) -> None:
    """Put the finished `new` in place of the rvz directory `target`. The old one is first renamed
    aside (`.<name>.rvz-old-XXXX`), then `new` is renamed to `target`, then the old one removed: a
    crash at any point leaves the old or the new directory whole, at worst under its sibling name."""
    old = Path(tempfile.mkdtemp(prefix=f".{target.name}.rvz-old-", dir=target.parent))
    os.replace(target, old / target.name)
    os.replace(new, target)
    shutil.rmtree(old)


@contextmanager
def output_directory(target: Path, force: bool, kind: str = "run",
                     on_leftover: Callable[[str], None] | None = None) -> Iterator[Path]:
    """The directory a run (or comparison, sweep) writes into, for the body of the `with`.

    A new or empty `target` is written in place. An rvz directory with `force` is left alone while
    the body runs in a fresh marked sibling `.<name>.rvz-new-XXXX`, swapped in when the body has
    finished; if the body fails or is interrupted the old directory stays whole and the sibling
    keeps what was written (`on_leftover` is told where). Whatever ends before a file besides the
    marker was written (a run that never started) leaves nothing behind."""
    replacing = check_target(target, force)
    existed = target.exists()
    if replacing:
        work = Path(tempfile.mkdtemp(prefix=f".{target.name}.rvz-new-", dir=target.parent))
        os.chmod(work, stat.S_IMODE(target.stat().st_mode))  # as the old one, not mkdtemp's 0700
        mark_directory(work, kind)
    else:
        work = claim_directory(target, force, kind)
    try:
        yield work
    except BaseException:
        if _only_marker(work):
            (work / MARKER).unlink()
            if replacing or not existed:
                work.rmdir()
        elif replacing and on_leftover is not None:
            on_leftover(f"{target} was left as it was; what the unfinished run wrote is in {work}")
        raise
    if replacing:
        _swap_in(work, target)


def _fmt(value: object) -> object:
    return repr(value) if isinstance(value, float) else value


class ReportingTransport(Transport, Protocol):
    def metric_rows(self) -> list[MetricRow]:
        """Rows about the external link, appended to metrics.csv."""
        ...


def execute_run(
    exp: Experiment, choice: str, run_dir: Path,
    progress: ProgressCallback | None = None, transport: ReportingTransport | None = None,
) -> RunResult:
    """Simulate into `run_dir` (already claimed): tlog while running, CSVs when done."""
    marker = run_dir / INCOMPLETE
    marker.write_text("incomplete: the run started and has not finished\n", encoding="utf-8")
    (run_dir / "experiment.toml").write_text(to_toml(exp), encoding="utf-8")
    try:
        with TlogWriter(run_dir / "run.tlog") as tlog:
            from rvzcli.engine.loop import simulate  # numba: loaded when a run is wanted

            result = simulate(exp, choice, tlog, progress, transport)
        write_results(result, run_dir, transport.metric_rows() if transport is not None else ())
    except BaseException as exc:  # interrupted or crashed: keep the tlog, say why in the marker
        reason = f"failed: {exc!r}"
        if isinstance(exc, KeyboardInterrupt):  # Ctrl-C, or SIGTERM / SIGHUP in a live run (core.interrupts)
            name = getattr(exc, "signal_name", None)
            reason = f"interrupted by {name}" if name else "interrupted"
        for name in ("metrics.csv", "timeseries.csv"):  # results are whole or absent
            (run_dir / name).unlink(missing_ok=True)
        marker.write_text(f"incomplete: {reason}\n", encoding="utf-8")
        raise
    marker.unlink()
    return result


def write_results(result: RunResult, run_dir: Path, extra_rows: Sequence[MetricRow] = ()) -> None:
    """timeseries.csv and metrics.csv (`extra_rows` appended to the metrics), through pandas."""
    write_run_tables(result, run_dir, extra_rows)


def read_metrics(run_dir: Path) -> dict[str, str]:
    """metrics.csv as {metric: value-as-text}."""
    return read_metric_texts(run_dir)
