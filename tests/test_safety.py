"""Issue 10: the user's data is safe and hostile input gets an answer in bounded time. One test (or a
few) per case of the issue, named after it."""

from __future__ import annotations

import os
import random
import socket
import struct
import time
from pathlib import Path

import pytest
from pymavlink import mavutil
from typer.testing import CliRunner

from conftest import EXPERIMENTS, scenario, shortened
from rvzcli.analysis.poles import PolePlacementError, place_consensus_poles
from rvzcli.cli import app
from rvzcli.config.experiment import ExperimentError, load_experiment, parse_experiment
from rvzcli.engine.loop import ControllerChoice
from rvzcli.reporting import replay as replay_module
from rvzcli.reporting.inspect import summarize_tlog
from rvzcli.reporting.logread import TlogReader, mavutil_state, plausible_time
from rvzcli.reporting.series import extract_series
from rvzcli.studies import runs
from rvzcli.studies.runs import MARKER, execute_run, output_directory, safe_component

runner = CliRunner()
SCENARIO1 = (EXPERIMENTS / "scenario1.toml").read_text()


def invoke(*args: str):
    result = runner.invoke(app, list(args), catch_exceptions=False)
    assert "Traceback" not in result.output
    return result


def assert_one_line_error(result, *phrases: str) -> None:
    assert result.exit_code == 2, result.output
    lines = result.stderr.strip().splitlines()
    assert len(lines) == 1, result.stderr
    assert lines[0].startswith("error: ")
    for phrase in phrases:
        assert phrase in lines[0], lines[0]


def listing(root: Path) -> dict[str, bytes | None]:
    """Every path under `root` with its bytes (None for a directory)."""
    return {str(p.relative_to(root)): None if p.is_dir() else p.read_bytes()
            for p in sorted(root.rglob("*")) if not p.is_symlink()}


@pytest.fixture()
def experiment_file(tmp_path: Path) -> Path:
    """Scenario 1 cut to 1 s."""
    path = tmp_path / "short.toml"
    path.write_text(SCENARIO1.replace("duration_s = 400.0", "duration_s = 1.0"))
    return path


@pytest.fixture(scope="module")
def short_tlog(tmp_path_factory: pytest.TempPathFactory) -> Path:
    run_dir = runs.claim_directory(tmp_path_factory.mktemp("safety") / "run")
    execute_run(shortened(scenario(1), 4.0), ControllerChoice.CONSENSUS, run_dir)
    return run_dir / "run.tlog"


def record_offsets(data: bytes) -> list[int]:
    offsets, i = [], 0
    while i < len(data):
        offsets.append(i)
        i += 8 + 12 + data[i + 9]
    return offsets


# ------------------------------------------------------------------- 1. --force deletes any directory


@pytest.mark.parametrize("command", ["simulate", "sweep", "compare"])
def test_case1_force_never_deletes_a_directory_rvz_did_not_write(tmp_path, experiment_file, command):
    user_dir = tmp_path / "d"
    user_dir.mkdir()
    (user_dir / "f").write_text("x\n")
    args = {"simulate": ["simulate", str(experiment_file)],
            "sweep": ["sweep", str(experiment_file), "--set", "consensus.k4=0.1,0.2", "-j", "1"],
            "compare": ["compare"]}[command]
    result = invoke(*args, "--out", str(user_dir), "--force", "-q")
    assert_one_line_error(result, "not a directory rvz created", "it holds f")
    assert (user_dir / "f").read_text() == "x\n" and [p.name for p in user_dir.iterdir()] == ["f"]


