"""Fuzzing (hypothesis, derandomised, bounded): experiment files, CLI options and tlogs. Every case
ends with exit 0 and a result, or exit 2 and one error line; never a traceback, never a hang, never a
file touched outside the directory the run was given."""

from __future__ import annotations

import random
import signal
import tomllib
from collections.abc import Iterator
from contextlib import contextmanager
from pathlib import Path
from typing import Any

import pytest
import tomlkit
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from typer.testing import CliRunner

from conftest import EXPERIMENTS, scenario, shortened
from rvzcli.cli import app
from rvzcli.engine.loop import ControllerChoice
from rvzcli.studies.runs import claim_directory, execute_run

runner = CliRunner()
BASE = tomllib.loads((EXPERIMENTS / "scenario1.toml").read_text())
BASE["sim"]["duration_s"] = 0.2  # a few link ticks: enough to run every part once
BOUNDED = settings(derandomize=True, database=None, deadline=None, print_blob=False,
                   suppress_health_check=[HealthCheck.too_slow, HealthCheck.function_scoped_fixture])


def fuzz(examples: int) -> settings:
    """Repeatable (derandomised) and bounded: `examples` cases."""
    return settings(BOUNDED, max_examples=examples)
CASE_LIMIT_S = 30  # no single case may take longer (a hang fails the test instead of stalling CI)


@contextmanager
def bounded(seconds: int) -> Iterator[None]:
    """Raise TimeoutError in the main thread if the body takes longer than `seconds`."""
    def expire(_signum: int, _frame: object) -> None:
        raise TimeoutError(f"a fuzz case took longer than {seconds} s")

    previous = signal.signal(signal.SIGALRM, expire)
    signal.alarm(seconds)
    try:
        yield
    finally:
        signal.alarm(0)
        signal.signal(signal.SIGALRM, previous)


def run_cli(*args: str):
    """Invoke rvz; check the exit contract: 0, or 2 with exactly one `error:` line on stderr."""
    with bounded(CASE_LIMIT_S):
        result = runner.invoke(app, list(args), catch_exceptions=True)
    assert result.exception is None or isinstance(result.exception, SystemExit), (
        args, repr(result.exception), result.output)
    assert "Traceback" not in result.output, (args, result.output)
    assert result.exit_code in (0, 2), (args, result.exit_code, result.output)
    if result.exit_code == 2:
        errors = [line for line in result.stderr.splitlines() if line.startswith("error:")]
        assert len(errors) == 1 and result.stderr.strip().splitlines()[-1] == errors[0], (args, result.stderr)
    return result


def snapshot(root: Path) -> dict[str, int | None]:
    """Every path under `root` and its size (None for a directory)."""
    return {str(p.relative_to(root)): None if p.is_dir() else p.stat().st_size
            for p in root.rglob("*") if not p.is_symlink()}


# ------------------------------------------------------------------------------- experiment files

SECTIONS_AND_KEYS = [(section, key) for section, table in BASE.items() if isinstance(table, dict)
                     for key in table]
VALUES = st.one_of(
    st.integers(min_value=-(2**70), max_value=2**70),
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0, -1, 0.0, -0.0, 1e-300, 1e300, -1e300, 2**63, "", "paper", "radius", True]),
    st.text(max_size=12),
    st.lists(st.floats(allow_nan=True, allow_infinity=True, width=32), max_size=4),
    st.lists(st.integers(min_value=-5, max_value=300), max_size=4),
)
MUTATIONS = st.lists(st.tuples(st.sampled_from(["set", "delete", "extra key", "drop section", "obstacle"]),
                               st.sampled_from(SECTIONS_AND_KEYS), VALUES), min_size=1, max_size=3)


def mutated(mutations: list[tuple[str, tuple[str, str], Any]]) -> dict[str, Any]:
    data = tomllib.loads(tomlkit.dumps(BASE))
    for kind, (section, key), value in mutations:
        table = data.get(section)
        if kind == "drop section":
            data.pop(section, None)
        elif kind == "obstacle":
            data["obstacles"] = [{"position_m": value, "radius_m": 0.2}] if isinstance(value, list) else value
        elif isinstance(table, dict) and kind == "set":
            table[key] = value
        elif isinstance(table, dict) and kind == "delete":
            table.pop(key, None)
        elif isinstance(table, dict):
            table[f"{key}_extra"] = value
    return data


