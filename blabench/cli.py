"""The ``blabench`` command line.

Exit status (``docs/cli.rst``): 0 success; 2 bad input or usage, with one line
``error: ...`` on stderr and no partial output file; 1 an internal failure; 130
stopped with Ctrl-C.
"""

from __future__ import annotations

import contextlib
import json
import math
import os
import sys
import tempfile
import textwrap
import warnings
from pathlib import Path
from typing import Annotated, Any

import typer
from rich.console import Console
from typer.exceptions import TyperException

from blabench.errors import BlabenchError

# Spelled out here rather than imported: the generator loads numba and scipy, and every
# --help would wait for them (a test checks these against blabench.generator).
SHAPES = (
    "convex",
    "star",
    "comb",
    "spiral",
    "hook",
    "cross",
    "random",
    "slot",
    "fork",
    "teeth",
    "ring",
    "castle",
)
LAYOUTS = ("around", "side")
HEADINGS = ("transport", "normal")

app = typer.Typer(
    name="blabench",
    help="Benchmark suite for assigning and driving robots into transport formations.",
    no_args_is_help=True,
    add_completion=False,
    pretty_exceptions_enable=False,
    context_settings={"help_option_names": ["-h", "--help"]},
    # Click's plain help: typer's rich panels label every flag "<bool>" and box the text.
    rich_markup_mode=None,
)
console = Console(soft_wrap=True)  # a message is one line, piped or not (the terminal wraps)


class UsageFailure(BlabenchError):
    """A command-line argument is wrong (exit 2)."""


class Interrupted(Exception):
    """The user stopped a command with Ctrl-C (exit 130, the shell's code for SIGINT)."""


def _output_path(path: Path, *inputs: Path | None) -> Path:
    """Check before any work that an output file can be written where asked.

    Not into a missing folder, not over anything but a regular file (a FIFO, a
    device, a folder or a symbolic link), and not over one of the command's inputs.
    """
    from blabench.instance import check_output

    if not path.parent.is_dir():
        raise UsageFailure(
            f"cannot write {str(path)!r}: folder {str(path.parent)!r} does not exist"
        )
    check_output(path)
    try:  # the folder exists, but may not take files (read-only, /proc): find out now
        tempfile.TemporaryFile(dir=path.parent).close()
    except OSError as exc:
        raise UsageFailure(
            f"cannot write {str(path)!r}: folder {str(path.parent)!r} does not take new files "
            f"({exc.strerror or exc})"
        ) from None
    for source in inputs:
        if source is not None and source.exists() and path.exists() and path.samefile(source):
            raise UsageFailure(f"cannot write {str(path)!r}: it is the input file {str(source)!r}")
    return path


def _finite(value: Any) -> Any:
    """``value`` with every non-finite float (an unreachable pair, an overflowed sum) as None."""
    if isinstance(value, float):
        return value if math.isfinite(value) else None
    if isinstance(value, dict):
        return {k: _finite(v) for k, v in value.items()}
    if isinstance(value, list | tuple):
        return [_finite(v) for v in value]
    return value


def _print_json(value: Any) -> None:
    """Print one standard JSON object (no Infinity or NaN: those print as null)."""
    sys.stdout.write(json.dumps(_finite(value), allow_nan=False) + "\n")


def _parse_option(text: str) -> tuple[str, Any]:
    key, sep, raw = text.partition("=")
    if not sep or not key:
        raise UsageFailure(f"--option expects KEY=VALUE, got {text!r}")
    try:
        value = json.loads(raw)
    except json.JSONDecodeError:
        value = raw
    return key.replace("-", "_"), value