@pytest.mark.parametrize("out", ["", ".", "..", "/", "~", "link", "file"])
def test_case1_current_parent_root_home_symlink_and_file_targets_are_refused(tmp_path, monkeypatch,
                                                                            experiment_file, out):
    work = tmp_path / "work"
    work.mkdir()
    (work / "mine.txt").write_text("keep\n")
    (work / "file").write_text("keep too\n")
    (work / "target").mkdir()
    (work / "link").symlink_to(work / "target")
    monkeypatch.chdir(work)
    monkeypatch.setenv("HOME", str(work))
    before = listing(tmp_path)
    result = invoke("simulate", str(experiment_file), "--out", os.path.expanduser(out) if out == "~" else out,
                    "--force", "-q")
    assert_one_line_error(result)
    assert listing(tmp_path) == before


def test_case1_without_force_the_refusal_says_what_is_there(tmp_path, experiment_file):
    out = tmp_path / "run"
    assert invoke("simulate", str(experiment_file), "--out", str(out), "-q").exit_code == 0
    assert_one_line_error(invoke("simulate", str(experiment_file), "--out", str(out), "-q"),
                          "already holds a run or results written by rvz", "--force")
    user_dir = tmp_path / "user"
    user_dir.mkdir()
    (user_dir / "notes.txt").write_text("mine")
    assert_one_line_error(invoke("simulate", str(experiment_file), "--out", str(user_dir), "-q"),
                          "not a directory rvz created", "notes.txt")


def test_case1_force_replaces_a_marked_run_and_leaves_no_sibling(tmp_path, experiment_file):
    out = tmp_path / "run"
    assert invoke("simulate", str(experiment_file), "--out", str(out), "-q", "-c", "joint").exit_code == 0
    assert "joint" in (out / "metrics.csv").read_text()
    assert invoke("simulate", str(experiment_file), "--out", str(out), "-q", "--force").exit_code == 0
    assert "consensus" in (out / "metrics.csv").read_text() and "joint" not in (out / "metrics.csv").read_text()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["run", "short.toml"]
    assert (out / MARKER).read_text().startswith("rvz run directory")


def test_case1_an_interrupted_forced_run_leaves_the_previous_one_whole(tmp_path, monkeypatch, experiment_file):
    out = tmp_path / "run"
    assert invoke("simulate", str(experiment_file), "--out", str(out), "-q").exit_code == 0
    before = listing(out)

    def interrupt(*_args, **_kwargs):
        raise KeyboardInterrupt

    monkeypatch.setattr(runs, "write_results", interrupt)
    result = invoke("simulate", str(experiment_file), "--out", str(out), "-q", "--force")
    assert result.exit_code == 130
    assert listing(out) == before
    leftovers = [p for p in tmp_path.iterdir() if p.name.startswith(".run.rvz-new-")]
    assert len(leftovers) == 1 and str(leftovers[0]) in " ".join(result.stderr.split())
    assert (leftovers[0] / "INCOMPLETE").read_text() == "incomplete: interrupted\n"


def test_case1_a_crash_inside_the_swap_leaves_the_old_or_the_new_run_whole(tmp_path, monkeypatch):
    target = runs.claim_directory(tmp_path / "run")
    (target / "run.tlog").write_bytes(b"old")
    calls = []
    real_replace = os.replace

    def crash_on_second(src, dst):
        calls.append((src, dst))
        if len(calls) == 2:
            raise OSError("power cut")
        real_replace(src, dst)

    monkeypatch.setattr(runs.os, "replace", crash_on_second)
    with pytest.raises(OSError, match="power cut"), output_directory(target, force=True) as work:
        (work / "run.tlog").write_bytes(b"new")
    old_aside, new = calls[0][1], calls[1][0]
    assert (Path(old_aside) / "run.tlog").read_bytes() == b"old"
    assert (Path(new) / "run.tlog").read_bytes() == b"new"
    assert ".rvz-old-" in str(old_aside) and ".rvz-new-" in str(new)


