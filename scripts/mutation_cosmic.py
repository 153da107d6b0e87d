"""Mutation testing of the one engine's rules with cosmic-ray: does the suite fail when a law is changed?

    .venv/bin/pip install -e '.[mutation]'
    .venv/bin/python scripts/mutation_cosmic.py                    # the default modules and tests below
    .venv/bin/python scripts/mutation_cosmic.py --report-only      # the last session's score again
    .venv/bin/python scripts/mutation_cosmic.py --retest-survivors # after adding tests: the survivors again
    .venv/bin/python scripts/mutation_cosmic.py --module rvzcli/control/descent.py --workdir build/cr-descent

Why cosmic-ray and not scripts/mutation.py (mutmut 3): mutmut does not mutate decorated functions, and
every rule of the engine is `@njit` / `@compiled_update`; cosmic-ray mutates any function. The tests run
with NUMBA_DISABLE_JIT=1, so `njit` returns the plain function and the mutant is what runs (the script
checks this first with a deliberate mutant that the rules tests must kill, and that the unmutated copy
passes). A mutant is killed when the test command fails or exceeds the per-mutant timeout.

The work happens in copies of the repository's tracked files under the work directory (default
build/mutation-cosmic/, ignored by git; one copy per worker, cosmic-ray mutates files on disk): the
worktree's sources are never changed. cosmic-ray's `local` distributor runs one mutant at a time, so the
script starts one `http` worker per copy, listening on 127.0.0.1 only, and stops them when done.

Operators left out by default (`--all-operators` keeps them): the decorator removal (under
NUMBA_DISABLE_JIT `njit` is the identity: equivalent by construction), the bitwise and shift
replacements of arithmetic and the bitwise unary operators (a TypeError on floats: killed by any test
that reaches the line, they say nothing), and `is` / `is not` replacements of comparisons between
numbers. Mutants on lines only numba reads (njit signatures and options, numba type aliases) are skipped
and counted apart ("numba-only"): uncompiled nothing runs them (the compiled suite checks them).
Sampled, to keep a run near 15 minutes on 2 workers: of the arithmetic replacements only the
inverse one (+ <-> -, * <-> /, ** -> *; the other five per operator are left out). The score per module
is killed / (killed + survived); skipped mutants are counted apart.
"""

from __future__ import annotations

import argparse
import ast
import collections
import os
import shlex
import socket
import subprocess
import sys
import time
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from mutation import copy_repository  # (the same copy of the tracked files as the mutmut script)

ROOT = Path(__file__).resolve().parents[1]
DEFAULT_WORKDIR = ROOT / "build" / "mutation-cosmic"
DEFAULT_MODULES = [
    "rvzcli/control/avoidance.py", "rvzcli/control/descent.py", "rvzcli/control/base.py",
    "rvzcli/control/plugins/consensus.py", "rvzcli/control/plugins/joint.py",
    "rvzcli/onboard/setpoint_checks.py", "rvzcli/onboard/failsafe.py",
    "rvzcli/onboard/uav_autopilot.py", "rvzcli/onboard/ugv_autopilot.py",
]
# About 2 s uncompiled on the shared 2-core machine: the direct tests of every rule, the models, the
# virtual force and the in-process link (the full-length scenario runs would take minutes per mutant).
DEFAULT_TESTS = ["tests/test_rules.py", "tests/test_models.py", "tests/test_avoidance.py", "tests/test_link_udp.py",
                 "-k", "not sockets"]
EXCLUDED_OPERATORS = [
    r"core/RemoveDecorator",
    r"core/ReplaceBinaryOperator_.*_(BitOr|BitAnd|BitXor|LShift|RShift)$",
    r"core/ReplaceComparisonOperator_.*_(Is|IsNot)$",
    r"core/ReplaceUnaryOperator_.*_Invert$",
    # the sample (time): of the arithmetic replacements, only the inverse one (+ <-> -, * <-> /, ** -> *)
    r"core/ReplaceBinaryOperator_(?!(Add_Sub|Sub_Add|Mul_Div|Div_Mul|Pow_Mul)$)",
]
# The check that the mutant is what runs: eq. (17)'s K4 term with the wrong sign must fail the rules tests.
DELIBERATE_MUTANT = ("rvzcli/control/plugins/consensus.py", "- k4 * own[Known.vx_m_s]", "+ k4 * own[Known.vx_m_s]")
WORKER_CODE = ("import sys; from aiohttp import web; from cosmic_ray.distribution.http import handle_mutate_and_test; "
               "app = web.Application(); app.add_routes([web.post('/', handle_mutate_and_test)]); "
               "web.run_app(app, host='127.0.0.1', port=int(sys.argv[1]), print=None)")


