"""The instance model: validation, normalisation, JSON round trip."""

import copy
import importlib.util
import json
from pathlib import Path

import numpy as np
import pytest

import blabench
from blabench.errors import BlabenchError, InvalidInstanceError
from blabench.instance import SCHEMA, Instance, Params, load_instance, save_instance

SQUARE = [[0, 0], [2, 0], [2, 2], [0, 2]]


def valid_dict():
    """The example of docs/instance-format.rst: a clockwise square, closing vertex given."""
    return {
        "schema": "blabench.instance/1",
        "name": "square-m2",
        "object": [[0, 0], [0, 2], [2, 2], [2, 0], [0, 0]],
        "robots": [[-1.0, 1.0, 0.0], [3.0, 1.0, 3.14]],
        "tasks": [[1.0, -0.3, 1.5707963], [1.0, 2.3, -1.5707963]],
        "params": {"DR": 0.15, "SR": 0.24, "DS": 1.2, "lambda_a": 0.8, "delta_theta": 0.0349066},
        "meta": {"generator": "hand", "seed": 7},
    }


def with_change(path, value):
    d = valid_dict()
    target = d
    for key in path[:-1]:
        target = target[key]
    if value is KeyError:
        del target[path[-1]]
    else:
        target[path[-1]] = value
    return d


def test_design_example_loads_and_normalises():
    inst = Instance.from_dict(valid_dict())
    assert inst.m == 2
    assert inst.n_vertices == 4  # closing vertex dropped
    x, y = inst.object[:, 0], inst.object[:, 1]
    assert np.dot(x, np.roll(y, -1)) - np.dot(np.roll(x, -1), y) > 0  # counter-clockwise
    assert inst.params == Params()
    assert inst.meta == {"generator": "hand", "seed": 7}


def test_generated_example_has_the_design_keys_and_name():
    inst = blabench.generate("comb", robots=32, seed=7)
    d = json.loads(inst.to_json())
    assert list(d) == ["schema", "name", "object", "robots", "tasks", "params", "meta"]
    assert d["schema"] == SCHEMA
    assert d["name"] == "comb-m32-s7"
    assert d["params"] == {
        "DR": 0.15,
        "SR": 0.24,
        "DS": 1.2,
        "lambda_a": 0.8,
        "delta_theta": 0.0349066,
    }
    assert d["meta"]["seed"] == 7


def test_missing_params_take_the_paper_values():
    d = valid_dict()
    d["params"] = {"DR": 0.1}
    inst = Instance.from_dict(d)
    assert inst.params.DR == 0.1 and inst.params.SR == 0.24
    del d["params"], d["meta"], d["name"]
    assert Instance.from_dict(d).params == Params()


def test_round_trip(tmp_path):
    inst = blabench.generate("hook", robots=23, seed=3, layout="side")
    path = save_instance(inst, tmp_path / "a.json")
    back = load_instance(path)
    assert back.to_json() == inst.to_json()
    for name in ("object", "robots", "tasks"):
        np.testing.assert_array_equal(getattr(back, name), getattr(inst, name))
    assert back.params == inst.params and back.name == inst.name and back.meta == inst.meta


def test_instance_is_read_only():
    inst = Instance.from_dict(valid_dict())
    with pytest.raises(ValueError):
        inst.robots[0, 0] = 5.0
    with pytest.raises(AttributeError):
        inst.name = "x"


NAN = float("nan")
INF = float("inf")