# ------------------------------------------------------------ 2. a run that never starts destroys the old


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_case2_a_serve_that_never_starts_leaves_the_old_run_intact(tmp_path, experiment_file):
    old = tmp_path / "OLDRUN"
    assert invoke("simulate", str(experiment_file), "--out", str(old), "-q").exit_code == 0
    before = listing(tmp_path)
    started = time.monotonic()
    result = invoke("serve", str(experiment_file), "--link", f"udpin:127.0.0.1:{free_udp_port()}",
                    "--connect-timeout", "1", "--out", str(old), "--force", "-q")
    assert time.monotonic() - started < 10
    assert result.exit_code == 2 and "Traceback" not in result.output
    assert result.stderr.strip().splitlines()[1:] == [  # after the "waiting up to 1 s ..." note
        f"error: --link udpin:127.0.0.1:{result.stderr.split(':')[2].split()[0]}: no peer sent a packet within 1 s "
        "(see --connect-timeout)"]
    assert listing(tmp_path) == before


# ------------------------------------------------------------------- 3. the experiment's name as a path


@pytest.mark.parametrize(("name", "expected"), [("../../x", "_.._x"), ("a/b", "a_b"), ("", "experiment"),
                                                ("..", "experiment"), ("-rf", "rf"), ("ok-1.2", "ok-1.2")])
def test_case3_names_become_one_safe_path_component(name, expected):
    assert safe_component(name) == expected
    assert "/" not in safe_component(name) and not safe_component(name).startswith(".")


@pytest.mark.parametrize("name", ["../../x", "a/b", ""])
def test_case3_a_run_named_by_its_file_stays_in_telemetry_logs(tmp_path, monkeypatch, experiment_file, name):
    work = tmp_path / "work"
    work.mkdir()
    monkeypatch.chdir(work)
    path = tmp_path / "named.toml"
    path.write_text(experiment_file.read_text().replace('name = "scenario1"', f'name = "{name}"'))
    assert load_experiment(path).name == name
    assert invoke("simulate", str(path), "-q").exit_code == 0
    created = [p for p in tmp_path.rglob("*") if p.is_dir() and (p / "run.tlog").exists()]
    assert len(created) == 1 and created[0].parent == work / "telemetry_logs"
    assert created[0].name == f"{safe_component(name)}-consensus"


# ----------------------------------------------------------------------------- 4. corrupt timestamps


def corrupted(short_tlog: Path, tmp_path: Path, record: int, stamp: int | None = None,
              flip_high_byte: bool = False) -> Path:
    data = bytearray(short_tlog.read_bytes())
    offset = record_offsets(bytes(data))[record]
    if flip_high_byte:
        data[offset] ^= 0xFF
    if stamp is not None:
        data[offset:offset + 8] = struct.pack(">Q", stamp)
    path = tmp_path / "corrupt.tlog"
    path.write_bytes(bytes(data))
    return path


def test_case4_a_flipped_first_timestamp_is_reported_and_skipped(tmp_path, short_tlog):
    path = corrupted(short_tlog, tmp_path, 0, flip_high_byte=True)
    clean, damaged = summarize_tlog(short_tlog), summarize_tlog(path)
    assert damaged.start_unix_s == clean.start_unix_s and damaged.end_unix_s == clean.end_unix_s
    assert [(i.offset, "outside 2000-2100" in i.reason) for i in damaged.account.implausible] == [(0, True)]
    for args in ((str(path),), (str(path), "--json")):
        result = invoke("inspect", *args)
        assert result.exit_code == 0
        assert "1 record(s) carry implausible timestamps" in " ".join(result.stderr.split())
        assert "first at byte 0" in " ".join(result.stderr.split())
    series, reference = extract_series(path), extract_series(short_tlog)
    assert series.start_unix_s == reference.start_unix_s and series.end_s == reference.end_s == pytest.approx(3.98)
    assert series.uav.time_s.min() == 0.0 and len(series.uav.time_s) == len(reference.uav.time_s)


