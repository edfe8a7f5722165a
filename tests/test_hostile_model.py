"""Hostile input on the model side (issue #16): typed errors, one line, quickly.

The generator's options, instance numbers and files, graphs and path costs of
another instance, output targets that must not be replaced, and Ctrl-C while a
GIF is written.
"""

import copy
import json
import math
import os
import socket
import stat

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

import blabench
import solvers
from blabench import generator
from blabench.assignment import Assignment
from blabench.cli import main
from blabench.errors import BlabenchError, InvalidInstanceError, OutputError
from blabench.instance import Instance, load_instance, write_atomic
from blabench.visgraph import visibility_graph

# ------------------------------------------------------------------ generator options


@pytest.mark.parametrize(
    ("shape", "options", "message"),
    [
        ("random", {"vertices": 1e308}, r"vertices: must be an integer in \[3, 2000\], got 1e\+30"),
        ("convex", {"scale": math.nan}, r"scale: must be a number in \[0.01, 500\], got nan"),
        ("convex", {"scale": math.inf}, r"scale: .* got inf"),
        ("convex", {"scale": 1e308}, r"scale: .* got 1e\+308"),
        ("convex", {"scale": 1e6}, r"scale: must be a number in \[0.01, 500\], got 1000000.0"),
        ("convex", {"band": [1]}, r"band: must be two distances \[near, far\], got \[1\]"),
        ("convex", {"band": (0.5, "x")}, r"band: must be a number in \[0, 1000\], got 'x'"),
        ("convex", {"band": (0.5, 1e9)}, r"band: must be a number in \[0, 1000\], got 10+"),
        ("comb", {"teeth": 0}, r"teeth: must be an integer in \[1, 1000\], got 0"),
        ("comb", {"teeth": 1000000}, r"teeth: must be an integer in \[1, 1000\], got 1000000"),
        ("comb", {"teeth": 2.5}, r"teeth: must be an integer .* got 2.5"),
        ("comb", {"teeth": True}, r"teeth: must be an integer .* got True"),
        ("comb", {"teeth": "4"}, r"teeth: must be an integer .* got '4'"),
        ("comb", {"teeth": [4]}, r"teeth: must be an integer .* got \[4\]"),
        ("comb", {"teeth": 10**400}, r"teeth: must be an integer .* got an integer of 1329 bits"),
        ("convex", {"sides": 2}, r"sides: must be an integer in \[3, 5000\], got 2"),
        ("spiral", {"turns": 1000}, r"turns: must be a number in \[0.5, 100\], got 1000"),
        ("convex", {"task_margin": -1}, r"task_margin: must be a number in \[0, 100\], got -1"),
        ("convex", {"transport": 1e308}, r"transport: must be a number in \[-1e\+06, 1e\+06\]"),
        ("convex", {"side": math.nan}, r"side: must be a number"),
        ("convex", {"layout": ["around"]}, r"layout: must be one of around, side"),
        ("convex", {"colour": 1}, r"colour: unknown option 'colour' for shape 'convex'"),
        ("hook", {"teeth": 3}, r"teeth: unknown option 'teeth' for shape 'hook'"),
        ("convex", {"params": [1]}, r"params: must be an object, got list"),
        ("convex", {"params": {"DR": 1e-308}}, r"params.DR: must lie in \[1e-06, 1e\+15\]"),
        ("convex", {"params": {"SR": 2.0}}, r"params.SR: must be at most DS = 1.2, got 2"),
        # each option within its range, together beyond what builds in seconds
        ("comb", {"teeth": 1000, "scale": 100}, r"scale: .* needs grid work .* more than"),
        ("convex", {"scale": 500, "band": (0.5, 1000)}, r"scale: .* needs grid work"),
        ("convex", {"robots": 100_000, "band": (0.5, 1000)}, r"scale: .* grid points in the band"),
    ],
)
def test_generator_options_are_checked_up_front(shape, options, message):
    options = {"robots": 5, **options}
    with pytest.raises(InvalidInstanceError, match=message):
        blabench.generate(shape, seed=1, **options)