def test_environment(copy: Path) -> dict[str, str]:
    """The environment of a copy's test runs: uncompiled, importing the copy (not the editable install)."""
    return {**os.environ, "NUMBA_DISABLE_JIT": "1", "PYTHONDONTWRITEBYTECODE": "1", "PYTHONPATH": str(copy)}


def test_command(tests: list[str]) -> str:
    """The test command cosmic-ray runs in a copy (its working directory): stop at the first failure; without
    the hypothesis plugin, whose import is a third of the run (hypothesis tests still run without it)."""
    return shlex.join([sys.executable, "-m", "pytest", "-x", "-q", "-p", "no:cacheprovider",
                       "-p", "no:hypothesispytest",
                       *tests])


def write_config(path: Path, modules: list[str], command: str, timeout_s: float, urls: list[str],
                 excluded: list[str]) -> None:
    """cosmic-ray's TOML configuration: modules, test command, per-mutant timeout, the http workers."""
    def toml_list(values: list[str]) -> str:
        return "[" + ", ".join(_toml_string(v) for v in values) + "]"

    path.write_text(
        "[cosmic-ray]\n"
        f"module-path = {toml_list(modules)}\n"
        f"timeout = {timeout_s}\n"
        "excluded-modules = []\n"
        f"test-command = {_toml_string(command)}\n\n"
        "[cosmic-ray.distributor]\nname = \"http\"\n\n"
        f"[cosmic-ray.distributor.http]\nworker-urls = {toml_list(urls)}\n\n"
        f"[cosmic-ray.filters.operators-filter]\nexclude-operators = {toml_list(excluded)}\n")


def _toml_string(value: str) -> str:
    """A TOML literal string (no escapes inside), or a basic one if the value holds a single quote."""
    if "'" not in value:
        return f"'{value}'"
    return '"' + value.replace("\\", "\\\\").replace('"', '\\"') + '"'


def free_loopback_ports(count: int) -> list[int]:
    """`count` TCP ports free on 127.0.0.1 now."""
    sockets = [socket.socket() for _ in range(count)]
    try:
        for s in sockets:
            s.bind(("127.0.0.1", 0))
        return [s.getsockname()[1] for s in sockets]
    finally:
        for s in sockets:
            s.close()


def check_mutants_run(copy: Path, tests: list[str]) -> None:
    """The unmutated copy passes the tests in about `baseline` s, and a deliberate mutant of a decorated
    rule (written into the copy, then put back) fails them: the tests run the copy, uncompiled."""
    command, env = shlex.split(test_command(tests)), test_environment(copy)
    start = time.monotonic()
    if subprocess.run(command, cwd=copy, env=env, capture_output=True).returncode != 0:
        raise SystemExit("the tests fail on the unmutated copy: fix them first")
    print(f"baseline: the tests pass on the unmutated copy in {time.monotonic() - start:.1f} s")
    module, old, new = DELIBERATE_MUTANT
    source = (copy / module).read_text()
    if old not in source:
        raise SystemExit(f"{module} no longer holds {old!r}: update DELIBERATE_MUTANT")
    (copy / module).write_text(source.replace(old, new, 1))
    try:
        result = subprocess.run(command, cwd=copy, env=env, capture_output=True)
    finally:
        (copy / module).write_text(source)
    if result.returncode == 0:
        raise SystemExit(f"a deliberate mutant ({module}: {old!r} -> {new!r}) survived: the tests do not run "
                         "the copy's code uncompiled")
    print(f"deliberate mutant killed ({module}: {old!r} -> {new!r}): the mutants are what runs")


def cosmic_ray(*args: str, cwd: Path) -> None:
    """A cosmic-ray command of this venv, in `cwd`; exit on failure."""
    tool = Path(sys.executable).parent / args[0]
    subprocess.run([str(tool), *args[1:]], cwd=cwd, check=True)