def send_replay(path: Path, speed: float) -> tuple[replay_module.ReplayResult, float]:
    """Replay `path` to a loopback socket; the result and the wall-clock seconds it took."""
    receiver = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    receiver.bind(("127.0.0.1", 0))
    try:
        started = time.monotonic()
        result = replay_module.replay(path, replay_module.Target("udpout", "127.0.0.1", receiver.getsockname()[1]),
                                      speed)
        return result, time.monotonic() - started
    finally:
        receiver.close()


@pytest.mark.parametrize("bad_stamp", ["2^52 us later", "0x7fff..."])
def test_case4_replay_of_a_jumped_timestamp_does_not_wait_for_it(tmp_path, short_tlog, bad_stamp):
    offsets = record_offsets(short_tlog.read_bytes())
    k = len(offsets) // 2
    (original,) = struct.unpack(">Q", short_tlog.read_bytes()[offsets[k]:offsets[k] + 8])
    stamp = original + 2**52 if bad_stamp == "2^52 us later" else 0x7FFF_FFFF_FFFF_FFFF
    path = corrupted(short_tlog, tmp_path, k, stamp=stamp)
    messages = list(TlogReader(path).messages())
    assert [i for i, m in enumerate(messages) if not plausible_time(m)] == [k]
    result, wall = send_replay(path, speed=40.0)
    assert result.packets_sent == len(offsets)
    assert result.log_span_s == pytest.approx(3.98, abs=0.03)  # 4 s of log, its last tick at 3.98 s
    assert 3.98 / 40 * 0.9 < wall < 3.0  # paced by the plausible stamps only
    assert invoke("replay", str(path), "--to", "udpout:127.0.0.1:9", "--speed", "1000").exit_code == 0