@pytest.mark.parametrize("robots", [0, 100_001, 2.5, True, "5", 10**400, math.nan])
def test_robots_are_an_integer_up_to_the_cap(robots):
    with pytest.raises(InvalidInstanceError, match=r"robots: must be an integer in \[1, 100000\]"):
        blabench.generate("convex", robots=robots)


def test_valid_options_keep_their_bytes():
    # numpy scalars are accepted as the plain numbers they are; meta stays JSON
    a = blabench.generate("comb", robots=7, seed=3, teeth=5, scale=2.0, band=[0.5, 2.0])
    b = blabench.generate(
        "comb",
        robots=np.int64(7),
        seed=3,
        teeth=np.int64(5),
        scale=np.float64(2.0),
        band=(0.5, 2.0),
    )
    assert a.to_json() == b.to_json()


@pytest.mark.parametrize(
    ("option", "message"),
    [
        ("scale=nan", "scale: must be a number in"),
        ("teeth=1000000", "teeth: must be an integer"),
        ("band=[1]", "band: must be two distances"),
        ("colour=3", "unknown option 'colour'"),
    ],
)
def test_cli_generate_bad_option_is_exit_2_one_line(tmp_path, capsys, option, message):
    out = tmp_path / "x.json"
    code = main(
        ["generate", "--shape", "comb", "--robots", "5", "--option", option, "-o", str(out)]
    )
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and err.startswith("error: ") and message in err
    assert not out.exists()


# ------------------------------------------------------------------ instance numbers and files


@pytest.fixture(scope="module")
def valid():
    return blabench.generate("convex", robots=3, seed=1).to_dict()


def changed(d, path, value):
    d = copy.deepcopy(d)
    target = d
    for key in path[:-1]:
        target = target[key]
    target[path[-1]] = value
    return d


@pytest.mark.parametrize(
    ("path", "value", "message"),
    [
        (("object", 0, 0), 1e308, r"object\[0\]\[0\]: must be at most 1e\+15 in magnitude"),
        (("robots", 1, 1), -1.7e308, r"robots\[1\]\[1\]: must be at most 1e\+15"),
        (("tasks", 2, 2), 1e300, r"tasks\[2\]\[2\]: must be at most 1e\+15"),
        (("robots", 0, 0), 10**400, r"robots\[0\]\[0\]: must be at most 1e\+15 .* 1329 bits"),
        (("params", "SR"), 1e-308, r"params.SR: must lie in \[1e-06, 1e\+15\], got 1e-308"),
        (("params", "DR"), 10**400, r"params.DR: must be a finite positive number"),
        (("params", "delta_theta"), 1e-300, r"params.delta_theta: must lie in \[0.001, 3.14"),
        (("params", "lambda_a"), 1e9, r"params.lambda_a: must lie in"),
        (("params", "DS"), "1", r"params.DS: must be a number, got '1'"),
        (("meta",), {"x": [[[]]] * 2 + [10**5000 if False else 1]}, None),
    ],
)
def test_instance_numbers_are_range_checked(valid, path, value, message):
    d = changed(valid, path, value)
    if message is None:
        Instance.from_dict(d)
        return
    with pytest.raises(InvalidInstanceError, match=message):
        Instance.from_dict(d)


def test_a_scene_far_from_the_origin_must_be_resolvable(valid):
    # 1e12 away, DR = 0.15 is 1.5e-13 of the coordinates: float spacing is 1.2e-4
    far = {
        k: [[x + 1e12 if i < 2 else x for i, x in enumerate(row)] for row in valid[k]]
        for k in ("object", "robots", "tasks")
    }
    with pytest.raises(
        InvalidInstanceError,
        match=r"params.DR: 0.15 is below 1e-06 x the "
        r"largest coordinate 1e\+12",
    ):
        Instance.from_dict({**valid, **far})
    # the same scene scaled up with it is fine
    s = 1e7
    scaled = {
        k: [[x * s if i < 2 else x for i, x in enumerate(row)] for row in valid[k]]
        for k in ("object", "robots", "tasks")
    }
    params = {k: v * s if k in ("DR", "SR", "DS") else v for k, v in valid["params"].items()}
    Instance.from_dict({**valid, **scaled, "params": params})


