"""Regenerate, or check, what README.md quotes from rvz's own output, and measure the timings it quotes.

The table of contents between `<!-- toc -->` and `<!-- /toc -->` is made from the headings.

Quoted outputs: each ```text block in README.md that follows a line `<!-- readme-figures: NAME -->` is the
output of the command that NAME stands for in BLOCKS below, run in a scratch directory (so paths read
`telemetry_logs/compare/...` as for a user who ran `rvz compare` in a clone):

    .venv/bin/python scripts/readme_figures.py            # check: exit 1 and a diff if a block is stale
    .venv/bin/python scripts/readme_figures.py --write    # rewrite the blocks in README.md
    .venv/bin/python scripts/readme_figures.py --timings  # measure the timings the README quotes (minutes)

tests/test_readme.py runs the check, so a change to what rvz prints fails the suite until the README is
regenerated. Timings depend on the machine and its load, so they are not checked: the README says where
and with which command they were measured (this script's --timings).
"""

from __future__ import annotations

import argparse
import contextlib
import difflib
import os
import re
import shlex
import subprocess
import sys
import tempfile
import time
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
README = ROOT / "README.md"
MARKER = re.compile(r"^<!-- readme-figures: (?P<name>[\w-]+) -->$")
TOC_START, TOC_END = "<!-- toc -->", "<!-- /toc -->"
PAPER_POLES = "--poles=-0.11717+0.17922j,-0.11717-0.17922j,-0.029663"


@dataclass(frozen=True)
class Block:
    """A quoted output: the rvz arguments, and whether the block shows the command line itself. With
    `after_steps`, the arguments run after the README's ```sh block marked `<!-- readme-steps: NAME -->`."""

    args: tuple[str, ...]
    show_command: bool = False
    after_steps: str | None = None


# `compare` runs first: `inspect` reads the run it wrote. Paths are relative to the scratch directory.
BLOCKS: dict[str, Block] = {
    "compare": Block(("compare",)),
    "inspect": Block(("inspect", "telemetry_logs/compare/scenario1-consensus/run.tlog"), show_command=True),
    "tune-consensus": Block(("tune", "consensus", PAPER_POLES, "--k4", "0.2"), show_command=True),
    "tune-joint": Block(("tune", "joint", "--q", "1,1", "--r", "63.48,137.43"), show_command=True),
    "stability": Block(("stability", "experiments/scenario1.toml"), show_command=True),
    "five-minutes": Block(("sweep", "my_scenario.toml", "--set", "rendezvous.point_m=[4,3,0],[5,2,0]", "-c", "joint",
                           "-c", "consensus", "--jobs", "1", "--out", "runs/mine-sweep", "-q"), show_command=True,
                          after_steps="five-minutes"),
}
STEPS = re.compile(r"^<!-- readme-steps: (?P<name>[\w-]+) -->$")
RVZ = ".venv/bin/rvz "


@contextlib.contextmanager
def scratch_directory(keep: Path | None = None) -> Iterator[Path]:
    """A working directory holding a copy of experiments/: temporary, or `keep` (created, left in place)."""
    previous = Path.cwd()
    with contextlib.ExitStack() as stack:
        work = keep if keep is not None else Path(stack.enter_context(tempfile.TemporaryDirectory(prefix="rvz-")))
        (work / "experiments").mkdir(parents=True)
        for source in (ROOT / "experiments").glob("*.toml"):
            (work / "experiments" / source.name).write_text(source.read_text())
        os.chdir(work)
        try:
            yield work
        finally:
            os.chdir(previous)


def rvz_output(args: tuple[str, ...]) -> str:
    """What `rvz ARGS` prints (stdout and stderr, 80 columns as on a default terminal), trailing blanks cut."""
    from typer.testing import CliRunner

    from rvzcli.cli import app

    result = CliRunner().invoke(app, list(args), catch_exceptions=False, env={"COLUMNS": "80"})
    if result.exit_code != 0:
        raise SystemExit(f"rvz {shlex.join(args)} exited with {result.exit_code}:\n{result.output}")
    return "\n".join(line.rstrip() for line in result.output.splitlines()).strip("\n")