def test_case4_replay_waits_at_most_the_cap_between_packets(tmp_path, short_tlog, monkeypatch):
    """A log with a real 1000 s gap in the middle (every later record 1000 s on), at speed 100: 10 s
    of waiting uncapped, the cap with it."""
    data = bytearray(short_tlog.read_bytes())
    for o in record_offsets(bytes(data))[len(record_offsets(bytes(data))) // 2:]:
        (stamp,) = struct.unpack(">Q", data[o:o + 8])
        data[o:o + 8] = struct.pack(">Q", stamp + 1000 * 10**6)
    path = tmp_path / "gap.tlog"
    path.write_bytes(bytes(data))
    assert summarize_tlog(path).account.implausible == []  # a gap within a day is plausible
    monkeypatch.setattr(replay_module, "MAX_WAIT_S", 0.2)
    result, wall = send_replay(path, speed=100.0)
    assert result.log_span_s == pytest.approx(1003.98, abs=0.03)
    assert 0.2 < wall < 0.2 + 3.0


def test_case4_non_regular_files_are_refused_at_once(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    for path in (fifo, Path("/dev/zero")):
        for command in ("inspect", "plot", "replay"):
            started = time.monotonic()
            result = invoke(command, str(path), *(("--speed", "0") if command == "replay" else ()))
            assert time.monotonic() - started < 5
            assert_one_line_error(result, "not a regular file")


def read_seconds(path: Path) -> float:
    started = time.perf_counter()
    for _ in TlogReader(path).messages():
        pass
    return time.perf_counter() - started


def test_case4_garbage_costs_at_most_about_twice_a_real_tlog(tmp_path, short_tlog):
    size = short_tlog.stat().st_size
    rng = random.Random(10)
    kinds = {"zeros": bytes(size), "random": rng.randbytes(size), "magic bytes": b"\xfd\xfe" * (size // 2)}
    real = min(read_seconds(short_tlog) for _ in range(2))
    for name, data in kinds.items():
        path = tmp_path / f"{name.replace(' ', '_')}.bin"
        path.write_bytes(data)
        garbage = min(read_seconds(path) for _ in range(2))
        assert garbage < 2.0 * real + 0.02, (name, garbage, real)


# ----------------------------------------------------------------- 5. garbage on the live link


def garbage_datagrams(count: int, seed: int) -> list[bytes]:
    """Empty, random, fake MAVLink 1/2 headers, whole packets with a bad CRC, 65 KB ones."""
    from udp_peers import UAV, UAV_CTRL, encoder, setpoint

    rng = random.Random(seed)
    good = setpoint(encoder(UAV_CTRL), UAV, 0, (0.0, 0.0, 0.0))
    out = []
    for i in range(count):
        kind = i % 6
        if kind == 0:
            out.append(b"")
        elif kind == 1:
            out.append(rng.randbytes(rng.randint(1, 300)))
        elif kind == 2:  # MAVLink 2 header, any id (mostly unknown to the common dialect), random rest
            length = rng.randint(0, 255)
            out.append(bytes([0xFD, length, 0, rng.randint(0, 255), 77, 1]) + rng.randbytes(3 + length + 2))
        elif kind == 3:  # MAVLink 1 header
            length = rng.randint(0, 255)
            out.append(bytes([0xFE, length, rng.randint(0, 255), 77, 1]) + rng.randbytes(1 + length + 2))
        elif kind == 4:
            bad = bytearray(good)
            bad[-2] ^= 0x55
            out.append(bytes(bad))
        else:
            out.append(rng.randbytes(65_000) if i % 60 == 5 else bytes([0xFD, 9, 2]) + rng.randbytes(30))
    return out


def test_case5_garbage_on_the_live_link_never_enters_the_tlog(tmp_path):
    from test_serve import LOCKSTEP, hover_and_drive
    from udp_peers import ScriptedController, start_run

    garbage = garbage_datagrams(3000, seed=5)
    slices = {ms: garbage[i * 30:(i + 1) * 30] for i, ms in enumerate(range(0, 2000, 20))}  # 100 ticks

    def answer(ms, latest):  # at most one 65 KB datagram a tick: within the receiver's socket buffer
        return [*slices.get(ms, []), *hover_and_drive(ms, latest)]

    run = start_run(shortened(scenario(1), 2.0), tmp_path / "dirty", LOCKSTEP)
    ScriptedController(run.address, answer).start()
    result = run.join()
    tlog = run.run_dir / "run.tlog"
    account = summarize_tlog(tlog).account
    assert account.skipped == [] and account.truncated_bytes == 0 and not account.unknown_ids
    assert account.messages == result.packets
    with mavutil_state(mavlink2=True, dialect="all"):
        log = mavutil.mavlogfile(str(tlog), robust_parsing=True)
        kinds = [m.get_type() for m in iter(log.recv_msg, None)]
        log.close()
    assert "BAD_DATA" not in kinds and not any(k.startswith("UNKNOWN") for k in kinds)
    assert kinds.count("LOCAL_POSITION_NED") == 2 * 100  # both vehicles, t = 0 .. 1.98 s at 50 Hz
    metrics = runs.read_metrics(run.run_dir)
    refused = {k.removeprefix("link_not_logged_"): int(v) for k, v in metrics.items()
               if k.startswith("link_not_logged_")}
    assert refused["empty_datagram"] == 500
    assert sum(refused.values()) >= 2500


# ----------------------------------------------------------------------- 6. sweeps planned in memory


@pytest.mark.parametrize("sets", [["consensus.k4=0.1:0.4:10000000"],
                                  ["consensus.k4=0.1:0.4:1001", "consensus.k1=0.1:0.4:1000"]])
def test_case6_a_sweep_above_the_cap_is_refused_before_anything_is_built(tmp_path, monkeypatch,
                                                                         experiment_file, sets):
    monkeypatch.chdir(tmp_path)
    started = time.monotonic()
    result = invoke("sweep", str(experiment_file), *(a for s in sets for a in ("--set", s)), "-q")
    assert time.monotonic() - started < 5
    assert_one_line_error(result, "1,000,000")
    assert "--sample" in result.stderr
    assert not (tmp_path / "telemetry_logs").exists()


# ------------------------------------------------------------------------------------------ 7. smaller


def test_case7_an_interruption_while_writing_results_leaves_no_part_file(tmp_path, monkeypatch):
    from rvzcli.core import csvfiles

    run_dir = runs.claim_directory(tmp_path / "run")
    parts = []

    def interrupting_replace(src, dst):  # Ctrl-C once the part file is written, before it is renamed
        parts.append(Path(src).name)
        raise KeyboardInterrupt

    monkeypatch.setattr(csvfiles.os, "replace", interrupting_replace)
    with pytest.raises(KeyboardInterrupt):
        execute_run(shortened(scenario(1), 1.0), ControllerChoice.CONSENSUS, run_dir)
    assert (run_dir / "INCOMPLETE").read_text() == "incomplete: interrupted\n"
    assert sorted(p.name for p in run_dir.iterdir()) == [MARKER, "INCOMPLETE", "experiment.toml", "run.tlog"]
    assert parts == ["timeseries.csv.part"]  # it was there, and is gone


def test_case7_huge_poles_are_one_line(tmp_path):
    with pytest.raises(PolePlacementError, match="overflow"):
        place_consensus_poles((-1e300, -1e300, -1e300), 0.2)
    assert_one_line_error(invoke("tune", "consensus", "--poles=-1e300,-1e300,-1e300"), "overflow")
    assert invoke("tune", "consensus", "--poles=-0.2+0.2j,-0.2-0.2j,-0.05").exit_code == 0


def test_case7_a_rendezvous_point_off_the_ground_is_refused():
    with pytest.raises(ExperimentError, match=r"\[rendezvous\] point_m: z must be 0"):
        parse_experiment(SCENARIO1.replace("point_m = [5.0, 2.0, 0.0]", "point_m = [5.0, 2.0, 1.5]"), "x.toml")
    assert parse_experiment(SCENARIO1, "x.toml").rendezvous.point_m == (5.0, 2.0, 0.0)


def test_case7_markup_in_paths_is_printed_as_written(tmp_path, experiment_file):
    out = tmp_path / "[b]bold[/b] :smile: [red]"
    result = invoke("simulate", str(experiment_file), "--out", str(out), "-q")
    assert result.exit_code == 0
    printed = " ".join(result.stdout.split())
    assert "[b]bold[/b]" in printed and ":smile: [red]" in printed
    assert_one_line_error(invoke("inspect", str(tmp_path / "[b]x[/b].tlog")), "[b]x[/b].tlog")


@pytest.mark.parametrize("margin", ["-1", "nan", "inf"])
def test_case7_stability_margin_must_be_a_finite_rate_at_least_zero(experiment_file, margin):
    assert_one_line_error(invoke("stability", str(experiment_file), "--margin", margin), "--margin")


def test_case7_stability_margin_zero_and_positive_are_accepted(experiment_file):
    assert invoke("stability", str(experiment_file), "--margin", "0").exit_code == 0
    assert invoke("stability", str(experiment_file), "--margin", "0.05").exit_code == 0


def test_case7_a_utf8_file_with_a_byte_order_mark_loads(tmp_path, experiment_file):
    path = tmp_path / "bom.toml"
    path.write_bytes(b"\xef\xbb\xbf" + experiment_file.read_bytes())
    assert load_experiment(path) == load_experiment(experiment_file)


def test_plot_never_overwrites_a_figure_it_did_not_write(tmp_path, short_tlog):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "distance.png").write_bytes(b"the user's own figure")
    assert_one_line_error(invoke("plot", str(short_tlog), "--out", str(mine)), "distance.png", "did not write")
    assert (mine / "distance.png").read_bytes() == b"the user's own figure"
    fresh = tmp_path / "fresh"
    assert invoke("plot", str(short_tlog), "--out", str(fresh)).exit_code == 0
    assert invoke("plot", str(short_tlog), "--out", str(fresh)).exit_code == 0  # its own figures: replaced
