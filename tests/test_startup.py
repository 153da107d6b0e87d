"""Start-up: importing the CLI (and listing its help) loads none of the heavy libraries; each command
imports what it runs when it runs. Checked on sys.modules in a fresh interpreter, not on the clock."""

from __future__ import annotations

import importlib
import json
import os
import subprocess
import sys
import warnings
from pathlib import Path

import typer
from typer.testing import CliRunner

from rvzcli.cli import COMMANDS, app, build_command
from rvzcli.cli.common import user_errors
from rvzcli.core.lazy_jit import typed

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


def test_rvz_help_imports_no_command_module_and_lists_what_typer_lists(tmp_path: Path) -> None:
    """`rvz --help` lists the commands from COMMANDS alone (no command's module imported, no option
    built), and prints what typer prints for an app with every command registered."""
    code = ("import sys\nfrom typer.testing import CliRunner\nfrom rvzcli.cli import app\n"
            "result = CliRunner().invoke(app, ['--help'], env={'COLUMNS': '200'})\n"
            "assert result.exit_code == 0, result.output\n"
            "from rvzcli.cli import COMMANDS\n"
            "modules = {f'rvzcli.cli.{m}' for m, _ in COMMANDS.values()} | {'rvzcli.cli.common'}\n"
            "print(sorted(modules & set(sys.modules)))\n"
            "print('pydantic' in sys.modules, 'markdown_it' in sys.modules, 'rich.markdown' in sys.modules)\n"
            "import rich.markdown, typer.rich_utils\n"  # rich's own module now; typer's Markdown makes rich's
            "print(type(typer.rich_utils.Markdown('*x*')) is rich.markdown.Markdown, 'markdown_it' in sys.modules)")
    assert heavy_modules_after(code, tmp_path)["output"][-3:] == ["[]", "False False False", "True True"]
    eager = typer.Typer(name="rvz", help=app.info.help, no_args_is_help=True, pretty_exceptions_enable=False,
                        add_completion=False)
    for module in dict.fromkeys(module for module, _ in COMMANDS.values()):
        importlib.import_module(f"rvzcli.cli.{module}").register(eager)
    registered = [c.name for c in eager.registered_commands] + [g.name for g in eager.registered_groups]
    assert registered == list(COMMANDS)  # every command, in typer's order (commands, then groups)
    for width in ("80", "200"):
        lazy_help = runner.invoke(app, ["--help"], env={"COLUMNS": width})
        eager_help = runner.invoke(eager, ["--help"], env={"COLUMNS": width})
        assert lazy_help.exit_code == eager_help.exit_code == 0
        assert lazy_help.output == eager_help.output
    for name, (_, line) in COMMANDS.items():
        command = build_command(name)
        assert (command.short_help or command.help or "").split("\n\n")[0] == line, name


def test_the_rvz_help_process_imports_no_heavy_library_no_pydantic_and_no_command(tmp_path: Path) -> None:
    """The whole `python -m rvzcli --help` process (main(), its quick exit included), by -X importtime:
    typer's help formatting without rich.markdown (rvzcli.cli.import_typer_help_formatting)."""
    done = subprocess.run([sys.executable, "-X", "importtime", "-m", "rvzcli", "--help"], capture_output=True,
                          text=True, timeout=120, cwd=tmp_path, env={**os.environ, "COLUMNS": "100"})
    assert done.returncode == 0 and " simulate " in done.stdout
    imported = {line.rsplit("|", 1)[-1].strip() for line in done.stderr.splitlines() if line.startswith("import time:")}
    assert "rvzcli.cli" in imported and "typer" in imported
    for module in (*HEAVY, "numpy", "pydantic", "rich.markdown", "markdown_it",
                   *(f"rvzcli.cli.{m}" for m, _ in COMMANDS.values())):
        assert module not in imported, module


def test_a_usage_error_is_one_line_before_and_after_a_command_ran() -> None:
    for args in (["simulat"], ["simulate", "--speed", "abc"], ["keys", "--format", "nosuch"]):
        result = runner.invoke(app, args, env={"COLUMNS": "200"})
        assert result.exit_code == 2, args
        lines = result.output.strip().splitlines()
        assert len(lines) == 1 and lines[0].startswith("error: "), (args, result.output)
    assert "Did you mean 'simulate'?" in runner.invoke(app, ["simulat"]).output


def test_an_entry_point_typed_on_first_use_takes_its_signature_alone() -> None:
    """rvzcli.core.lazy_jit: as njit(signature) would at decoration, when first wanted."""
    from numba import njit
    from numba import types as nt

    @njit
    def half(x):  # type: ignore[no-untyped-def]
        return x / 2

    assert half.signatures == []
    same = typed(half, nt.float64(nt.float64))
    assert same is half and typed(half, nt.float64(nt.float64)) is half
    assert half(3) == 1.5  # an int converts to the one signature's float64
    assert half.signatures == [(nt.float64,)]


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


def test_a_run_loads_the_compiled_engine_without_scipy_linalg_or_cffi(tmp_path: Path) -> None:
    """numba's BLAS probe would import all of scipy.linalg, its cffi support cffi's C parser
    (rvzcli.core.numba_start keeps both out); a plug-in that does use np.dot still compiles, its dot
    product the same as numpy's."""
    code = ("import dataclasses, sys\nimport numpy as np\nfrom numba import njit\n"
            "from rvzcli.config.experiment import load_experiment\nfrom rvzcli.config.scenarios import scenario_path\n"
            "from rvzcli.engine.loop import simulate\n"
            "exp = load_experiment(scenario_path(1))\n"
            "exp = dataclasses.replace(exp, sim=dataclasses.replace(exp.sim, duration_s=0.1))\n"
            "assert simulate(exp, 'consensus').packets > 0\n"
            "print('scipy.linalg' in sys.modules, 'cffi' in sys.modules, 'pycparser' in sys.modules)\n"
            "a = np.arange(3.0)\n"
            "print(njit(lambda x: np.dot(x, x))(a) == np.dot(a, a))\n")
    report = heavy_modules_after(code, tmp_path)
    assert report["output"][-2:] == ["False False False", "True"]
