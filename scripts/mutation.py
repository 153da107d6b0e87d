"""Mutation testing of chosen modules with mutmut: does the suite fail when the code is changed?

    .venv/bin/pip install -e '.[mutation]'
    .venv/bin/python scripts/mutation.py                       # the default modules and tests below
    .venv/bin/python scripts/mutation.py --report-only         # the score of the last run again
    # the controllers and autopilots; then the vehicle endpoint's setpoint checks, with the serve tests
    .venv/bin/python scripts/mutation.py --module 'rvzcli/control/*.py' --module 'rvzcli/onboard/*.py'
    .venv/bin/python scripts/mutation.py --workdir build/mutation-link --module rvzcli/link/endpoints.py \
        --mutants 'rvzcli.link.endpoints.x*VehicleEndpoint*receive*' \
        --mutants 'rvzcli.link.endpoints.x*VehicleEndpoint*_refusal*' \
        --mutants 'rvzcli.link.endpoints.x*VehicleEndpoint*_vector*' --tests 'tests/test_serve.py'

mutmut changes one operator, constant or call at a time (a "mutant") and runs the tests that reach the
changed function; a mutant is killed when a test fails. The score per module is killed / (mutants the tests
reach), printed with the survivors' names (`mutmut show NAME` in the work directory prints each diff).

The work happens in a copy of the repository (default build/mutation/, ignored by git): the worktree's own
files are never changed. The engine runs UNCOMPILED (NUMBA_DISABLE_JIT=1) so that a mutant is what runs.
Not part of CI. A limit to know: mutmut 3 does not mutate decorated functions, and every rule of the one
engine is a numba-decorated function (`@njit`, `@compiled_update`): on the engine, mutmut reaches only the
plain helpers around them (parameter rows, the registry); for the laws themselves use
scripts/mutation_cosmic.py (cosmic-ray, which mutates any function).
"""

from __future__ import annotations

import argparse
import collections
import fnmatch
import json
import os
import shlex
import shutil
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_WORKDIR = ROOT / "build" / "mutation"
# What the suite should guard: the controllers, the virtual force, the vehicles' autopilots and failsafe,
# and the vehicle endpoint's setpoint checks (the file's other functions are mutated too, and reported).
DEFAULT_MODULES = ["rvzcli/control/*.py", "rvzcli/control/plugins/*.py", "rvzcli/onboard/*.py"]
# Tests that reach those modules through the plain engine in about 10 s, uncompiled (mutmut runs, for each
# mutant, those of them that call the mutated function; the full-length runs of test_scenarios.py would take
# minutes per mutant). For the setpoint checks, select tests/test_serve.py (see the README's example).
DEFAULT_TESTS = ["tests/test_rules.py", "tests/test_avoidance.py", "tests/test_models.py", "tests/test_link_udp.py",
                 "-k", "not sockets"]
# mutmut's exit codes of a mutant's test run (mutmut.stats.status_by_exit_code)
KILLED, SURVIVED, NOT_REACHED = {1, 3}, {0}, {5, 33, None}
OUTCOME = {1: "killed", 3: "killed", 0: "survived", 5: "no tests", 33: "no tests", 34: "skipped",
           36: "timeout", 37: "caught by type check", -24: "timeout", 24: "timeout", 152: "timeout", 255: "timeout",
           -11: "segfault", -9: "segfault", None: "not checked"}


def copy_repository(workdir: Path) -> None:
    """The tracked files of the worktree (as they are now, uncommitted edits included) into `workdir`."""
    files = subprocess.run(["git", "ls-files", "-z"], cwd=ROOT, check=True, capture_output=True).stdout
    for name in filter(None, files.decode().split("\0")):
        source, target = ROOT / name, workdir / name
        if source.is_file():
            target.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(source, target)


def write_config(workdir: Path, modules: list[str], tests: list[str]) -> None:
    """mutmut's [mutmut] section in setup.cfg of the copy (mutmut reads it from its working directory)."""
    def lines(values: list[str]) -> str:
        return "\n".join(f"    {v}" for v in values)

    (workdir / "setup.cfg").write_text(
        "[mutmut]\n"
        "source_paths =\n    rvzcli\n"
        f"only_mutate =\n{lines(modules)}\n"
        f"pytest_add_cli_args_test_selection =\n{lines(tests)}\n"
        "pytest_add_cli_args =\n    -p\n    no:cacheprovider\n    -q\n"
        "also_copy =\n    experiments\n    scripts\n")