def steps(readme: str, name: str) -> list[str]:
    """The command lines of the ```sh block after `<!-- readme-steps: NAME -->` (comments and blanks dropped)."""
    lines = readme.splitlines()
    for i, line in enumerate(lines):
        if (match := STEPS.match(line)) is not None and match["name"] == name:
            end = lines.index("```", i + 2)
            return [ln for ln in lines[i + 2:end] if ln.strip() and not ln.lstrip().startswith("#")]
    raise SystemExit(f"README.md has no ```sh block after <!-- readme-steps: {name} -->")


def run_step(line: str, cwd: Path) -> str:
    """One README command line as a user pastes it: `.venv/bin/rvz ...` in-process, anything else by bash."""
    if line.startswith(RVZ):
        return rvz_output(tuple(shlex.split(line[len(RVZ):])))
    done = subprocess.run(["bash", "-c", line], cwd=cwd, capture_output=True, text=True, timeout=60)
    if done.returncode != 0:
        raise SystemExit(f"README step {line!r} failed: {done.stderr.strip()}")
    return done.stdout


def render_blocks(readme: str | None = None, keep: Path | None = None) -> dict[str, str]:
    """Every quoted block's text, freshly computed (steps taken from `readme`, default README.md), in a
    scratch directory, or in `keep`, which then holds what the commands wrote."""
    readme = README.read_text() if readme is None else readme
    blocks = {}
    with scratch_directory(keep) as work:
        for name, block in BLOCKS.items():
            if block.after_steps is not None:
                for line in steps(readme, block.after_steps):
                    run_step(line, work)
            text = rvz_output(block.args)
            blocks[name] = f"$ rvz {shlex.join(block.args)}\n{text}" if block.show_command else text
    return blocks


def quoted_blocks(readme: str) -> dict[str, str]:
    """NAME -> the text of the ```text block after its marker, as README.md has it now."""
    lines = readme.splitlines()
    found = {}
    for i, line in enumerate(lines):
        match = MARKER.match(line)
        if match is None:
            continue
        if lines[i + 1] != "```text":
            raise SystemExit(f"README.md:{i + 2}: a ```text block must follow {line}")
        end = lines.index("```", i + 2)
        found[match["name"]] = "\n".join(lines[i + 2:end])
    return found


def with_blocks(readme: str, blocks: dict[str, str]) -> str:
    """README text with each marked block replaced by blocks[NAME]."""
    lines = readme.splitlines()
    out: list[str] = []
    i = 0
    while i < len(lines):
        out.append(lines[i])
        match = MARKER.match(lines[i])
        if match is not None and match["name"] in blocks:
            end = lines.index("```", i + 2)
            out += ["```text", *blocks[match["name"]].splitlines(), "```"]
            i = end
        i += 1
    return "\n".join(out) + "\n"


def stale_blocks(readme: str, blocks: dict[str, str]) -> list[str]:
    """A unified diff per block whose README text differs from the command's output (empty: all current)."""
    quoted = quoted_blocks(readme)
    problems = [f"README.md has no block <!-- readme-figures: {name} -->" for name in blocks if name not in quoted]
    for name in quoted.keys() & blocks.keys():
        if quoted[name] != blocks[name]:
            diff = difflib.unified_diff(quoted[name].splitlines(), blocks[name].splitlines(),
                                        f"README.md ({name})", f"rvz {shlex.join(BLOCKS[name].args)}", lineterm="")
            problems.append("\n".join(diff))
    return problems


def heading_anchor(heading: str) -> str:
    """GitHub's anchor of a heading: lower case, punctuation dropped, spaces to hyphens."""
    return re.sub(r"[^\w\- ]", "", heading.strip().lower()).replace(" ", "-")


def table_of_contents(readme: str) -> str:
    """A bullet list of the ## and ### headings outside code blocks, linked to their anchors."""
    items, fenced = [], False
    for line in readme.splitlines():
        if line.startswith("```"):
            fenced = not fenced
        elif not fenced and (match := re.match(r"^(##|###) (.+)$", line)):
            indent = "  " if match[1] == "###" else ""
            items.append(f"{indent}- [{match[2].replace('`', '')}](#{heading_anchor(match[2])})")
    return "\n".join(items)


def with_toc(readme: str) -> str:
    """README text with the list between TOC_START and TOC_END regenerated."""
    start, end = readme.index(TOC_START) + len(TOC_START), readme.index(TOC_END)
    return readme[:start] + "\n" + table_of_contents(readme) + "\n" + readme[end:]