def test_a_tiny_scene_is_refused(valid):
    s = 1e-300
    tiny = {
        k: [[x * s if i < 2 else x for i, x in enumerate(row)] for row in valid[k]]
        for k in ("object", "robots", "tasks")
    }
    with pytest.raises(InvalidInstanceError):
        Instance.from_dict({**valid, **tiny, "params": {"DR": 1.5e-301}})
    with pytest.raises(InvalidInstanceError, match=r"object: its extent .* is below 1e-06"):
        Instance.from_dict({**valid, "object": [[0, 0], [1e-150, 0], [0, 1e-150]]})


def deep(depth):
    return "[" * depth + "]" * depth


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (deep(100_000).encode(), "nested too deep"),
        (
            ('{"schema": "blabench.instance/1", "object": ' + deep(100_000) + "}").encode(),
            "nested too deep",
        ),
        (b'{"x": ' + b"1" * 5000 + b"}", "not usable JSON: an integer of more than 4300 digits$"),
        (b"\xff\xfe{\x00}", "cannot read: UnicodeDecodeError"),
        (
            b'{"schema": "blabench.instance/1", "object": [[1e308, 0], [-1.7e308, 0], [0, 1e308]],'
            b' "robots": [[5, 5, 0]], "tasks": [[6, 6, 0]]}',
            r"object\[0\]\[0\]: must be at most",
        ),
        (
            b'{"schema": "blabench.instance/1", "object": [[0, 0], [1, 0], [0, 1]], '
            b'"robots": [[' + str(10**400).encode() + b', 5, 0]], "tasks": [[6, 6, 0]]}',
            r"robots\[0\]\[0\]: must be at most",
        ),
    ],
)
def test_validate_hostile_files_exit_2_one_line(tmp_path, capsys, content, message):
    path = tmp_path / "bad.json"
    path.write_bytes(content)
    with pytest.raises(InvalidInstanceError, match=message):
        load_instance(path)
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and err.startswith(f"error: {path}: ")


def test_validate_a_fifo_does_not_block(tmp_path, capsys):
    fifo = tmp_path / "in.json"
    os.mkfifo(fifo)
    assert main(["validate", str(fifo)]) == 2
    assert "not a regular file" in capsys.readouterr().err


@st.composite
def hostile(draw):
    """A value of a wrong type, a non-finite or huge or tiny number, or deep nesting."""
    return draw(
        st.one_of(
            st.none(),
            st.booleans(),
            st.text(max_size=4),
            st.integers(min_value=-(10**400), max_value=10**400),
            st.floats(allow_nan=True, allow_infinity=True),
            st.sampled_from([1e308, -1.7e308, 1e-308, 5e-324, 0, -1, 10**400, 1e15, 1e16, 2.5]),
            st.lists(st.floats(), max_size=3),
            st.builds(lambda d: json.loads(deep(d)), st.integers(1, 200)),
            st.dictionaries(st.text(max_size=3), st.integers(), max_size=2),
        )
    )


OPTION_NAMES = sorted(
    {k for opts in generator.SHAPE_OPTIONS.values() for k in opts}
    | set(generator.OPTION_LIMITS)
    | {"params", "layout", "heading", "bogus"}
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    shape=st.sampled_from(sorted(generator.SHAPES)),
    robots=st.one_of(st.integers(1, 8), hostile()),
    options=st.dictionaries(st.sampled_from(OPTION_NAMES), hostile(), max_size=3),
)
def test_generator_property_typed_error_or_valid(shape, robots, options):
    try:
        inst = blabench.generate(shape, robots=robots, seed=1, **options)
    except BlabenchError:
        return
    assert isinstance(inst, Instance) and inst.m == robots