def toml_text(data: dict[str, Any]) -> str:
    def clean(v: Any) -> Any:  # TOML has no null; tomlkit writes nan and inf as TOML's nan and inf
        return {k: clean(x) for k, x in v.items()} if isinstance(v, dict) else (
            [clean(x) for x in v] if isinstance(v, list) else v)
    return tomlkit.dumps(clean(data))


def touches_run_length(mutations: list[tuple[str, tuple[str, str], Any]]) -> bool:
    """Mutations that may ask for a long run (duration, step, rate): only loaded, not run."""
    return any(section in ("sim", "link") or kind == "drop section" for kind, (section, _), _ in mutations)


@fuzz(60)
@given(mutations=MUTATIONS, bom=st.booleans(), junk=st.one_of(st.none(), st.tuples(st.integers(0, 4000),
                                                                                     st.text(min_size=1, max_size=3))))
def test_fuzz_experiment_files(tmp_path_factory, mutations, bom, junk):
    tmp = tmp_path_factory.mktemp("exp")
    text = toml_text(mutated(mutations))
    if junk is not None:
        at = junk[0] % (len(text) + 1)
        text = text[:at] + junk[1] + text[at:]
    path = tmp / "fuzzed.toml"
    path.write_bytes((b"\xef\xbb\xbf" if bom else b"") + text.encode("utf-8", "surrogatepass"))
    run_cli("stability", str(path))
    if not touches_run_length(mutations) and junk is None:
        before = snapshot(tmp)
        result = run_cli("simulate", str(path), "--out", str(tmp / "run"), "-q")
        created = set(snapshot(tmp)) - set(before)
        assert all(p == "run" or p.startswith("run/") for p in created), created
        if result.exit_code == 0:
            assert (tmp / "run" / "metrics.csv").is_file()


# ----------------------------------------------------------------------------------- CLI options

SEGMENTS = st.sampled_from(["..", ".", "", "a", "run", "[b]x[/b]", ":smile:", "ü ñ", " ", "-rf", "~", "$HOME",
                            "out*", "telemetry_logs", "f.txt", "link"])


@pytest.fixture(scope="module")
def fuzz_file(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("fuzzfile") / "short.toml"
    path.write_text(toml_text(BASE))
    return path


@fuzz(25)
@given(segments=st.lists(SEGMENTS, min_size=1, max_size=3), force=st.booleans(),
       command=st.sampled_from(["simulate", "sweep", "compare-refused"]))
def test_fuzz_out_paths_touch_nothing_else(tmp_path_factory, monkeypatch, fuzz_file, segments, force, command):
    root = tmp_path_factory.mktemp("cwd")
    work = root / "w1" / "w2" / "w3" / "w4"  # three ".." stay inside root
    work.mkdir(parents=True)
    (work / "f.txt").write_text("the user's file")
    (work / "a").mkdir()
    (work / "a" / "notes").write_text("the user's notes")
    (work / "link").symlink_to(work / "a")
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(work))
    out = "/".join(segments)
    out = f".{out}" if out.startswith("/") else out  # relative only: the test must stay inside root
    before = snapshot(root)
    args = {"simulate": ["simulate", str(fuzz_file)],
            "sweep": ["sweep", str(fuzz_file), "--set", "consensus.k4=0.1,0.2", "-j", "1"],
            "compare-refused": ["compare", "--scenario", "1"]}[command]
    if command == "compare-refused":  # a full comparison is too long to fuzz: only its refusals are checked
        target = work / out
        if not (target.is_dir() and any(target.iterdir())) and not target.is_symlink() and not target.is_file():
            return
    result = run_cli(*args, "--out", out, "-q", *(["--force"] if force else []))
    after = snapshot(root)
    changed = {p for p in before if p in after and before[p] != after[p]}
    assert not changed and set(before) <= set(after), (out, changed)
    if result.exit_code == 0:
        made = (work / out).resolve().relative_to(root)
        parents = {str(p) for p in made.parents}  # missing parents are created, as mkdir -p does
        assert all(p == str(made) or p.startswith(f"{made}/") or (p in parents and after[p] is None)
                   for p in set(after) - set(before)), (out, made)
    else:
        assert set(after) == set(before), out


NUMBERS = st.one_of(st.floats(allow_nan=True, allow_infinity=True).map(repr),
                    st.sampled_from(["", "1e999", "-0", "0x10", "nan", "1,2", "abc", "1e-320"]))


@fuzz(60)
@given(option=st.sampled_from(["stability-margin", "tune-poles", "tune-joint", "replay-speed", "replay-to",
                               "sweep-set", "tradeoff-counts"]),
       value=st.one_of(NUMBERS, st.text(max_size=20)),
       second=NUMBERS)