def run_session(workdir: Path, modules: list[str], tests: list[str], jobs: int, timeout_s: float,
                excluded: list[str], fresh: bool) -> None:
    """Copy the repository (once per worker), initialise the session unless it exists, skip the excluded
    operators, then test every pending mutant on `jobs` http workers (127.0.0.1), stopped at the end."""
    copies = [workdir / f"copy-{i}" for i in range(jobs)]
    for copy in copies:
        copy.mkdir(parents=True, exist_ok=True)
        copy_repository(copy)
    check_mutants_run(copies[0], tests)
    ports = free_loopback_ports(jobs)
    config, session = workdir / "cosmic-ray.toml", workdir / "session.sqlite"
    write_config(config, modules, test_command(tests), timeout_s, [f"http://127.0.0.1:{p}" for p in ports],
                 excluded)
    if fresh or not session.exists():
        cosmic_ray("cosmic-ray", "init", "--force", str(config), str(session), cwd=copies[0])
        cosmic_ray("cr-filter-operators", str(session), str(config), cwd=copies[0])
    print(f"{skip_compiler_only(session, copies[0])} mutants on lines only numba reads: skipped")
    workers = [subprocess.Popen([sys.executable, "-c", WORKER_CODE, str(port)], cwd=copy, env=test_environment(copy),
                                stdout=subprocess.DEVNULL) for copy, port in zip(copies, ports, strict=True)]
    try:
        wait_for_workers(ports)
        start = time.monotonic()
        cosmic_ray("cosmic-ray", "exec", str(config), str(session), cwd=copies[0])
        print(f"exec: {time.monotonic() - start:.0f} s on {jobs} workers")
    finally:
        for worker in workers:
            worker.terminate()
        for worker in workers:
            worker.wait(timeout=10)


def wait_for_workers(ports: list[int], limit_s: float = 30.0) -> None:
    """Until every worker accepts connections on its loopback port (at most `limit_s`)."""
    deadline = time.monotonic() + limit_s
    for port in ports:
        while True:
            try:
                socket.create_connection(("127.0.0.1", port), timeout=1.0).close()
                break
            except OSError:
                if time.monotonic() > deadline:
                    raise SystemExit(f"the cosmic-ray worker on 127.0.0.1:{port} did not start") from None
                time.sleep(0.2)


def compiler_only_lines(source: str) -> set[int]:
    """Lines only numba reads: the arguments of `njit(...)` calls and decorators (signatures, cache=,
    _nrt=) and module-level numba type aliases (`F8 = nt.float64[::1]`, `UPDATE_SIGNATURE = i8(...)`).
    Under NUMBA_DISABLE_JIT nothing runs them, so no uncompiled test can kill a mutant there."""
    lines: set[int] = set()
    tree = ast.parse(source)
    for node in ast.walk(tree):
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Name) and node.func.id == "njit":
            lines.update(range(node.lineno, node.end_lineno + 1))
        if isinstance(node, ast.Call) and isinstance(node.func, ast.Call) and isinstance(node.func.func, ast.Name) \
                and node.func.func.id == "njit":  # njit(signature)(fn): the signature part
            lines.update(range(node.func.lineno, node.func.end_lineno + 1))
    typed = {"nt"}
    for node in tree.body:
        if isinstance(node, ast.Assign) and {n.id for n in ast.walk(node.value) if isinstance(n, ast.Name)} & typed:
            typed.update(n.id for target in node.targets for n in ast.walk(target) if isinstance(n, ast.Name))
            lines.update(range(node.lineno, node.end_lineno + 1))
    return lines


def skip_compiler_only(session: Path, copy: Path) -> int:
    """Mark the mutants on compiler-only lines skipped (whatever they gave before); return how many."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import WorkerOutcome, WorkResult

    cache: dict[str, set[int]] = {}
    with use_db(str(session), WorkDB.Mode.open) as db:
        items = [*db.pending_work_items, *(item for item, _ in db.completed_work_items)]
        chosen = []
        for item in items:
            mutation = item.mutations[0]
            module = str(mutation.module_path)
            if module not in cache:
                cache[module] = compiler_only_lines((copy / module).read_text())
            if mutation.start_pos[0] in cache[module]:
                chosen.append(item.job_id)
        db.set_multiple_results(chosen, WorkResult(worker_outcome=WorkerOutcome.SKIPPED, output="compiler-only"))
    return len(chosen)


def forget_survivors(session: Path) -> int:
    """Delete the results of the surviving mutants so that `exec` tests them again; return how many."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome

    with use_db(str(session), WorkDB.Mode.open) as db:
        survivors = [item.job_id for item, result in db.completed_work_items
                     if result.test_outcome == TestOutcome.SURVIVED]
    import sqlite3

    with sqlite3.connect(session) as connection:
        connection.executemany("DELETE FROM work_results WHERE job_id = ?", [(j,) for j in survivors])
    return len(survivors)