# (change, error type, the field the message must name, a phrase of the message)
MALFORMED = [
    ((("schema",), "blabench.instance/2"), "schema", "unsupported schema"),
    ((("schema",), KeyError), "schema", "missing"),
    ((("robots",), KeyError), "robots", "missing"),
    ((("colour",), "red"), "colour", "unknown key"),
    ((("params", "Dr"), 0.2), "params", "unknown parameter"),
    ((("params", "DR"), -0.1), "params.DR", "positive"),
    ((("params", "SR"), "fast"), "params.SR", "number"),
    ((("object",), [[0, 0], [1, 1], [1, 0], [0, 1]]), "object", "not a simple polygon"),
    ((("object",), [[0, 0], [1, 0], [0, 0]]), "object", "at least 3 distinct"),
    ((("object",), [[0, 0], [1, 0], [2, 0]]), "object", "degenerate.*collinear"),
    ((("object",), [[0, 0], [2, 0], [NAN, 2]]), "object[2]", "non-finite"),
    ((("object",), [[0, 0], [2, 0], [2]]), "object[2]", "must be"),
    ((("object",), []), "object", "at least 3"),
    ((("object",), [[0, 0], [2, 0], ["a", 2]]), "object[2][0]", "number"),
    ((("robots",), [[-1.0, 1.0, 0.0], [3.0, INF, 0.0]]), "robots[1][1]", "non-finite"),
    ((("robots",), [[-1.0, 1.0], [3.0, 1.0, 0.0]]), "robots[0]", "x, y, heading"),
    ((("robots",), [[1.0, 1.0, 0.0], [3.0, 1.0, 0.0]]), "robots[0]", "inside the object"),
    ((("robots",), [[-0.1, 1.0, 0.0], [3.0, 1.0, 0.0]]), "robots[0]", "overlaps the object"),
    ((("robots",), [[-1.0, 1.0, 0.0], [-1.0, 1.2, 0.0]]), "robots[1]", "overlaps robot"),
    ((("robots",), [[-1.0, 1.0, 0.0]]), "tasks", "counts must match"),
    ((("robots",), []), "robots", "at least one"),
    ((("robots",), "many"), "robots", "list"),
    ((("tasks",), [[1.0, 0.5, 0.0], [1.0, 2.3, 0.0]]), "tasks[0]", "inside the object"),
    ((("tasks",), [[1.0, -0.1, 0.0], [1.0, 2.3, 0.0]]), "tasks[0]", "overlaps the object"),
    ((("tasks",), [[1.0, -0.3, 0.0], [1.2, -0.3, 0.0]]), "tasks[1]", "too close"),
    ((("tasks",), [[1.0, -0.3, True], [1.0, 2.3, 0.0]]), "tasks[0][2]", "number"),
    # a C round robots[1] whose mouth (0.2) is narrower than 2 DR: closed off
    (
        (
            ("object",),
            [
                [2, 0],
                [4, 0],
                [4, 0.9],
                [3.5, 0.9],
                [3.5, 0.5],
                [2.5, 0.5],
                [2.5, 1.5],
                [3.5, 1.5],
                [3.5, 1.1],
                [4, 1.1],
                [4, 2],
                [2, 2],
            ],
        ),
        "robots[1]",
        "cannot reach it from outside",
    ),
    ((("name",), 5), "name", "string"),
    ((("meta",), [1, 2]), "meta", "object"),
]


@pytest.mark.parametrize(
    ("change", "field", "phrase"), MALFORMED, ids=[f"{c[0][-1]}-{p}" for c, _, p in MALFORMED]
)
def test_malformed_instance_is_rejected(change, field, phrase):
    d = with_change(*change)
    with pytest.raises(InvalidInstanceError, match=phrase) as info:
        Instance.from_dict(d)
    assert str(info.value).startswith(field + ":") or field in str(info.value)
    assert info.value.field is None or info.value.field.split("[")[0] == field.split("[")[0]
    assert isinstance(info.value, BlabenchError) and isinstance(info.value, ValueError)


def test_error_carries_field_index_value():
    d = valid_dict()
    d["robots"][1] = [3.0, INF, 0.0]
    with pytest.raises(InvalidInstanceError) as info:
        Instance.from_dict(d)
    assert (info.value.field, info.value.index, info.value.value) == ("robots", (1, 1), INF)


def test_out_of_range_numbers_are_named_in_plain_words(tmp_path):
    # 1e400 reads as inf in JSON; 1e16 is past the coordinate limit: no numpy reprs.
    path = tmp_path / "big.json"
    for text, words in (
        ("1e400", r"robots\[1\]\[2\]: non-finite number inf \(a number past the float range"),
        ("1e16", r"robots\[1\]\[2\]: must be at most 1e\+15 in magnitude, got 1e\+16$"),
    ):
        path.write_text(json.dumps(valid_dict()).replace("3.14", text))
        with pytest.raises(InvalidInstanceError, match=words) as info:
            load_instance(path)
        assert "np." not in str(info.value)


