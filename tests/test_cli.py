"""The command line: exit statuses, one-line errors, no partial output."""

import json
import subprocess
import sys
from pathlib import Path

import pytest
from test_instance import MALFORMED, with_change

from blabench.cli import main
from blabench.instance import load_instance


def run(capsys, *argv):
    code = main(list(argv))
    out, err = capsys.readouterr()
    return code, out, err


def assert_one_error_line(err, *phrases):
    lines = err.strip().splitlines()
    assert len(lines) == 1, err
    assert lines[0].startswith("error: ")
    assert "Traceback" not in err
    for phrase in phrases:
        assert phrase in lines[0]


def test_generate_validate_show(tmp_path, capsys):
    path = tmp_path / "comb.json"
    code, out, _ = run(
        capsys, "generate", "--shape", "comb", "--robots", "32", "--seed", "7", "-o", str(path)
    )
    assert code == 0 and "comb-m32-s7" in out
    assert load_instance(path).m == 32
    code, out, _ = run(capsys, "validate", str(path))
    assert code == 0 and out.startswith("ok: ")
    png = tmp_path / "comb.png"
    code, _, _ = run(capsys, "show", str(path), "-o", str(png))
    assert code == 0
    assert png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"


def test_generate_to_stdout_with_options(capsys):
    code, out, _ = run(
        capsys,
        "generate",
        "--shape",
        "random",
        "--robots",
        "5",
        "--seed",
        "1",
        "--option",
        "vertices=30",
        "--layout",
        "side",
        "--heading",
        "normal",
    )
    assert code == 0
    d = json.loads(out)
    assert d["name"] == "random-m5-s1-side" and d["meta"]["options"]["vertices"] == 30


def test_generate_is_byte_identical_across_processes(tmp_path):
    files = []
    for k in range(2):
        path = tmp_path / f"{k}.json"
        subprocess.run(
            [
                sys.executable,
                "-m",
                "blabench.cli",
                "generate",
                "--shape",
                "spiral",
                "--robots",
                "43",
                "--seed",
                "9",
                "-o",
                str(path),
            ],
            check=True,
        )
        files.append(path.read_bytes())
    assert files[0] == files[1]


@pytest.mark.parametrize(
    ("change", "field", "phrase"), MALFORMED, ids=[f"{c[0][-1]}-{p}" for c, _, p in MALFORMED]
)
def test_malformed_file_exits_2_with_one_line_and_no_output(
    tmp_path, capsys, change, field, phrase
):
    bad = tmp_path / "bad.json"
    bad.write_text(json.dumps(with_change(*change)))
    code, out, err = run(capsys, "validate", str(bad))
    assert code == 2
    assert_one_error_line(err, str(bad), field.split("[")[0])
    png = tmp_path / "out.png"
    code, _, err = run(capsys, "show", str(bad), "-o", str(png))
    assert code == 2
    assert_one_error_line(err)
    assert not png.exists()
    assert [p.name for p in tmp_path.iterdir()] == ["bad.json"]


@pytest.mark.parametrize(
    ("argv", "phrase"),
    [
        (["generate", "--shape", "blob", "--robots", "3"], "shape"),
        (["generate", "--shape", "comb", "--robots", "x"], "--robots"),
        (["generate", "--shape", "comb"], "--robots"),
        (["generate", "--shape", "comb", "--robots", "3", "--option", "teeth"], "KEY=VALUE"),
        (["generate", "--shape", "comb", "--robots", "3", "--option", "colour=1"], "colour"),
        (["generate", "--shape", "cross", "--robots", "900", "--option", "scale=1"], "too small"),
        (["validate", "/no/such/file.json"], "cannot read"),
        (["show", "x.json", "-o", "/no/such/dir/x.png"], "does not exist"),
        (["frobnicate"], "frobnicate"),
    ],
)
def test_usage_and_input_errors_exit_2(tmp_path, capsys, argv, phrase):
    argv = [a if a != "x.json" else str(tmp_path / "x.json") for a in argv]
    code, _, err = run(
        capsys, *argv, *(["-o", str(tmp_path / "o.json")] if argv[0] == "generate" else [])
    )
    assert code == 2
    assert_one_error_line(err, phrase)
    assert not (tmp_path / "o.json").exists()