FIELD_PATHS = [
    ("object",),
    ("robots",),
    ("tasks",),
    ("object", 0),
    ("robots", 1),
    ("object", 1, 0),
    ("robots", 0, 1),
    ("tasks", 2, 2),
    ("params",),
    ("params", "DR"),
    ("params", "SR"),
    ("params", "delta_theta"),
    ("name",),
    ("meta",),
    ("schema",),
    ("extra",),
]


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(path=st.sampled_from(FIELD_PATHS), value=hostile())
def test_from_dict_property_typed_error_or_valid(valid, path, value):
    try:
        inst = Instance.from_dict(changed(valid, path, value))
    except BlabenchError:
        return
    assert np.isfinite(inst.robots).all() and (np.abs(inst.object) <= 1e15).all()


# ------------------------------------------------------------------ graphs, path costs, assignments


@pytest.fixture(scope="module")
def pair():
    a = blabench.generate("comb", robots=6, seed=1)
    b = blabench.generate("comb", robots=6, seed=2)
    return a, b


def test_path_costs_of_another_instance_are_refused(pair):
    a, b = pair
    pb = solvers.path_costs(b)
    ab = solvers.assign(pb.lengths)
    with pytest.raises(
        InvalidInstanceError,
        match=r"path_costs: were computed for another "
        r"instance \(digest",
    ):
        blabench.simulate(a, ab, pb)
    with pytest.raises(InvalidInstanceError, match=r"path_costs: were computed for another"):
        solvers.drive(a, ab, pb, "moment")


def test_an_assignment_of_other_costs_is_refused(pair):
    a, b = pair
    pa = solvers.path_costs(a)
    other = solvers.assign(solvers.path_costs(b).lengths)  # same m, other matrix
    with pytest.raises(
        InvalidInstanceError,
        match=r"assignment\[\d\]: was not computed on "
        r"these path costs",
    ):
        blabench.simulate(a, other, pa)
    hand = Assignment(task_of=np.arange(6), costs=np.zeros(3), method="x")
    with pytest.raises(InvalidInstanceError, match=r"assignment\[0\]: was not computed"):
        blabench.simulate(a, hand, pa)


@pytest.mark.parametrize(
    ("options", "message"),
    [
        ({"max_steps": 0}, "max_steps: must be an integer >= 1"),
        ({"max_steps": 2.5}, "max_steps: must be an integer >= 1"),
        ({"max_turn": 1e308}, r"max_turn: must be a number in \[1e-09, 3.14"),
        ({"patience": math.nan}, r"patience: must be an integer in \[1, 1e\+06\]"),
        ({"patience": 1.5}, r"patience: must be an integer in \[1, 1e\+06\], got 1.5"),
        ({"align": 0.5}, r"align: must be an integer in \[0, 1\]"),
        ({"k_attract": "1"}, "k_attract: must be a number"),
    ],
)
def test_simulator_options_are_checked(pair, options, message):
    a, _ = pair
    pa = solvers.path_costs(a)
    with pytest.raises(InvalidInstanceError, match=message):
        blabench.simulate(a, solvers.assign(pa.lengths), pa, **options)


def test_the_graph_of_another_instance_with_the_same_m_is_refused(pair):
    a, b = pair
    with pytest.raises(InvalidInstanceError, match="graph: was built for another instance"):
        solvers.path_costs(a, graph=visibility_graph(b))


# ------------------------------------------------------------------ writing files


def _refused(target, kind):
    with pytest.raises(OutputError, match=f"{target}: is {kind}"):
        write_atomic(target, "x")
    assert not any(p.name.startswith(f".{target.name}.") for p in target.parent.iterdir())