@app.command("generate")
def generate_cmd(
    shape: Annotated[str, typer.Option(help=f"Object shape: {', '.join(SHAPES)}.")],
    robots: Annotated[int, typer.Option(help="m, the number of robots and task-points.")],
    seed: Annotated[int, typer.Option(help="Random seed; the same seed gives the same file.")] = 0,
    layout: Annotated[str, typer.Option(help=f"Robot layout: {', '.join(LAYOUTS)}.")] = "around",
    heading: Annotated[
        str, typer.Option(help=f"Task-point heading: {', '.join(HEADINGS)}.")
    ] = "transport",
    option: Annotated[
        list[str] | None,
        typer.Option(
            "--option",
            help="Any other generator option as KEY=VALUE, e.g. vertices=1000, teeth=6, "
            "scale=2, band=[0.5,2]. Repeatable.",
        ),
    ] = None,
    output: Annotated[
        Path | None,
        typer.Option("-o", "--output", help="Instance file to write (default: stdout)."),
    ] = None,
) -> None:
    """Generate an instance file (JSON, schema blabench.instance/1).

    Example: blabench generate --shape comb --robots 32 --seed 7 -o comb.json
    """
    from blabench.generator import generate
    from blabench.instance import save_instance

    if output is not None:
        _output_path(output)
    options = dict(_parse_option(o) for o in option or [])
    taken = sorted(options.keys() & {"shape", "robots", "seed", "layout", "heading"})
    if taken:
        raise UsageFailure(f"--option {taken[0]}=...: give it as --{taken[0]}")
    if "band" in options and isinstance(options["band"], list):
        options["band"] = tuple(options["band"])
    try:
        inst = generate(shape, robots=robots, seed=seed, layout=layout, heading=heading, **options)
    except TypeError as exc:  # an option of the wrong type or name
        raise UsageFailure(f"bad generator option: {exc}") from None
    if output is None:
        sys.stdout.write(inst.to_json())
    else:
        save_instance(inst, output)
        console.print(
            f"wrote {_plain(output)}: {_plain(inst.name)}, m = {inst.m}, "
            f"{inst.n_vertices} vertices",
            highlight=False,
        )


@app.command("validate")
def validate_cmd(
    file: Annotated[Path, typer.Argument(help="Instance file to check.")],
    run: Annotated[
        Path | None,
        typer.Option(
            "--run",
            metavar="NPZ",
            help="Also re-check a run of it saved by simulate --trajectory.",
        ),
    ] = None,
) -> int:
    """Check an instance file against the schema and the geometry rules.

    With --run, also re-check the saved run on its own (blabench.validate.motion_problems):
    every disc DR off the object and 2 DR off the others over each whole step, arrivals on
    their task-points, nobody shorter than planned.  Exit 1 with one "problem:" line each
    if it finds any.
    """
    from blabench.instance import load_instance
    from blabench.validate import load_run, motion_problems

    inst = load_instance(file)
    saved = None if run is None else load_run(run, inst.m)
    console.print(
        f"ok: {_plain(file)}: {_plain(inst.name or 'unnamed')}, m = {inst.m}, "
        f"{inst.n_vertices} vertices",
        highlight=False,
    )
    if saved is None:
        return 0
    problems = motion_problems(inst, saved)
    for problem in problems:
        console.print(f"problem: {_plain(problem)}", highlight=False)
    if not problems:
        console.print(
            f"ok: {_plain(run)}: {len(saved.poses) - 1} steps, {saved.status}, no problems",
            highlight=False,
        )
    return 1 if problems else 0