def test_not_json(tmp_path):
    path = tmp_path / "bad.json"
    path.write_text('{"schema": ')
    with pytest.raises(InvalidInstanceError, match=r"bad.json: not valid JSON.*line 1"):
        load_instance(path)
    path.write_text(json.dumps(valid_dict()).replace("3.14", "NaN"))
    with pytest.raises(InvalidInstanceError, match=r"robots\[1\]\[2\]: non-finite number"):
        load_instance(path)
    path.write_text("[1, 2]")
    with pytest.raises(InvalidInstanceError, match="must be a JSON object"):
        load_instance(path)


def test_file_errors_name_the_file(tmp_path):
    path = tmp_path / "x.json"
    path.write_text(json.dumps(with_change(("tasks",), [[1.0, 0.5, 0.0], [1.0, 2.3, 0.0]])))
    with pytest.raises(InvalidInstanceError, match=r"x.json: tasks\[0\]: centre"):
        load_instance(path)
    with pytest.raises(InvalidInstanceError, match="cannot read"):
        load_instance(tmp_path / "missing.json")


def test_construction_from_arrays_is_validated_too():
    good = valid_dict()
    inst = Instance(
        object=np.array(SQUARE, float),
        robots=np.array(good["robots"]),
        tasks=np.array(good["tasks"]),
    )
    assert inst.m == 2
    with pytest.raises(InvalidInstanceError, match="inside the object"):
        Instance(
            object=np.array(SQUARE, float),
            robots=np.array([[1.0, 1.0, 0.0]]),
            tasks=np.array([[1.0, -0.3, 0.0]]),
        )


def test_valid_dict_is_not_mutated():
    d = valid_dict()
    before = copy.deepcopy(d)
    Instance.from_dict(d)
    assert d == before


def test_write_atomic_writes_text_or_bytes_whole_or_not_at_all(tmp_path):
    from blabench.instance import write_atomic

    write_atomic(tmp_path / "a.txt", "héllo")
    write_atomic(tmp_path / "a.npy", lambda f: np.save(f, np.arange(3)))
    assert (tmp_path / "a.txt").read_text(encoding="utf-8") == "héllo"
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.arange(3))

    def half_then_fail(f):
        f.write(b"partial")
        raise OSError("disk full")

    with pytest.raises(OSError, match="disk full"):
        write_atomic(tmp_path / "a.npy", half_then_fail)
    np.testing.assert_array_equal(np.load(tmp_path / "a.npy"), np.arange(3))  # old file kept
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npy", "a.txt"]  # no temporary left


def test_digest_is_of_the_content_not_the_name():
    from blabench import generate

    a = generate("comb", robots=5, seed=1)
    same = Instance(a.object, a.robots, a.tasks, a.params, name="other", meta={"x": 1})
    moved = a.robots.copy()
    moved[0, 2] += 0.5  # a heading is content too
    assert same.digest == a.digest
    assert Instance(a.object, moved, a.tasks, a.params).digest != a.digest
    assert Instance(a.object, a.robots, a.tasks, {"DR": 0.14}).digest != a.digest


# ------------------------------------------------------------------ reachability


