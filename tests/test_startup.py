"""Start-up: importing the CLI (and listing its help) loads none of the heavy libraries; each command
imports what it runs when it runs. Checked on sys.modules in a fresh interpreter, not on the clock."""

from __future__ import annotations

import json
import subprocess
import sys
import warnings
from pathlib import Path

from typer.testing import CliRunner

from rvzcli.cli import app
from rvzcli.cli.common import user_errors

HEAVY = ("numba", "matplotlib", "scipy", "pandas", "pymavlink")

runner = CliRunner()


def heavy_modules_after(code: str, cwd: Path) -> dict[str, list[str]]:
    """Run `code` in a fresh interpreter in `cwd` (an empty directory: nothing there shadows a module);
    which of HEAVY (and numpy) it left in sys.modules, and what it printed before the JSON report."""
    probe = (f"{code}\nimport json, sys\n"
             f"print(json.dumps(sorted(m for m in ('numpy', *{HEAVY!r}) if m in sys.modules)))")
    done = subprocess.run([sys.executable, "-c", probe], capture_output=True, text=True, timeout=120, check=True,
                          cwd=cwd)
    *output, report = done.stdout.splitlines()
    return {"loaded": json.loads(report), "output": output}


def test_importing_the_cli_loads_no_heavy_library(tmp_path: Path) -> None:
    loaded = heavy_modules_after("import rvzcli.cli", tmp_path)["loaded"]
    assert [m for m in HEAVY if m in loaded] == []
    assert "numpy" not in loaded


def test_help_of_the_app_and_of_simulate_loads_no_heavy_library_and_lists_the_plugins(tmp_path: Path) -> None:
    code = ("from typer.testing import CliRunner\nfrom rvzcli.cli import app\n"
            "for args in (['--help'], ['simulate', '--help'], ['sweep', '--help'], ['tradeoff', '--help'], "
            "['plot', '--help'], ['serve', '--help'], ['bench', '--help'], ['stability', '--help'], "
            "['keys', '--help']):\n"
            "    result = CliRunner().invoke(app, args, env={'COLUMNS': '200'})\n"
            "    assert result.exit_code == 0, (args, result.output)\n"
            "    if args == ['simulate', '--help']:\n"
            "        print(' '.join(result.output.split()))\n")
    report = heavy_modules_after(code, tmp_path)
    assert [m for m in HEAVY if m in report["loaded"]] == []
    simulate_help = report["output"][-1]
    assert "Rendezvous controller plug-in: consensus, joint" in simulate_help  # registry.names(), no numba


def test_rvz_help_lists_every_command() -> None:
    result = runner.invoke(app, ["--help"], env={"COLUMNS": "200"})
    assert result.exit_code == 0
    for command in ("simulate", "compare", "serve", "inspect", "plot", "replay", "stability", "sweep",
                    "tradeoff", "bench", "keys", "tune"):
        assert f" {command} " in result.output


def test_the_one_line_warning_display_is_installed_only_inside_user_errors(capsys) -> None:
    before = warnings.showwarning
    with user_errors():
        assert warnings.showwarning is not before
        warnings.warn("the sky is falling", stacklevel=1)
    assert warnings.showwarning is before  # importing or using the CLI leaves other code's display alone
    err = capsys.readouterr().err
    assert err.splitlines() == ["warning: the sky is falling"]


def test_the_program_keeps_its_exit_codes_and_one_line_errors(tmp_path: Path) -> None:
    """`python -m rvzcli` runs `main()` (the app, then gc.freeze): usage and user errors still exit 2
    with one line, help exits 0."""
    def run(*args: str) -> subprocess.CompletedProcess[str]:
        return subprocess.run([sys.executable, "-m", "rvzcli", *args], capture_output=True, text=True, timeout=120,
                              cwd=tmp_path)

    assert run("--help").returncode == 0
    unknown = run("simulate", "--controller", "nosuch", "--out", "never-written")
    assert unknown.returncode == 2
    assert unknown.stderr.splitlines() == [unknown.stderr.strip()] and "unknown controller 'nosuch'" in unknown.stderr
    usage = run("replay")  # the tlog argument is missing
    assert usage.returncode == 2 and len(usage.stderr.strip().splitlines()) == 1
    assert list(tmp_path.iterdir()) == []  # nothing written


def test_a_run_loads_the_compiled_engine_without_scipy_linalg(tmp_path: Path) -> None:
    """numba's BLAS probe would import all of scipy.linalg (rvzcli.core.numba_start keeps it out); a
    plug-in that does use np.dot still compiles, its dot product the same as numpy's."""
    code = ("import dataclasses, sys\nimport numpy as np\nfrom numba import njit\n"
            "from rvzcli.config.experiment import load_experiment\nfrom rvzcli.config.scenarios import scenario_path\n"
            "from rvzcli.engine.loop import simulate\n"
            "exp = load_experiment(scenario_path(1))\n"
            "exp = dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=0.1))\n"
            "assert simulate(exp, 'consensus').packets > 0\n"
            "print('scipy.linalg' in sys.modules)\n"
            "a = np.arange(3.0)\n"
            "print(njit(lambda x: np.dot(x, x))(a) == np.dot(a, a))\n")
    report = heavy_modules_after(code, tmp_path)
    assert report["output"][-2:] == ["False", "True"]