def test_show_rejects_non_png_before_writing(tmp_path, capsys):
    good = tmp_path / "g.json"
    run(capsys, "generate", "--shape", "hook", "--robots", "3", "-o", str(good))
    code, _, err = run(capsys, "show", str(good), "-o", str(tmp_path / "g.jpg"))
    assert code == 2
    assert_one_error_line(err, ".png")


@pytest.mark.skipif(not Path("/proc/self").is_dir(), reason="needs Linux's /proc")
@pytest.mark.parametrize("option", ["--plot", "--trajectory", "--gif"])
def test_simulate_refuses_a_folder_that_takes_no_files_before_the_run(tmp_path, capsys, option):
    # /proc exists but takes no new files (even for root): found before any work, not after
    good = tmp_path / "g.json"
    run(capsys, "generate", "--shape", "hook", "--robots", "3", "-o", str(good))
    suffix = {"--plot": ".png", "--trajectory": ".npz", "--gif": ".gif"}[option]
    code, out, err = run(capsys, "simulate", str(good), option, f"/proc/blabench{suffix}")
    assert code == 2 and out == ""
    assert_one_error_line(err, "/proc", "does not take new files")


@pytest.mark.parametrize("command", [[], ["generate"], ["validate"], ["show"]])
def test_help_everywhere(capsys, command):
    code, out, _ = run(capsys, *command, "--help")
    assert code == 0 and "Usage" in out


def test_generate_help_names_every_choice():
    from blabench import cli, generator

    assert cli.SHAPES == tuple(generator.SHAPES)
    assert (cli.LAYOUTS, cli.HEADINGS) == (generator.LAYOUTS, generator.HEADINGS)


def test_help_loads_no_numerical_stack():
    """``--help`` must not wait for numba and scipy (about 0.8 s on a 2-core machine)."""
    code = (
        "import sys; from blabench.cli import main; main(['generate', '--help']); "
        "print(sorted({'numba', 'scipy', 'numpy'} & set(sys.modules)))"
    )
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True)
    assert proc.stdout.strip().splitlines()[-1] == "[]", proc.stdout


def test_package_api_loads_on_first_use():
    import blabench

    assert blabench.generate("hook", robots=3).m == 3
    assert {"generate", "Instance", "simulate"} <= set(dir(blabench))
    with pytest.raises(AttributeError, match="no_such_name"):
        blabench.no_such_name  # noqa: B018


def test_console_script_exit_status(tmp_path):
    bad = tmp_path / "bad.json"
    bad.write_text("{}")
    proc = subprocess.run(
        [sys.executable, "-m", "blabench.cli", "validate", str(bad)], capture_output=True, text=True
    )
    assert proc.returncode == 2
    assert proc.stderr.startswith("error: ") and proc.stderr.count("\n") == 1


CLI = [sys.executable, "-c", "import sys; from blabench.cli import main; sys.exit(main())"]
COMMANDS = [
    "generate",
    "validate",
    "show",
    "solve",
    "assign",
    "simulate",
    "run",
    "report",
    "bench-check",
    "solvers",
]


def test_help_names_no_bool_type():
    # A flag takes no value: typer's rich help labelled each "<bool>".
    for command in [None, *COMMANDS]:
        argv = [*CLI, *([command] if command else []), "--help"]
        proc = subprocess.run(
            argv, capture_output=True, text=True, env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"}
        )
        assert proc.returncode == 0, (command, proc.stderr)
        assert "Usage:" in proc.stdout
        assert "<bool>" not in proc.stdout, command


def test_solvers_fits_80_columns_when_piped():
    proc = subprocess.run(
        [*CLI, "solvers"],
        capture_output=True,
        text=True,
        env={"COLUMNS": "80", "PATH": "/usr/bin:/bin"},
    )
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert max(len(line) for line in lines) <= 80
    assert not any(c in proc.stdout for c in "┃│┏━\x1b")  # no table rules, no escapes
    import solvers

    for row in solvers.available():
        assert any(
            line.strip().startswith(row.name + " ") or line.strip() == row.name for line in lines
        ), row.name