def ring_instance(mouth, scale=1.0, tasks=((20, 20), (-6, 20)), robots=((-6, 30), (50, 20))):
    """A square C, 40 across, walls 8 thick, entered through ``mouth`` in its right wall.

    DR = 2: the inside (centre (20, 20)) is reachable when ``mouth`` >= 2 DR = 4.
    Every length, DR, SR and DS included, is multiplied by ``scale``.
    """
    lo, hi = 20 - mouth / 2, 20 + mouth / 2
    ring = [
        (0, 0),
        (40, 0),
        (40, lo),
        (32, lo),
        (32, 8),
        (8, 8),
        (8, 32),
        (32, 32),
        (32, hi),
        (40, hi),
        (40, 40),
        (0, 40),
    ]
    return {
        "schema": SCHEMA,
        "object": (np.array(ring) * scale).tolist(),
        "robots": [[x * scale, y * scale, 0.0] for x, y in robots],
        "tasks": [[x * scale, y * scale, 0.0] for x, y in tasks],
        "params": {"DR": 2 * scale, "SR": 3 * scale, "DS": 16 * scale},
    }


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_a_mouth_of_exactly_2dr_lets_a_disc_in_along_its_centre_line(scale):
    # (36, 20) sits in the mouth, its disc touching both of the mouth's walls; (20, 20)
    # is in the room on the mouth's centre line: a disc drives straight in
    d = ring_instance(4.0, scale, tasks=((20, 20), (36, 20)), robots=((-6, 30), (50, 20)))
    inst = Instance.from_dict(d)
    assert inst.m == 2


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
def test_round_a_corner_past_a_mouth_the_routes_need_their_margin(scale):
    # (24, 24) is in the room off the mouth's line: a disc gets there only by turning
    # past the mouth, and the disc routes keep 1.00003 DR off the object, so it is
    # refused behind a mouth under TIGHT_GAP DR (2.00006) and let in above it
    from blabench.routes import TIGHT_GAP

    for mouth, ok in ((2.0, False), (2 * (1 + 2e-5), False), (TIGHT_GAP * (1 + 2e-5), True)):
        d = ring_instance(2 * mouth, scale, tasks=((-6, 10), (-6, 20)), robots=((50, 20), (24, 24)))
        if ok:
            assert Instance.from_dict(d).m == 2
            continue
        with pytest.raises(InvalidInstanceError) as info:
            Instance.from_dict(d)
        err = info.value
        assert (err.field, err.index, err.value) == ("robots", 1, [24 * scale, 24 * scale])
        assert "only through a gap narrower than about 2.00006 DR" in str(err), mouth


@pytest.mark.parametrize("scale", [1e-6, 1.0, 1e6])
@pytest.mark.parametrize("field", ["tasks", "robots"])
def test_a_mouth_narrower_than_2dr_closes_the_inside_off(scale, field):
    outside = ((-6, 10), (-6, 20)) if field == "tasks" else ((-6, 10), (-6, 30))
    d = ring_instance(4.0 * (1 - 1e-4), scale, tasks=outside, robots=((50, 20), (-6, 30)))
    inside = [20 * scale, 20 * scale, 0.0]
    d[field][1] = inside  # the other field all outside
    with pytest.raises(InvalidInstanceError) as info:
        Instance.from_dict(d)
    err = info.value
    assert (err.field, err.index, err.value) == (field, 1, inside[:2])
    assert str(err).startswith(f"{field}[1]: centre [")
    assert f"a disc of radius DR={2 * scale:g} cannot reach it from outside the object" in str(err)
    assert "narrower than 2 DR" in str(err)


@pytest.mark.parametrize("width", [2.00002, 2.001])
def test_round_the_bend_of_a_slot_a_hair_over_2dr_is_refused_only_under_the_routes_margin(width):
    # An L-shaped slot ``width`` DR wide (DR = 1): a point along its first leg is in
    # straight view of the mouth, and a disc drives in along the centre line; a point
    # round the bend is reached by turning in the slot, which the disc routes (1.00003
    # DR off the object) resolve only when the slot is wider than 2.00006 DR.
    h = width / 2
    obj = [(0, 0), (10, 0), (10, 10), (0, 10), (0, 5 + h), (6, 5 + h), (6, 2), (6 - width, 2)]
    obj += [(6 - width, 5 - h), (0, 5 - h)]
    along, round_bend = [3.0, 5.0, 0.0], [6 - h, 3.5, 0.0]

    def inst(task):
        return Instance(object=obj, robots=[[-2, 5, 0], [-2, 8, 0]], tasks=[task, [-2, 1, 0]],
                        params=Params(DR=1.0, SR=1.6, DS=8.0))  # fmt: skip

    assert inst(along).m == 2
    if width > 2.00006:
        assert inst(round_bend).m == 2
    else:
        with pytest.raises(InvalidInstanceError, match="round a bend of a slot") as info:
            inst(round_bend)
        assert (info.value.field, info.value.index) == ("tasks", 0)


def test_validate_command_names_the_unreachable_task_point(tmp_path, capsys):
    from blabench.cli import main

    path = tmp_path / "ring.json"
    path.write_text(json.dumps(ring_instance(3.0)))
    assert main(["validate", str(path)]) == 2
    err = capsys.readouterr().err.strip().splitlines()
    assert len(err) == 1 and err[0].startswith(f"error: {path}: tasks[0]: centre [20.0, 20.0]")
    path.write_text(json.dumps(ring_instance(4.0)))
    assert main(["validate", str(path)]) == 0