def test_write_atomic_refuses_a_fifo_a_socket_a_folder(tmp_path):
    fifo = tmp_path / "fifo"
    os.mkfifo(fifo)
    _refused(fifo, "a FIFO")
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)
    sock_path = tmp_path / "sock"
    with socket.socket(socket.AF_UNIX) as sock:
        sock.bind(str(sock_path))
        _refused(sock_path, "a socket")
    (tmp_path / "dir").mkdir()
    _refused(tmp_path / "dir", "a folder")


@pytest.mark.skipif(os.geteuid() != 0, reason="making a device node needs root")
def test_write_atomic_refuses_a_device_node(tmp_path):
    node = tmp_path / "null"
    os.mknod(node, stat.S_IFCHR | 0o600, os.makedev(1, 3))  # like /dev/null, in tmp_path
    _refused(node, "a character device")
    assert stat.S_ISCHR(os.lstat(node).st_mode)


def test_write_atomic_refuses_a_symlink(tmp_path):
    target = tmp_path / "real.json"
    target.write_text("keep")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    with pytest.raises(OutputError, match="link.json: is a symbolic link"):
        write_atomic(link, "x")
    assert link.is_symlink() and target.read_text() == "keep"


def test_cli_output_onto_a_fifo_is_exit_2(tmp_path, capsys):
    fifo = tmp_path / "out.json"
    os.mkfifo(fifo)
    code = main(["generate", "--shape", "comb", "--robots", "3", "-o", str(fifo)])
    err = capsys.readouterr().err
    assert code == 2 and err.count("\n") == 1 and "FIFO" in err
    assert stat.S_ISFIFO(os.lstat(fifo).st_mode)


@pytest.mark.parametrize(("umask", "mode"), [(0o022, 0o644), (0o077, 0o600), (0o002, 0o664)])
def test_created_files_honour_the_umask(tmp_path, umask, mode):
    old = os.umask(umask)
    try:
        path = write_atomic(tmp_path / "new.json", "x")
        binary = write_atomic(tmp_path / "new.npy", lambda f: np.save(f, np.zeros(2)))
    finally:
        os.umask(old)
    assert stat.S_IMODE(os.stat(path).st_mode) == mode
    assert stat.S_IMODE(os.stat(binary).st_mode) == mode


def test_a_replaced_file_keeps_its_mode(tmp_path):
    path = tmp_path / "kept.json"
    path.write_text("old")
    path.chmod(0o640)
    write_atomic(path, "new")
    assert path.read_text() == "new" and stat.S_IMODE(os.stat(path).st_mode) == 0o640


# ------------------------------------------------------------------ Ctrl-C while writing a GIF


@pytest.mark.parametrize("stage", ["grab_frame", "finish"])
def test_ctrl_c_while_writing_a_gif_leaves_no_temporary_file(tmp_path, monkeypatch, stage):
    from matplotlib.animation import PillowWriter

    from blabench.plotting import save_simulation_gif

    inst = blabench.generate("convex", robots=2, seed=1)
    pc = solvers.path_costs(inst)
    sim = blabench.simulate(inst, solvers.assign(pc.lengths), pc)

    original = getattr(PillowWriter, stage)
    calls = []

    def interrupt(self, *args, **kwargs):
        calls.append(1)
        if stage == "grab_frame" and len(calls) == 1:  # a frame, so finish() can run
            return original(self, *args, **kwargs)
        raise KeyboardInterrupt

    monkeypatch.setattr(PillowWriter, stage, interrupt)
    with pytest.raises(KeyboardInterrupt):
        save_simulation_gif(inst, sim, tmp_path / "run.gif", max_frames=3)
    assert list(tmp_path.iterdir()) == []


@pytest.mark.parametrize("option", ["task_margin", "side", "transport"])
def test_none_is_no_value_for_an_option_with_a_default(option):
    # found by the property test above: task_margin=None crashed with a TypeError
    with pytest.raises(InvalidInstanceError, match=option):
        blabench.generate("comb", robots=1, seed=1, **{option: None})
    assert blabench.generate("comb", robots=1, seed=1, scale=None).m == 1  # None: fitted