@app.command("show")
def show_cmd(
    file: Annotated[Path, typer.Argument(help="Instance file to draw.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="PNG file to write.")],
) -> None:
    """Draw an instance: the object, task-points and robots with their PMDlines."""
    from blabench.instance import load_instance
    from blabench.plotting import save_instance_plot

    _output_path(output, file)
    inst = load_instance(file)
    if output.suffix.lower() != ".png":
        raise UsageFailure(f"--output must be a .png file, got {str(output)!r}")
    save_instance_plot(inst, output)
    console.print(f"wrote {output}", highlight=False)


@app.command("solve")
def solve_cmd(
    file: Annotated[Path, typer.Argument(help="Instance file.")],
    paths: Annotated[
        str, typer.Option("--paths", help="Path method, e.g. two-direction (blabench solvers).")
    ] = "two-direction",
    assign: Annotated[
        str | None,
        typer.Option("--assign", help="Assignment method, e.g. bottleneck-linear."),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Compute the path cost matrix (PCM) of an instance, and assign task-points.

    --json prints {"pcm", "task_of", "max_cost", "sum_cost", "paths_s", "assign_s"};
    without --assign the assignment fields are null, and so is an unreachable pair.
    """
    import numpy as np

    import solvers
    from blabench.instance import load_instance

    inst = load_instance(file)
    pc = solvers.path_costs(inst, method=paths)
    result: dict[str, Any] = {
        "pcm": pc.lengths.tolist(),
        "task_of": None,
        "max_cost": None,
        "sum_cost": None,
        "paths_s": pc.total_s,
        "assign_s": None,
    }
    if assign is not None:
        a = solvers.assign(pc.lengths, method=assign)
        result.update(
            task_of=a.task_of.tolist(), max_cost=a.max_cost, sum_cost=a.sum_cost, assign_s=a.seconds
        )
    if as_json:
        _print_json(result)
        return
    finite = pc.lengths[np.isfinite(pc.lengths)]
    console.print(
        f"{_plain(inst.name or file)}: m = {inst.m}, {inst.n_vertices} vertices", highlight=False
    )
    console.print(
        f"paths  {pc.method}: PCM {inst.m}x{inst.m}, lengths {finite.min():.4g} to "
        f"{finite.max():.4g}; visibility {pc.visibility_s:.3f} s, set-up "
        f"{pc.prepare_s:.3f} s, search {pc.search_s:.3f} s",
        highlight=False,
    )
    if assign is not None:
        console.print(
            f"assign {assign}: max {result['max_cost']:.6g}, sum "
            f"{result['sum_cost']:.6g} ({result['assign_s']:.3f} s)",
            highlight=False,
        )


def _read_matrix(path: Path):
    """A cost matrix from .npy or .csv (``inf`` allowed in either, and only where written)."""
    import numpy as np

    from blabench.errors import InvalidMatrixError

    suffix = path.suffix.lower()
    if not path.exists():
        raise InvalidMatrixError("no such file", value=str(path), source=str(path))
    if not path.is_file():
        raise InvalidMatrixError(
            "not a regular file (a folder, a FIFO or a device)", value=str(path), source=str(path)
        )
    if suffix not in (".npy", ".csv"):
        raise InvalidMatrixError(
            f"expected a .npy or .csv file, got {suffix or 'no suffix'!r}",
            value=str(path),
            source=str(path),
        )
    try:
        if suffix == ".npy":
            return np.load(path, allow_pickle=False)
        with warnings.catch_warnings():
            warnings.simplefilter("error")  # "input contained no data" is an error here
            text = np.char.strip(np.loadtxt(path, delimiter=",", dtype=str, ndmin=2))
        cost = text.astype(float)
    except (ValueError, UserWarning, EOFError, OSError) as exc:  # EOFError: an empty .npy
        raise InvalidMatrixError(
            f"cannot read the matrix: {exc or type(exc).__name__}",
            value=str(path),
            source=str(path),
        ) from None
    spaced = np.char.find(text, "_") >= 0  # Python reads "1_000" as 1000: not a CSV number
    if spaced.any():
        i, j = (int(k) for k in np.argwhere(spaced)[0])
        raise InvalidMatrixError(
            f"{str(text[i, j])!r} is not a number",
            field="cost",
            index=(i, j),
            value=str(text[i, j]),
            source=str(path),
        )
    # "1e400" reads as inf, a forbidden pair: a value the user did not write
    spelled = np.isin(np.char.lstrip(np.char.lower(text), "+-"), ("inf", "infinity"))
    beyond = np.argwhere(np.isinf(cost) & ~spelled)
    if beyond.size:
        i, j = (int(k) for k in beyond[0])
        raise InvalidMatrixError(
            f"{str(text[i, j])!r} is beyond the float range (write inf for a forbidden pair)",
            field="cost",
            index=(i, j),
            value=str(text[i, j]),
            source=str(path),
        )
    return cost


@app.command("assign")
def assign_cmd(
    matrix: Annotated[
        Path, typer.Argument(help="Square cost matrix, .npy or .csv (inf = forbidden).")
    ],
    method: Annotated[
        str, typer.Option("--method", help="Assignment method (blabench solvers).")
    ] = "bottleneck-linear",
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
) -> None:
    """Assign a raw square cost matrix: one column (task) per row (robot).

    --json prints {"task_of", "max_cost", "sum_cost", "status", "certified", "assign_s"};
    a sum beyond the float range is null.
    """
    import solvers
    from blabench.errors import InvalidMatrixError
    from blabench.validate import check_certificate

    cost = _read_matrix(matrix)
    try:
        a = solvers.assign(cost, method=method)
    except InvalidMatrixError as exc:
        raise exc.with_source(str(matrix)) from None
    certified = a.certificate is not None and check_certificate(cost, a)
    result = {
        "task_of": a.task_of.tolist(),
        "max_cost": a.max_cost,
        "sum_cost": a.sum_cost,
        "status": a.status,
        "certified": certified,
        "assign_s": a.seconds,
    }
    if as_json:
        _print_json(result)
        return
    console.print(
        f"{a.method}: m = {a.m}, max {a.max_cost:.6g}, sum {a.sum_cost:.6g}, "
        f"{a.status}{', certificate checked' if certified else ''} "
        f"({a.seconds:.3f} s)",
        highlight=False,
    )


@app.command("simulate")
def simulate_cmd(
    file: Annotated[Path, typer.Argument(help="Instance file.")],
    paths: Annotated[str, typer.Option("--paths", help="Path method.")] = "two-direction",
    assign: Annotated[str, typer.Option("--assign", help="Assignment method.")] = (
        "bottleneck-linear"
    ),
    controller: Annotated[
        str, typer.Option("--controller", help="Motion controller: moment or orca.")
    ] = "moment",
    max_steps: Annotated[
        int | None,
        typer.Option(
            "--max-steps",
            min=1,
            metavar="N",
            help="Step cap (default from the longest path and m; see docs).",
        ),
    ] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print one JSON object.")] = False,
    plot: Annotated[Path | None, typer.Option("--plot", help="PNG of the run.")] = None,
    trajectory: Annotated[
        Path | None,
        typer.Option(
            "--trajectory", help="NPZ of the run (poses, task_of...), for validate --run."
        ),
    ] = None,
    gif: Annotated[Path | None, typer.Option("--gif", help="GIF animation of the run.")] = None,
    option: Annotated[
        list[str] | None,
        typer.Option(
            "--option",
            help="A world or controller option as KEY=VALUE, e.g. max_turn=0.5, patience=300, "
            "block_margin=0.2, align=0, k_attract=2 (moment), time_horizon=3 (orca). "
            "Repeatable.",
        ),
    ] = None,
) -> None:
    """Plan, assign and drive the robots to their task-points with a motion controller.

    --json prints {"status", "steps", "collisions", "min_clearance", "travelled", "planned",
    "controller", "free_motion_bound" (steps the longest planned path needs at SR a step),
    "task_of", "task_of_planned" (before exchanges), "arrival_step" (-1 if never),
    "arrival_heading_error", "stalled", "stall_detail" (why each stalled robot is stuck),
    "counts"};
    --trajectory saves poses (steps+1, m, 3), task_of, arrival_step and planned (m,), status
    and stalled (the robots) with numpy; `blabench validate FILE --run NPZ` re-checks it.
    On a terminal, stderr shows a progress bar (robots formed, the step).
    """
    import numpy as np

    import solvers
    from blabench.instance import load_instance, write_atomic

    outputs = [o for o in (plot, trajectory, gif) if o is not None]
    if len({o.resolve() for o in outputs}) < len(outputs):
        raise UsageFailure("--plot, --trajectory and --gif must name different files")
    for out, suffix in ((plot, ".png"), (trajectory, ".npz"), (gif, ".gif")):
        if out is not None:
            _output_path(out, file)
            if out.suffix.lower() != suffix:
                raise UsageFailure(f"{str(out)!r} must end in {suffix}")
    inst = load_instance(file)
    options = dict(_parse_option(o) for o in option or [])
    if {"max_steps", "controller", "progress"} & set(options):
        raise UsageFailure(
            "--option max_steps / controller / progress: give the first two as --max-steps / "
            "--controller"
        )
    if max_steps is not None:
        options["max_steps"] = max_steps
    with _simulation_progress(inst.m) as progress:
        pc = solvers.path_costs(inst, method=paths)
        a = solvers.assign(pc.lengths, method=assign)
        sim = solvers.drive(inst, a, pc, controller, progress=progress, **options)
    if trajectory is not None:
        run = {
            "poses": sim.poses,
            "task_of": sim.task_of,
            "arrival_step": sim.arrival_step,
            "planned": sim.planned,
            "status": np.array(sim.status),
            "stalled": np.array(sorted(sim.stalled), dtype=np.intp),
        }
        write_atomic(trajectory, lambda f: np.savez(f, **run))
    if plot is not None:
        from blabench.plotting import save_simulation_plot

        save_simulation_plot(inst, sim, plot)
    if gif is not None:
        from blabench.plotting import save_simulation_gif

        save_simulation_gif(inst, sim, gif)
    if as_json:
        _print_json(sim.summary())
        return
    stuck = (
        f"; stuck: {len(sim.stalled)} robots ({', '.join(sorted(set(sim.stalled.values())))})"
        if sim.stalled
        else ""
    )
    console.print(
        f"{_plain(inst.name or file)}: {sim.status} in {sim.steps} steps "
        f"({sim.controller}); "
        f"min clearance {sim.min_clearance:.4g}, collisions {sim.collisions}, "
        f"travelled/planned max {sim.detour.max():.3f}{stuck}",
        highlight=False,
    )
    # The robots stuck by themselves first (the others wait for them or hit the cap).
    causes = sorted(
        sim.stall_detail, key=lambda r: (sim.stalled.get(r) not in ("deadlock", "livelock"), r)
    )
    for r in causes[:3]:
        console.print(f"  robot {r}: {sim.stall_detail[r]}", highlight=False)
    if len(causes) > 3:
        console.print(f"  ... and {len(causes) - 3} more (sim.stall_detail)", highlight=False)


@contextlib.contextmanager
def _simulation_progress(m: int):
    """A progress bar on stderr (robots formed, the step) while a run is long; None if piped."""
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    err = Console(stderr=True)
    if not err.is_terminal:
        yield None
        return
    columns = (
        TextColumn("{task.description}"),
        BarColumn(),
        MofNCompleteColumn(),
        TextColumn("{task.fields[step]}"),
        TimeElapsedColumn(),
    )
    with Progress(*columns, console=err, transient=True) as bar:
        task = bar.add_task("planning paths", total=m, step="")

        def progress(step: int, aligned: int, cap: int) -> None:
            bar.update(task, description="formed", completed=aligned, step=f"step {step}/{cap}")

        yield progress


def _cpus() -> int:
    """The CPUs this process may run on (its affinity, else all of them)."""
    try:
        return len(os.sched_getaffinity(0))
    except AttributeError:  # not on Linux
        return os.cpu_count() or 1


@app.command("run")
def run_cmd(
    suite: Annotated[
        str,
        typer.Option(
            "--suite",
            help="Suite name (paper, motion, scale, huge, stress, peers) or a suite .toml file.",
        ),
    ],
    out: Annotated[  # a str: a Path would turn '' into the current folder
        str | None, typer.Option("--out", help="Output folder (default: reports/<suite>).")
    ] = None,
    jobs: Annotated[
        int | None,
        typer.Option(
            "--jobs",
            min=1,
            metavar="N",
            help="Worker processes of a local Dask cluster "
            "(at most one per CPU, or cells share cores and time slower).",
        ),
    ] = None,
    scheduler: Annotated[
        str | None,
        typer.Option("--scheduler", help="Address of a Dask scheduler, e.g. tcp://host:8786."),
    ] = None,
    force: Annotated[
        bool,
        typer.Option(
            "--force",
            help="Redo every cell; stopped half way, the cells not yet redone keep their rows.",
        ),
    ] = False,
    retry_failed: Annotated[
        bool,
        typer.Option(
            "--retry-failed",
            help="Run again the cells that failed, timed out or were unavailable; keep the rest.",
        ),
    ] = False,
    no_report: Annotated[bool, typer.Option("--no-report", help="Skip the reports.")] = False,
) -> None:
    """Run a suite: every instance x solver cell, stored as it finishes; resumes by default.

    Writes results.sqlite, results.parquet, results.csv, report.md
    and report.html.

    A cell that fails, overruns the suite's timeout or kills its
    process is a row with its status and message; the run goes on.

    Stopped (Ctrl-C exits 130) or killed, the same command resumes.
    One run at a time may use an output folder; a second exits 2.
    """
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TextColumn, TimeElapsedColumn

    from blabench.report import build_report
    from blabench.runner import cells_of, check_output_folder, check_scheduler, run_suite
    from blabench.store import FolderLock, Store
    from blabench.suite import load_suite

    if jobs is not None and scheduler is not None:
        raise UsageFailure("--jobs and --scheduler exclude each other")
    spec = load_suite(suite)
    if scheduler is not None:
        check_scheduler(scheduler)
    if out is not None and not out.strip():
        raise UsageFailure(f"--out must name a folder, got {out!r}")
    out = Path(out) if out is not None else Path("reports") / spec.name
    if out.exists() and not out.is_dir():
        raise UsageFailure(f"--out {str(out)!r} is not a folder")
    keys = {c.key for c in cells_of(spec)}
    total = len(keys)
    with FolderLock(out):  # a second run on the folder fails before the bar shows
        with Store(out):  # so does a folder whose store is unusable
            pass
        check_output_folder(out)  # and one with a link out of it
        if jobs is not None and jobs > (cpus := _cpus()):  # after every check of the input
            sys.stderr.write(
                f"warning: --jobs {jobs} exceeds the {cpus} CPU"
                f"{'s' * (cpus != 1)} here: cells will share cores, so their "
                "times will be longer than on their own\n"
            )
        failed = [0]
        columns = (
            TextColumn("[bold]{task.description}"),
            BarColumn(),
            MofNCompleteColumn(),
            TextColumn("failed {task.fields[failed]}, remaining {task.remaining:.0f}"),
            TimeElapsedColumn(),
        )
        with Progress(*columns, console=Console(stderr=True), transient=False) as progress:
            task = progress.add_task(spec.name, total=total, failed=0)

            def on_plan(cells, done):
                progress.update(task, total=cells, completed=done)

            def on_row(row):
                failed[0] += row["status"] != "ok"
                progress.update(task, advance=1, failed=failed[0])

            try:
                counts = run_suite(
                    spec,
                    out,
                    jobs=jobs,
                    scheduler=scheduler,
                    force=force,
                    retry_failed=retry_failed,
                    on_plan=on_plan,
                    on_row=on_row,
                )
            except KeyboardInterrupt:
                with Store(out) as store:
                    kept = len(keys & store.done(spec.name).keys())
                raise Interrupted(
                    f"interrupted: {kept} of {total} cells are stored in {out}; "
                    "the same command resumes the run"
                ) from None
        try:
            with Store(out) as store:
                store.export()
            if not no_report:
                build_report(out)
        except KeyboardInterrupt:
            raise Interrupted(
                f"interrupted while writing the exports and reports: all {total} cells are "
                f"stored in {out}; 'blabench report {out}' writes them"
            ) from None
    console.print(
        f"{spec.name}: {counts['total']} cells, {counts['skipped']} already done, "
        f"{counts['ok']} ok, {counts['failed']} failed, {counts['timeout']} timed out, "
        f"{counts['unavailable']} unavailable"
        f" -> {out}",
        highlight=False,
    )


@app.command("report")
def report_cmd(
    folder: Annotated[Path | None, typer.Argument(help="A results folder of blabench run.")] = None,
    benchmarks: Annotated[
        Path | None,
        typer.Option(
            "--benchmarks",
            help="Render the history of saved pytest-benchmark runs in this folder instead.",
        ),
    ] = None,
) -> None:
    """Rebuild report.md and report.html of a results folder from its store.

    With --benchmarks .benchmarks/: benchmarks.md and benchmarks.html, a trend plot per
    benchmark group across the saved runs and the latest run against the previous one.
    """
    from blabench.report import build_benchmark_report, build_report
    from blabench.store import Store

    if (folder is None) == (benchmarks is None):
        raise UsageFailure("give a results folder or --benchmarks FOLDER (one of them)")
    if benchmarks is not None:
        if not benchmarks.is_dir():
            raise UsageFailure(f"--benchmarks {str(benchmarks)!r} is not a folder")
        md, html = build_benchmark_report(benchmarks)
    else:
        if not folder.is_dir():
            raise UsageFailure(f"{str(folder)!r} is not a folder")
        md, html = build_report(folder)
        with Store(folder) as store:
            store.export()
    console.print(f"wrote {md} and {html}", highlight=False)


@app.command("bench-check")
def bench_check_cmd(
    update: Annotated[
        bool,
        typer.Option(
            "--update", help="Rewrite the baseline with this run's ratios and this machine."
        ),
    ] = False,
    tolerance: Annotated[
        float,
        typer.Option(
            "--tolerance",
            min=0.0,
            max=100.0,
            metavar="X",
            help="Allowed change of a ratio either way (0.5 = 1.5x).",
        ),
    ] = 0.5,
    rounds: Annotated[
        int,
        typer.Option(
            "--rounds",
            min=1,
            max=1000,
            metavar="N",
            help="Alternating rounds per pair; the ratio is their median.",
        ),
    ] = 15,
    baseline: Annotated[Path | None, typer.Option("--baseline", help="Baseline JSON file.")] = None,
    slow_down: Annotated[
        list[str] | None,
        typer.Option(
            "--slow-down",
            metavar="PAIR:SIDE:FACTOR",
            help="Make one side of a pair (method or yardstick) do its work FACTOR times (2 to "
            "100), to see the check catch it; repeatable, once a pair.",
        ),
    ] = None,
) -> None:
    """Same-run speed ratios of the key method pairs against a committed baseline.

    Both sides of a ratio run on one thread and alternate; a parallel speed-up pair
    is judged only when the other processes left the cores free.  Exit 0 when every
    judged ratio is within the tolerance of its baseline, 1 when one is not, 2 on a
    bad option or baseline (before any timing).
    """
    from blabench import benchcheck

    path = baseline or benchcheck.BASELINE
    names = [p.name for p in benchcheck.PAIRS]
    injected = _slow_downs(slow_down or [], set(names))
    if update:
        if injected:
            raise UsageFailure(
                "--update with --slow-down would record the slowed ratios as "
                "the baseline; run --update without it"
            )
        _output_path(path)  # before the minutes of timing
        try:
            base, recorded = benchcheck.load_baseline(path)
        except BlabenchError:
            base, recorded = {}, {}  # to be replaced
    else:
        if not path.exists():
            raise UsageFailure(f"no baseline file {str(path)!r} (record one with --update)")
        base, recorded = benchcheck.load_baseline(path)  # a bad one fails before timing
        missing = [n for n in names if n not in base]
        if missing:
            raise UsageFailure(
                f"--baseline {str(path)!r} has no ratio for "
                f"{', '.join(missing)} (record one with --update)"
            )
        extra = sorted(set(base) - set(names))
        if extra:
            console.print(
                f"note: the baseline's {', '.join(extra)} is no pair of this "
                "blabench: not measured",
                highlight=False,
                markup=False,
            )
    if rounds < 9:
        console.print(
            f"note: {rounds} round{'s' * (rounds != 1)} a pair: on a busy machine a "
            "ratio of few rounds can leave the band by chance (default 15)",
            highlight=False,
        )
    here = benchcheck.machine()
    if recorded and recorded != here:
        differ = ", ".join(
            f"{k} {recorded.get(k, '?')} -> {here.get(k, '?')}"
            for k in sorted(set(recorded) | set(here))
            if recorded.get(k) != here.get(k)
        )
        console.print(
            f"note: the baseline was recorded on another set-up ({differ})",
            highlight=False,
            markup=False,
        )
    measured = benchcheck.measure(rounds=rounds, slow_down=injected)
    _print_ratios(measured, base)
    if update:
        kept = benchcheck.save_baseline(measured, path, old=base)
        console.print(
            f"baseline written: {path}"
            + (f" ({', '.join(kept)} kept from before: measured on busy cores)" if kept else ""),
            highlight=False,
            markup=False,
        )
        return
    problems = benchcheck.check(measured, base, tolerance)
    if problems:
        for p in problems:
            sys.stderr.write(f"regression: {p}\n")
        raise typer.Exit(1)
    console.print("no regression", highlight=False)


def _print_ratios(measured, base: dict[str, float | None]) -> None:
    """Two lines a pair: its name, then the figures (readable at 80 columns and piped)."""
    from blabench.benchcheck import IDLE_CORES

    for name, m in measured.items():
        q1, q3 = m.iqr
        ref = base.get(name)
        load = "" if m.others_cores is None else f"; others busy {m.others_cores:.2f} cores"
        why = (
            ""
            if m.judged
            else f": not judged (a parallel pair is judged when other "
            f"processes keep under {IDLE_CORES:g} cores busy)"
        )
        if m.judged and name in base and ref is None:
            why = ": not judged (no ratio recorded: record one on a quiet machine)"
        n = len(m.rounds)
        console.print(
            f"{name}\n    ratio {m.ratio:.3g} (IQR {q1:.3g}–{q3:.3g}, {n} "
            f"round{'s' * (n != 1)}), baseline {'–' if ref is None else f'{ref:.3g}'}"
            f"; a call {m.method_s:.3g} s / {m.yardstick_s:.3g} s{load}{why}",
            highlight=False,
            markup=False,
            soft_wrap=True,
        )


def _slow_downs(specs: list[str], names: set[str]) -> dict[str, tuple[str, int]]:
    """``PAIR:SIDE:FACTOR`` strings as ``{pair: (side, factor)}``; a bad one is a usage error."""
    out: dict[str, tuple[str, int]] = {}
    for spec in specs:
        parts = spec.rsplit(":", 2)
        if (
            len(parts) != 3
            or parts[0] not in names
            or parts[1] not in ("method", "yardstick")
            or not parts[2].isdigit()
            or not 2 <= int(parts[2]) <= 100
        ):
            raise UsageFailure(
                f"--slow-down {spec!r}: expected PAIR:SIDE:FACTOR with PAIR one "
                f"of {', '.join(sorted(names))}, SIDE method or yardstick and "
                "a whole FACTOR from 2 to 100"
            )
        if parts[0] in out:
            raise UsageFailure(f"--slow-down {spec!r}: pair {parts[0]} is slowed down twice")
        out[parts[0]] = (parts[1], int(parts[2]))
    return out


@app.command("solvers")
def solvers_cmd(
    as_json: Annotated[bool, typer.Option("--json", help="Print a JSON list.")] = False,
) -> None:
    """List the solver methods and whether each can run here (with install hints)."""
    from dataclasses import asdict

    import solvers

    rows = solvers.available()
    if as_json:
        sys.stdout.write(json.dumps([asdict(r) for r in rows], default=list) + "\n")
        return
    # One method a block, its summary wrapped to the terminal: readable at 80 columns and
    # when piped (a table's six columns were not).
    width = max(40, min(console.width, 100))
    family = None
    for r in rows:
        if r.family != family:
            family = r.family
            console.print(("" if family == rows[0].family else "\n") + f"[bold]{family}[/]")
        tags = [] if family == "motion" else ["exact" if r.exact else "not exact"]
        tags += [f"minimises {r.objective}"] if r.objective else []
        tags += [f"{k}: {', '.join(map(str, v))}" for k, v in r.parameters.items()]
        head = _printable(
            r.name
            + (f" ({'; '.join(tags)})" if tags else "")
            + ("" if r.available else " - not available")
        )
        for line in textwrap.wrap(head, width, initial_indent="  ", subsequent_indent="    "):
            console.print(_plain(line), highlight=False)
        text = " ".join(_printable(r.summary if r.available else r.reason).split())
        for line in textwrap.wrap(text, width, initial_indent=" " * 6, subsequent_indent=" " * 6):
            console.print(_plain(line), highlight=False)
    console.print()
    note = (
        "Every method also takes threads=1 (e.g. two-direction[threads=1]): its numba "
        "and BLAS kernels on one thread."
    )
    for line in textwrap.wrap(note, width):
        console.print(line, highlight=False, markup=False)


def _printable(text: Any) -> str:
    """``text`` with its control characters (escape sequences, NUL) spelled out."""
    return "".join(c if c.isprintable() else repr(c)[1:-1] for c in str(text))


def _plain(text: Any) -> str:
    """Text safe to print on the console: printable, and no rich markup."""
    from rich.markup import escape

    return escape(_printable(text))


def _fail(message: str, code: int) -> int:
    sys.stderr.write("error: " + _printable(" ".join(message.split())) + "\n")  # one line
    return code


def main(argv: list[str] | None = None) -> int:
    """Entry point: run the app and map every failure onto the exit-status contract."""
    try:
        result = app(args=argv, standalone_mode=False)
    except BlabenchError as exc:
        return _fail(str(exc), 2)
    except TyperException as exc:  # usage errors of typer's bundled click
        ctx = getattr(exc, "ctx", None)
        if type(exc).__name__ == "NoArgsIsHelpError" and ctx is not None:
            sys.stdout.write(ctx.get_help() + "\n")
            return 0
        hint = f" (see '{ctx.command_path} --help')" if ctx is not None else ""
        return _fail(exc.format_message() + hint, 2)
    except Interrupted as exc:
        return _fail(str(exc), 130)
    except typer.Abort:
        return _fail("aborted", 130)
    except typer.Exit as exc:
        return int(exc.exit_code)
    except OSError as exc:  # e.g. an output folder that does not exist
        return _fail(f"{exc.strerror or exc}: {exc.filename or ''}".strip(": "), 2)
    except Exception as exc:  # noqa: BLE001 - the contract: exit 1, no traceback by default
        if os.environ.get("BLABENCH_DEBUG"):
            raise
        return _fail(
            f"internal failure: {type(exc).__name__}: {exc} (set BLABENCH_DEBUG=1 for a traceback)",
            1,
        )
    return result if isinstance(result, int) else 0


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