# ------------------------------------------------------------------ motion fixtures

MOTION = Path(__file__).resolve().parent / "data" / "motion"


def motion_fixtures():
    spec = importlib.util.spec_from_file_location("make_fixtures", MOTION / "make_fixtures.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.mark.parametrize("path", sorted(MOTION.glob("*.json")), ids=lambda p: p.stem)
def test_every_motion_fixture_loads_and_is_valid(path):
    inst = load_instance(path)  # every rule, reachability included
    assert 10 <= inst.m <= 30
    factor = float(path.stem.split("-x")[1]) if "-x" in path.stem else 1.0
    assert inst.params == Params(DR=0.15 * factor, SR=0.24 * factor, DS=1.2 * factor)
    if factor != 1.0:  # the side layout, every length scaled
        side = load_instance(MOTION / f"{path.stem.split('-x')[0]}.json")
        for name in ("object", "robots", "tasks"):
            a, b = getattr(inst, name), getattr(side, name)
            np.testing.assert_allclose(a[:, :2], factor * b[:, :2], rtol=1e-11, atol=0)
        np.testing.assert_array_equal(inst.tasks[:, 2], side.tasks[:, 2])


def test_motion_fixtures_are_complete_and_made_again_by_their_script():
    built = motion_fixtures().build()
    objects = ("slot", "fork", "teeth", "ring", "castle")
    assert sorted(built) == sorted(
        f"{o}-{v}" for o in objects for v in ("around", "side", "side-x0.01", "side-x10000")
    )
    assert sorted(p.stem for p in MOTION.glob("*.json")) == sorted(built)
    for name, inst in built.items():
        kept = load_instance(MOTION / f"{name}.json")
        assert (kept.name, kept.meta, kept.params) == (inst.name, inst.meta, inst.params)
        for field in ("object", "robots", "tasks"):  # to the last bits GEOS may change
            np.testing.assert_allclose(
                getattr(kept, field), getattr(inst, field), rtol=1e-9, atol=1e-9 * inst.params.DR
            )


def test_motion_fixtures_hold_the_hard_arrangements():
    dr = 0.15
    slot = load_instance(MOTION / "slot-around.json")
    pairs = slot.tasks[:10, :2].reshape(5, 2, 2)  # level pairs on the slot's two walls
    across = np.hypot(*(pairs[:, 0] - pairs[:, 1]).T)
    np.testing.assert_allclose(across, 0.725001 - 2 * (dr + 0.05), atol=1e-8)
    castle = load_instance(MOTION / "castle-side.json")
    for top, left, right in castle.tasks[:6, :2].reshape(2, 3, 2):
        assert top[1] > left[1] == right[1] and left[0] < top[0] < right[0]
        assert np.hypot(*(right - left)) - 2 * dr < 2 * dr  # no disc passes between them
    ring = load_instance(MOTION / "ring-around.json")
    inside = (np.abs(ring.tasks[:, :2]) < 1.2).all(axis=1)  # within the inner square
    assert inside.sum() >= 3


def test_an_overlap_a_hair_short_says_by_how_much():
    # Printed to six digits the two sides read alike ("centres 0.3 apart, less than 2 DR =
    # 0.3"); the message gives the shortfall in DR.
    square = [[0, 0], [1, 0], [1, 1], [0, 1]]
    with pytest.raises(InvalidInstanceError, match=r"less than 2 DR = 0\.3 by 2e-08 DR"):
        blabench.Instance(
            object=square,
            robots=[[-2, 0, 0], [-2 + 0.3 * (1 - 1e-8), 0, 0]],
            tasks=[[3, 0, 0], [4, 0, 0]],
        )
    with pytest.raises(InvalidInstanceError, match=r"less than DR by 1e-08 DR"):
        blabench.Instance(
            object=square,
            robots=[[-0.15 * (1 - 1e-8), 0.5, 0], [-3, 0, 0]],
            tasks=[[3, 0, 0], [4, 0, 0]],
        )