def run_mutmut(workdir: Path, jobs: int, mutants: list[str]) -> int:
    """`mutmut run` in the copy; mutants already tested on unchanged code keep their result (mutmut's cache)."""
    env = {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONDONTWRITEBYTECODE": "1"}
    mutmut = str(Path(sys.executable).parent / "mutmut")
    return subprocess.run([mutmut, "run", "--max-children", str(jobs), *mutants], cwd=workdir, env=env).returncode


def mutant_outcomes(workdir: Path) -> dict[str, dict[str, int | None]]:
    """source file -> {mutant name: exit code} from mutmut's .meta files."""
    outcomes: dict[str, dict[str, int | None]] = {}
    for meta in sorted((workdir / "mutants").rglob("*.py.meta")):
        source = str(meta.relative_to(workdir / "mutants"))[: -len(".meta")]
        data = json.loads(meta.read_text())
        outcomes[source] = data.get("exit_code_by_key", {})
    return outcomes


def report(workdir: Path, modules: list[str], mutants: list[str]) -> float:
    """Print the score per module (of the mutants matching `mutants`, if given) and the survivors; return the
    overall score in percent."""
    totals = collections.Counter()
    print(f"{'module':<36} {'mutants':>7} {'reached':>7} {'killed':>6} {'score':>6}")
    survivors: list[str] = []
    for source, all_codes in mutant_outcomes(workdir).items():
        if not any(fnmatch.fnmatch(source, pattern) for pattern in modules):
            continue
        codes = {name: code for name, code in all_codes.items()
                 if not mutants or any(fnmatch.fnmatch(name, pattern) for pattern in mutants)}
        if not codes:
            continue
        kinds = collections.Counter(OUTCOME.get(code, "suspicious") for code in codes.values())
        killed = sum(1 for code in codes.values() if code in KILLED)
        reached = sum(1 for code in codes.values() if code not in NOT_REACHED)
        totals.update(mutants=len(codes), reached=reached, killed=killed)
        score = 100.0 * killed / reached if reached else float("nan")
        print(f"{source:<36} {len(codes):>7} {reached:>7} {killed:>6} {score:>5.1f}%  "
              + ", ".join(f"{k} {n}" for k, n in sorted(kinds.items())))
        survivors += [name for name, code in codes.items() if code in SURVIVED]
    overall = 100.0 * totals["killed"] / totals["reached"] if totals["reached"] else float("nan")
    print(f"{'all':<36} {totals['mutants']:>7} {totals['reached']:>7} {totals['killed']:>6} {overall:>5.1f}%")
    print(f"\n{len(survivors)} survivors (cd {workdir} && mutmut show NAME):")
    for name in survivors:
        print(f"  {name}")
    return overall


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--module", action="append", help="glob of a source file to mutate (repeatable); "
                        f"default {' '.join(DEFAULT_MODULES)}")
    parser.add_argument("--tests", help="pytest arguments selecting the tests, one string (default: "
                        f"{shlex.join(DEFAULT_TESTS)})")
    parser.add_argument("--mutants", action="append", default=[], help="mutmut name pattern of the mutants to "
                        "test and report (repeatable), e.g. 'rvzcli.link.endpoints.x*VehicleEndpoint*_refusal*'; "
                        "default: every mutant of the modules")
    parser.add_argument("--workdir", type=Path, default=DEFAULT_WORKDIR, help="where the copy is made; kept, "
                        "so a second run retests only what changed (delete it to start afresh)")
    parser.add_argument("--jobs", type=int, default=os.cpu_count() or 1, help="mutants tested at once")
    parser.add_argument("--report-only", action="store_true", help="only print the last run's score")
    options = parser.parse_args()
    modules = options.module or DEFAULT_MODULES
    if not options.report_only:
        if shutil.which("mutmut", path=str(Path(sys.executable).parent)) is None:
            print("mutmut is not installed: .venv/bin/pip install -e '.[mutation]'", file=sys.stderr)
            return 2
        options.workdir.mkdir(parents=True, exist_ok=True)
        copy_repository(options.workdir)
        write_config(options.workdir, modules, shlex.split(options.tests) if options.tests else DEFAULT_TESTS)
        run_mutmut(options.workdir, options.jobs, options.mutants)
    report(options.workdir, modules, options.mutants)
    return 0


if __name__ == "__main__":
    sys.exit(main())
