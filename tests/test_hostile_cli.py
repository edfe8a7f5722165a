"""Every command against generated hostile input: a correct answer, or exit 2 with one line.

Issue #16's bar: no input a user can type makes a command exit 1, print a traceback,
hang, or answer wrongly.  Each test draws its arguments or files with hypothesis
(about 600 examples in all) and checks the outcome against something independent of
the command: the instance validator, brute force over permutations, the store.
"""

import itertools
import json
import math
import string
import tempfile
from fractions import Fraction
from pathlib import Path

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import blabench
from blabench.cli import main
from blabench.instance import Instance, save_instance


def examples(n):
    """Settings for a test that draws ``n`` examples and uses (module-scoped) fixtures."""
    return settings(
        max_examples=n,
        deadline=None,
        suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow],
    )


WORDS = st.sampled_from(
    [
        "",
        " ",
        "-",
        "--",
        "..",
        "../../x",
        "/dev/full",
        "/",
        "nan",
        "inf",
        "-inf",
        "1e308",
        "-1e308",
        "1e-308",
        "0",
        "-1",
        "-5",
        "2.5",
        "true",
        "null",
        "[]",
        "[1]",
        "[0.5, 2]",
        "{}",
        '"abc"',
        "10" * 40,
        "\u00e9\u4e2d\U0001f600",
        "<script>",
        "a\nb",
        "x" * 300,
        "%s%n",
        "1000000",
        "2**63",
    ]
)
TEXT = st.text(
    alphabet=st.characters(blacklist_categories=("Cs",), blacklist_characters="\x00"), max_size=40
)
HOSTILE = st.one_of(
    WORDS,
    TEXT,
    st.integers(-(10**20), 10**20).map(str),
    st.floats(allow_nan=True, allow_infinity=True).map(repr),
)


def outcome(capsys, argv):
    """Run the CLI; return (code, stdout), having checked that a failure is one line."""
    capsys.readouterr()
    code = main([str(a) for a in argv])
    out, err = capsys.readouterr()
    assert code in (0, 2), (argv, code, err)
    assert "Traceback" not in err, err
    if code == 2:
        assert err.startswith("error: ") and err.count("\n") == 1, (argv, err)
    return code, out


@pytest.fixture(scope="module")
def folder():
    with tempfile.TemporaryDirectory() as d:
        yield Path(d)


@pytest.fixture(scope="module")
def small_instance(folder):
    return save_instance(blabench.generate("hook", robots=3, seed=1), folder / "small.json")


# ----------------------------------------------------------------------------- generate


@examples(150)
@given(
    shape=st.one_of(
        st.sampled_from(["convex", "star", "comb", "spiral", "hook", "cross", "random"]), HOSTILE
    ),
    robots=st.one_of(st.integers(-3, 40), st.sampled_from([10**6, 10**12, 2**63]), HOSTILE),
    seed=st.one_of(st.integers(-2, 2**64), HOSTILE),
    layout=st.one_of(st.sampled_from(["around", "side"]), HOSTILE),
    options=st.lists(
        st.tuples(
            st.one_of(
                st.sampled_from(
                    [
                        "vertices",
                        "sides",
                        "teeth",
                        "turns",
                        "arm",
                        "scale",
                        "band",
                        "task_margin",
                        "params",
                        "DR",
                    ]
                ),
                TEXT,
            ),
            HOSTILE,
        ),
        max_size=3,
    ),
)
def test_generate(capsys, shape, robots, seed, layout, options):
    argv = ["generate", "--shape", shape, "--robots", robots, "--seed", seed, "--layout", layout]
    for key, value in options:
        argv += ["--option", f"{key}={value}"]
    code, out = outcome(capsys, argv)
    if code == 0:  # the instance it printed passes the validator
        inst = Instance.from_dict(json.loads(out))
        assert inst.m == int(robots) and inst.meta["seed"] == int(seed)


# ----------------------------------------------------------------------------- validate

NUMBER = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from(
        [1e308, -1.7e308, 1e-308, 5e-324, 10**400, -(10**30), 0, True, None, "1", [], {}]
    ),
)


def _mutate(data, path, value):
    node = data
    for key in path[:-1]:
        node = node[key]
    node[path[-1]] = value