def test_fuzz_cli_options(tmp_path_factory, monkeypatch, fuzz_file, short_tlog, option, value, second):
    monkeypatch.chdir(tmp_path_factory.mktemp("opt"))
    args = {
        "stability-margin": ["stability", str(fuzz_file), "--margin", value],
        "tune-poles": ["tune", "consensus", f"--poles={value},{second},-0.05", "--k4", second],
        "tune-joint": ["tune", "joint", "--q", f"{value},1", "--r", f"1,{second}", "--k-r", second],
        "replay-speed": ["replay", str(short_tlog), "--to", "udpout:127.0.0.1:9", "--speed", value],
        "replay-to": ["replay", str(short_tlog), "--to", value, "--speed", "0"],
        "sweep-set": ["sweep", str(fuzz_file), "--set", f"consensus.k4={value}", "--sample", "2", "-j", "1",
                      "-q", "--out", "s"],
        "tradeoff-counts": ["tradeoff", str(fuzz_file), "--consensus-count", "1", "--joint-rho-points", "1",
                            "--joint-split-points", "1", "--pair-speed", f"{value},{second}", "-j", "1", "-q",
                            "--out", "t", "--duration", "0.2"],
    }[option]
    if option == "replay-speed":
        try:
            speed = float(value)
        except ValueError:
            speed = 0.0
        if 0 < speed < 50:  # a slow replay is correct, not a hang; keep the suite short
            return
    run_cli(*args)


# ------------------------------------------------------------------------------------------- tlogs


@pytest.fixture(scope="module")
def short_tlog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = claim_directory(tmp_path_factory.mktemp("fuzzrun") / "run")
    execute_run(shortened(scenario(1), 2.0), ControllerChoice.CONSENSUS, run_dir)
    return run_dir / "run.tlog"


DAMAGE = st.one_of(
    st.tuples(st.just("random"), st.integers(0, 200_000), st.integers(0, 2**32)),
    st.tuples(st.just("truncate"), st.integers(0, 10**6), st.just(0)),
    st.tuples(st.just("flip bits"), st.integers(1, 50), st.integers(0, 2**32)),
    st.tuples(st.just("stamps"), st.integers(1, 20), st.integers(0, 2**32)),
    st.tuples(st.just("splice"), st.integers(0, 10**6), st.integers(0, 2**32)),
)


def damaged(original: bytes, kind: str, n: int, seed: int) -> bytes:
    rng = random.Random(seed)
    data = bytearray(original)
    if kind == "random":
        return rng.randbytes(n)
    if kind == "truncate":
        return bytes(data[: n % (len(data) + 1)])
    if kind == "flip bits":
        for _ in range(n):
            data[rng.randrange(len(data))] ^= 1 << rng.randrange(8)
    elif kind == "stamps":  # overwrite whole timestamps with anything at record starts
        i = 0
        while i < len(data):
            if rng.random() < n / 100:
                data[i:i + 8] = rng.randbytes(8)
            i += 8 + 12 + data[i + 9] if data[i + 8] == 0xFD else 8 + 8 + data[i + 9]
    else:
        at = n % len(data)
        data[at:at] = rng.randbytes(rng.randrange(1, 3000))
    return bytes(data)


@fuzz(40)
@given(damage=DAMAGE, command=st.sampled_from(["inspect", "inspect --json", "replay", "replay --speed 1000"]))
def test_fuzz_tlogs(tmp_path_factory, short_tlog, damage, command):
    path = tmp_path_factory.mktemp("tlog") / "fuzzed.tlog"
    path.write_bytes(damaged(short_tlog.read_bytes(), *damage))
    words = command.split()
    extra = ["--to", "udpout:127.0.0.1:9"] + ([] if "--speed" in words else ["--speed", "0"])
    result = run_cli(words[0], str(path), *words[1:], *(extra if words[0] == "replay" else []))
    if result.exit_code == 0 and words[0] == "inspect" and "--json" not in words:
        assert "time span:" in result.stdout


@fuzz(6)
@given(damage=DAMAGE)
def test_fuzz_tlogs_plot(tmp_path_factory, short_tlog, damage):
    work = tmp_path_factory.mktemp("plot")
    path = work / "fuzzed.tlog"
    path.write_bytes(damaged(short_tlog.read_bytes(), *damage))
    result = run_cli("plot", str(path), "--out", str(work / "plots"))
    if result.exit_code == 0:
        assert {p.name for p in (work / "plots").iterdir()} >= {"trajectories.png", "distance.png"}