def stale_toc(readme: str) -> list[str]:
    if TOC_START not in readme or TOC_END not in readme:
        return [f"README.md has no {TOC_START} ... {TOC_END} table of contents"]
    return [] if with_toc(readme) == readme else ["README.md: the table of contents differs from the headings "
                                                  "(scripts/readme_figures.py --write)"]


# ----------------------------------------------------------------------------------------- timings


def timed(command: list[str], cwd: Path, label: str) -> float:
    """Wall-clock seconds of one command (its output discarded), printed as it finishes."""
    started = time.monotonic()
    subprocess.run(command, cwd=cwd, check=True, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    seconds = time.monotonic() - started
    print(f"{label:<58} {seconds:8.1f} s", flush=True)
    return seconds


def lockstep_serve_seconds(work: Path, rvz: str) -> float:
    """A full-length lock-step `rvz serve` flown by experiments/external_consensus.py (scenario 1)."""
    port = "14597"
    started = time.monotonic()
    serve = subprocess.Popen([rvz, "serve", "experiments/scenario1.toml", "--link", f"udpin:127.0.0.1:{port}",
                              "--out", "serve", "-q"], cwd=work, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        subprocess.run([sys.executable, str(ROOT / "experiments" / "external_consensus.py"),
                        "experiments/scenario1.toml", "--link", f"udpout:127.0.0.1:{port}"],
                       cwd=work, check=True, stdout=subprocess.DEVNULL, timeout=300)
        serve.wait(timeout=300)
    finally:
        if serve.poll() is None:
            serve.kill()
    seconds = time.monotonic() - started
    print(f"{'lock-step serve + external_consensus.py, full scenario 1':<58} {seconds:8.1f} s", flush=True)
    return seconds


def measure_timings() -> None:
    """The timings README.md quotes, on this machine now (takes several minutes; run it on an idle machine)."""
    bin_dir = Path(sys.executable).parent
    rvz = str(bin_dir / "rvz")
    print(f"load average before: {os.getloadavg()[0]:.2f}; {os.cpu_count()} cores")
    with tempfile.TemporaryDirectory(prefix="rvz-timings-") as tmp:
        work = Path(tmp)
        (work / "experiments").mkdir()
        for source in (ROOT / "experiments").glob("*.toml"):
            (work / "experiments" / source.name).write_text(source.read_text())
        timed([rvz, "compare", "-q"], work, "rvz compare (four full runs, tlogs and CSVs)")
        tlog = "telemetry_logs/compare/scenario1-consensus/run.tlog"
        replay = timed([rvz, "replay", tlog, "--speed", "0", "--to", "udpout:127.0.0.1:14598"], work,
                       "rvz replay --speed 0 (64,593 packets to a closed UDP port)")
        print(f"{'  replay rate':<58} {64593 / replay:8.0f} packets/s")
        lockstep_serve_seconds(work, rvz)
        timed([rvz, "tradeoff", "-q", "--out", "tradeoff"], work, "rvz tradeoff (237 runs, default families)")
        timed([sys.executable, str(ROOT / "scripts" / "calibrate.py")], work, "scripts/calibrate.py")
        started = time.monotonic()
        suite = subprocess.run([str(bin_dir / "pytest"), "-q", "-p", "no:cacheprovider"], cwd=ROOT,
                               capture_output=True, text=True)
        last = suite.stdout.strip().splitlines()[-1] if suite.stdout.strip() else f"exit {suite.returncode}"
        print(f"{'pytest -q (the whole suite): ' + last:<58} {time.monotonic() - started:8.1f} s", flush=True)
    print(f"load average after: {os.getloadavg()[0]:.2f}")
    print("rvz bench prints its own figures: run `.venv/bin/rvz bench`")


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    group = parser.add_mutually_exclusive_group()
    group.add_argument("--write", action="store_true", help="rewrite the quoted blocks in README.md")
    group.add_argument("--timings", action="store_true", help="measure the timings the README quotes")
    options = parser.parse_args()
    if options.timings:
        measure_timings()
        return 0
    readme = README.read_text()
    blocks = render_blocks(readme)
    if options.write:
        README.write_text(with_toc(with_blocks(readme, blocks)))
        print(f"wrote {len(blocks)} blocks into {README}")
        return 0
    problems = stale_toc(readme) + stale_blocks(readme, blocks)
    for problem in problems:
        print(problem)
    print("README.md: every quoted output is current" if not problems else f"{len(problems)} stale block(s)")
    return 1 if problems else 0


if __name__ == "__main__":
    sys.exit(main())