@examples(150)
@given(
    where=st.sampled_from(
        [
            ("object", 0, 0),
            ("object", 1),
            ("robots", 0, 1),
            ("robots", 1, 2),
            ("tasks", 0, 0),
            ("tasks", 2),
            ("params", "DR"),
            ("params", "SR"),
            ("params", "DS"),
            ("params", "delta_theta"),
            ("name",),
            ("schema",),
            ("meta",),
            ("object",),
            ("robots",),
            ("extra",),
        ]
    ),
    value=st.one_of(NUMBER, HOSTILE, st.lists(NUMBER, max_size=4)),
    scale=st.sampled_from([1.0, 1e6, 1e-6, 1e15, 1e-300, 1e300]),
    raw=st.one_of(
        st.none(),
        st.binary(max_size=60),
        st.integers(1, 3000).map(lambda d: "[" * d + "]" * d),
        st.sampled_from(["{", "", "null", "[]", '{"schema": 1}', "\ufeff{}"]),
    ),
)
def test_validate(capsys, folder, where, value, scale, raw):
    path = folder / "v.json"
    if raw is not None:
        path.write_bytes(raw if isinstance(raw, bytes) else raw.encode())
    else:
        data = blabench.generate("comb", robots=3, seed=2).to_dict()
        for key in ("object", "robots", "tasks"):  # the same instance at another scale
            data[key] = [
                [c * scale if k < 2 else c for k, c in enumerate(row)] for row in data[key]
            ]
        data["params"] = {
            k: v * scale if k in ("DR", "SR", "DS") else v for k, v in data["params"].items()
        }
        _mutate(data, where, value)
        try:
            text = json.dumps(data)
        except (ValueError, OverflowError):
            return
        path.write_text(text)
    code, out = outcome(capsys, ["validate", path])
    if code == 0:  # then the library loads the same file, and says the same m
        assert out.startswith("ok: ") and f"m = {blabench.load_instance(path).m}," in out


# ----------------------------------------------------------------------------- assign

ENTRY = st.one_of(
    st.floats(min_value=-1e300, max_value=1e300),
    st.floats(min_value=1e-300, max_value=1e300),
    st.sampled_from(
        [
            0.0,
            1.0,
            1.0,
            2.0,
            math.inf,
            math.inf,
            -math.inf,
            math.nan,
            5e-324,
            1.7976931348623157e308,
            -0.0,
        ]
    ),
)
METHODS = [
    "linear",
    "bottleneck",
    "bottleneck-linear",
    "elimination",
    "linear[backend=lap]",
    "linear[backend=ortools]",
    "bottleneck-linear[backend=scipy]",
    "bottleneck-linear[backend=lap]",
    "bottleneck-linear-lp",
    "bottleneck-linear-mip",
]


def exact_sum(values):
    """The sum of floats without rounding (no overflow either)."""
    return sum(map(Fraction, values), Fraction(0))


def _brute(cost, method):
    """The optimum of the method's objective over every permutation (None: no finite one)."""
    m = len(cost)
    best = None
    for p in itertools.permutations(range(m)):
        c = [cost[i][p[i]] for i in range(m)]
        if not all(math.isfinite(x) for x in c):
            continue
        name = method.split("[")[0]
        key = {
            "linear": lambda c: (exact_sum(c),),
            "bottleneck": lambda c: (max(c),),
            "elimination": lambda c: tuple(sorted(c, reverse=True)),
        }.get(name, lambda c: (max(c), exact_sum(c)))(c)
        best = key if best is None or key < best else best
    return best


@examples(150)
@given(
    matrix=st.integers(0, 4).flatmap(
        lambda m: st.lists(st.lists(ENTRY, min_size=m, max_size=m), min_size=m, max_size=m)
    ),
    method=st.sampled_from(METHODS),
    form=st.sampled_from(["npy", "csv", "csv-junk", "ragged"]),
)
def test_assign(capsys, folder, matrix, method, form):
    cost = np.array(matrix, dtype=float).reshape(len(matrix), len(matrix))
    path = folder / f"a.{form[:3]}"
    if form == "npy":
        np.save(path, cost)
    elif form == "csv":
        np.savetxt(path, cost, delimiter=",")
    else:
        rows = [",".join(map(repr, r)) for r in cost.tolist()] or [""]
        rows[0] += ",x" if form == "csv-junk" else ",1"
        path.write_text("\n".join(rows))
    code, out = outcome(capsys, ["assign", path, "--method", method, "--json"])
    if code == 0:
        got = json.loads(out)
        assert form in ("npy", "csv") and not np.isnan(cost).any()
        if not len(cost):
            assert got["task_of"] == []
            return
        best = _brute(cost.tolist(), method)
        assert best is not None, "an answer for a matrix that has no finite assignment"
        c = [cost[i, j] for i, j in enumerate(got["task_of"])]
        assert sorted(got["task_of"]) == list(range(len(cost)))
        name = method.split("[")[0]
        if name == "linear":
            assert exact_sum(c) == best[0]
        elif name == "bottleneck":
            assert max(c) == best[0]
        elif name == "elimination":
            assert tuple(sorted(c, reverse=True)) == best
        else:
            assert (max(c), exact_sum(c)) == best