def report(session: Path, show_diffs: bool = True) -> float:
    """Killed / survived / skipped per module, then each survivor (module:line, function, operator, diff);
    return the overall score in percent (killed / (killed + survived))."""
    from cosmic_ray.work_db import WorkDB, use_db
    from cosmic_ray.work_item import TestOutcome, WorkerOutcome

    counts: dict[str, collections.Counter] = collections.defaultdict(collections.Counter)
    survivors = []
    with use_db(str(session), WorkDB.Mode.open) as db:
        pending = collections.Counter(str(m.module_path) for item in db.pending_work_items for m in item.mutations)
        for item, result in db.completed_work_items:
            mutation = item.mutations[0]
            module = str(mutation.module_path)
            if result.worker_outcome == WorkerOutcome.SKIPPED:
                counts[module]["compiler-only" if result.output == "compiler-only" else "skipped"] += 1
            elif result.test_outcome == TestOutcome.SURVIVED:
                counts[module]["survived"] += 1
                survivors.append((module, mutation, result))
            elif result.test_outcome == TestOutcome.KILLED:
                counts[module]["timeout" if result.output == "timeout" else "killed"] += 1
            else:
                counts[module]["other"] += 1
    print(f"{'module':<38} {'killed':>6} {'(timeout)':>9} {'survived':>8} {'score':>6} {'skipped':>7} "
          f"{'numba-only':>10} {'pending':>7}")
    total = collections.Counter()
    for module in sorted(set(counts) | set(pending)):
        c = counts[module]
        killed = c["killed"] + c["timeout"]
        total.update(killed=killed, timeout=c["timeout"], survived=c["survived"], skipped=c["skipped"],
                     compiler=c["compiler-only"], pending=pending[module])
        print(f"{module:<38} {killed:>6} {c['timeout']:>9} {c['survived']:>8} {_score(killed, c['survived']):>6} "
              f"{c['skipped']:>7} {c['compiler-only']:>10} {pending[module]:>7}"
              + (f"  (other {c['other']})" if c["other"] else ""))
    print(f"{'all':<38} {total['killed']:>6} {total['timeout']:>9} {total['survived']:>8} "
          f"{_score(total['killed'], total['survived']):>6} {total['skipped']:>7} {total['compiler']:>10} "
          f"{total['pending']:>7}")
    print(f"\n{len(survivors)} survivors:")
    for module, mutation, result in sorted(survivors, key=lambda s: (s[0], s[1].start_pos)):
        print(f"\n{module}:{mutation.start_pos[0]} in {mutation.definition_name}: {mutation.operator_name} "
              f"#{mutation.occurrence}")
        if show_diffs:
            print("\n".join(line for line in (result.diff or "").splitlines()
                            if line.startswith(("+", "-")) and not line.startswith(("+++", "---"))))
    denominator = total["killed"] + total["survived"]
    return 100.0 * total["killed"] / denominator if denominator else float("nan")


def _score(killed: int, survived: int) -> str:
    return f"{100.0 * killed / (killed + survived):.1f}%" if killed + survived else "-"


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--module", action="append", help="a source file to mutate (repeatable); default: "
                        + " ".join(DEFAULT_MODULES))
    parser.add_argument("--tests", help=f"pytest arguments, one string (default: {shlex.join(DEFAULT_TESTS)})")
    parser.add_argument("--workdir", type=Path, default=DEFAULT_WORKDIR, help="where the copies and the session "
                        "are kept (a second run tests only the pending mutants; --fresh starts again)")
    parser.add_argument("--jobs", type=int, default=2, help="http workers (copies), mutants tested at once")
    parser.add_argument("--timeout", type=float, default=30.0, help="per-mutant limit of the test run [s]; a "
                        "mutant over it is killed (timeout)")
    parser.add_argument("--all-operators", action="store_true", help="do not leave out the operators listed above")
    parser.add_argument("--fresh", action="store_true", help="a new session even if one exists")
    parser.add_argument("--retest-survivors", action="store_true", help="copy the worktree again (new tests) and "
                        "test the surviving mutants again")
    parser.add_argument("--report-only", action="store_true", help="only print the last session's score")
    parser.add_argument("--no-diffs", action="store_true", help="survivors without their diffs")
    options = parser.parse_args()
    session = options.workdir / "session.sqlite"
    if options.jobs < 1 or options.timeout <= 0:
        parser.error("--jobs and --timeout must be positive")
    if not options.report_only:
        if not (Path(sys.executable).parent / "cosmic-ray").exists():
            print("cosmic-ray is not installed: .venv/bin/pip install -e '.[mutation]'", file=sys.stderr)
            return 2
        if options.retest_survivors:
            if not session.exists():
                parser.error(f"no session in {options.workdir} to retest")
            print(f"testing {forget_survivors(session)} survivors again")
        run_session(options.workdir, options.module or DEFAULT_MODULES,
                    shlex.split(options.tests) if options.tests else DEFAULT_TESTS, options.jobs, options.timeout,
                    [] if options.all_operators else EXCLUDED_OPERATORS, options.fresh)
    elif not session.exists():
        parser.error(f"no session in {options.workdir}")
    try:
        report(session, show_diffs=not options.no_diffs)
    except BrokenPipeError:  # piped into head
        sys.stderr.close()
    return 0


if __name__ == "__main__":
    sys.exit(main())