# ----------------------------------------------------------------------------- solve, simulate


@examples(60)
@given(
    command=st.sampled_from(["solve", "simulate"]),
    paths=st.one_of(
        st.sampled_from(
            [
                "two-direction",
                "csgraph-dijkstra",
                "two-direction[variant=x]",
                "two-direction[]",
                "csgraph-dijkstra[variant=literal]",
                "linear",
            ]
        ),
        HOSTILE,
    ),
    assign=st.one_of(
        st.sampled_from(
            METHODS[:4]
            + ["two-direction", "linear[backend=x]", "linear[backend=lap,backend=scipy]"]
        ),
        HOSTILE,
    ),
    extra=st.sampled_from(
        [
            [],
            ["--json"],
            ["--max-steps", "-5"],
            ["--max-steps", "0"],
            ["--max-steps", "abc"],
            ["--controller", "nope"],
            ["--plot", "/nonexistent/x.png"],
            ["--plot", "x.jpg"],
            ["--trajectory", "/dev/full"],
        ]
    ),
)
def test_solve_and_simulate(capsys, small_instance, command, paths, assign, extra):
    if command == "solve":
        extra = [e for e in extra if e == "--json"]
    code, out = outcome(
        capsys, [command, small_instance, "--paths", paths, "--assign", assign, *extra]
    )
    if code == 0 and "--json" in extra:
        got = json.loads(out)
        if command == "solve":
            assert np.array(got["pcm"]).shape == (3, 3)
        else:
            assert got["status"] in ("formed", "stalled") and got["collisions"] == 0


# ----------------------------------------------------------------------------- run, report

SUITE_VALUE = st.one_of(
    st.sampled_from(
        [
            '"x"',
            "5",
            "true",
            "-1",
            "0",
            "nan",
            "inf",
            "[]",
            "{}",
            '"../../x"',
            '"/abs"',
            "1e308",
            '"paper"',
        ]
    ),
    st.integers(-3, 3).map(str),
)


@examples(60)
@given(
    field=st.sampled_from(
        ["name", "repeats", "warmup", "timeout", "description", "instances", "solvers", "extra"]
    ),
    value=SUITE_VALUE,
    jobs=st.sampled_from([None, "0", "-1", "abc", "1e3"]),
    raw=st.one_of(st.none(), st.binary(max_size=40), HOSTILE),
)
def test_run(capsys, folder, small_instance, field, value, jobs, raw):
    lines = {"name": '"fuzz"', "repeats": "1", "warmup": "0", "timeout": "60"}
    if field in lines or field in ("description", "extra"):
        lines[field] = value
    body = "".join(f"{k} = {v}\n" for k, v in lines.items())
    if field in ("instances", "solvers"):
        body += f"{field} = {value}\n"
    else:
        body += (
            f'[[instances]]\nfile = "{small_instance}"\n'
            '[solvers]\nassignment = ["linear"]\nreference_paths = "csgraph-dijkstra"\n'
        )
    suite = folder / "fuzz.toml"
    if raw is not None:
        suite.write_bytes(raw if isinstance(raw, bytes) else raw.encode(errors="replace"))
    else:
        suite.write_text(body)
    argv = ["run", "--suite", suite, "--out", folder / "runs", "--no-report"]
    if jobs is not None:
        argv += ["--jobs", jobs]
    code, out = outcome(capsys, argv)
    if code == 0:  # the one valid shape of suite: its one cell is stored, and ok
        assert "1 cells" in out and ("1 ok" in out or "1 already done" in out)


@examples(40)
@given(what=st.sampled_from(["missing", "file", "empty", "garbage store", "hostile"]), name=HOSTILE)
def test_report_and_show(capsys, folder, small_instance, what, name):
    safe = "".join(c for c in name if c in string.ascii_letters + string.digits) or "x"
    target = folder / f"rep-{what}-{safe[:20]}"
    if what == "file":
        target.write_text("not a folder")
    elif what == "empty":
        target.mkdir(exist_ok=True)
    elif what == "garbage store":
        target.mkdir(exist_ok=True)
        (target / "results.sqlite").write_bytes(b"garbage" * 10)
    elif what == "hostile":
        target = name
    code, _ = outcome(capsys, ["report", target])
    assert code == 2 or what == "hostile"
    code, _ = outcome(capsys, ["show", small_instance, "-o", folder / f"{safe[:20]}.{name[:5]}"])
