"""Maps: the JSON format, its errors, the built-in maps and the random maze generator."""

import json
from collections import deque

import numpy as np
import pytest

from fuzzyrl.envs.wheeled import (
    Map,
    MapError,
    builtin_maps,
    get_map,
    load_map,
    random_maze,
    save_map,
)
from fuzzyrl.envs.wheeled.builtin import build_all
from fuzzyrl.envs.wheeled.maps import MAP_DIR, dumps_map

P1_MAPS = [
    "p1_complex",
    "p1_tight",
    "corridor_083",
    "corridor_125",
    "corridor_167",
    "hoffmann",
    "hoffmann_dead_end",
]
P4_MAPS = ["p4_room", "p4_room_unseen"]


def test_builtin_list_is_what_the_issue_asks():
    assert sorted(builtin_maps()) == sorted(P1_MAPS + P4_MAPS)


def test_builtin_files_equal_their_builders():
    # the shipped JSON is exactly what builtin.py produces (regenerate with python -m ...builtin)
    for name, m in build_all().items():
        assert (MAP_DIR / f"{name}.json").read_text() == dumps_map(m), name


@pytest.mark.parametrize("name", P1_MAPS + P4_MAPS)
def test_builtin_maps_load_and_starts_are_clear(name):
    m = get_map(name)
    assert m.name == name and m.num_segments >= 4 and len(m.start) >= 1
    # P1's robot is 0.25 m wide; the Pioneer's rectangle reaches 0.33 m from its axle
    need = 0.33 if name.startswith("p4") else 0.125
    assert m.clearance(m.start[:, :2]).min() > need + 0.05
    assert not m.is_escaped(m.start[:, :2]).any()


def test_p1_complex_is_a_40_segment_maze_with_an_exit():
    m = get_map("p1_complex")
    assert 35 <= m.num_segments <= 45  # the benchmark's "40-segment map"
    assert m.goal is not None and len(m.exits) == 1
    gx, gy, _ = m.goal
    assert m.is_escaped([[gx, gy]]).all()


@pytest.mark.parametrize(
    "name,width", [("corridor_083", 0.83), ("corridor_125", 1.25), ("corridor_167", 1.67)]
)
def test_corridor_widths(name, width):
    m = get_map(name)
    # the start sits on the centreline, half a width from both walls
    x, y, _ = m.start[0]
    assert m.clearance([[x, y]])[0] == pytest.approx(width / 2, abs=1e-9)
    # the distance between the two walls of the first leg is the width
    ys = sorted({s[1] for s in m.segments if s[1] == s[3] and min(s[0], s[2]) <= 1.0})
    assert ys[-1] - ys[0] == pytest.approx(width, abs=1e-9)


def test_random_maze_is_deterministic_and_perfect():
    a, b, c = random_maze(6, 8, seed=3), random_maze(6, 8, seed=3), random_maze(6, 8, seed=4)
    np.testing.assert_array_equal(a.segments, b.segments)
    assert a.segments.shape != c.segments.shape or not np.array_equal(a.segments, c.segments)
    # flood fill over cells: every cell reachable from the start cell, none open to the outside
    rows, cols = 6, 8
    segs = a.segments

    def blocked(x0, y0, x1, y1):
        # is the shared edge of two adjacent unit cells covered by a wall?
        mx, my = (x0 + x1) / 2, (y0 + y1) / 2
        for sx0, sy0, sx1, sy1 in segs:
            if (
                sx0 == sx1
                and x0 != x1
                and abs(sx0 - max(x0, x1)) < 1e-9
                and min(sy0, sy1) <= my <= max(sy0, sy1)
            ):
                return True
            if (
                sy0 == sy1
                and y0 != y1
                and abs(sy0 - max(y0, y1)) < 1e-9
                and min(sx0, sx1) <= mx <= max(sx0, sx1)
            ):
                return True
        return False

    seen = {(0, 0)}
    todo = deque([(0, 0)])
    edges = 0
    while todo:
        c0, r0 = todo.popleft()
        for dc, dr in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            c1, r1 = c0 + dc, r0 + dr
            if 0 <= c1 < cols and 0 <= r1 < rows and (c1, r1) not in seen:
                if not blocked(c0 + 0.5, r0 + 0.5, c1 + 0.5, r1 + 0.5):
                    seen.add((c1, r1))
                    todo.append((c1, r1))
                    edges += 1
    assert len(seen) == rows * cols and edges == rows * cols - 1  # a spanning tree
    assert a.is_escaped([[cols + 0.5, rows - 0.5]]).all()
    assert get_map("random_maze:6x8:3").segments.shape == a.segments.shape


def test_save_load_roundtrip(tmp_path):
    m = get_map("hoffmann").with_goal(1.0, 2.0, 0.5)
    p = save_map(m, tmp_path / "h.json")
    back = load_map(p)
    np.testing.assert_allclose(back.segments, m.segments)
    np.testing.assert_allclose(back.start, m.start)
    assert back.goal == (1.0, 2.0, 0.5) and back.name == "hoffmann"


GOOD = {"name": "box", "segments": [[0, 0, 1, 0], [1, 0, 1, 1]], "start": [[0.5, 0.5, 0.0]]}


@pytest.mark.parametrize(
    "change,needle",
    [
        ({"segments": None}, "missing required field 'segments'"),
        ({"start": None}, "missing required field 'start'"),
        ({"segments": [[0, 0, 1]]}, "'segments[0]': expected [x0, y0, x1, y1]"),
        ({"segments": [[0, 0, 1, 0], [2, 2, 2, 2]]}, "'segments[1]': zero-length segment"),
        ({"segments": [[0, 0, float("nan"), 0]]}, "'segments[0]'"),
        ({"segments": []}, "'segments': expected at least 1"),
        ({"segments": "walls"}, "'segments': expected a list"),
        ({"start": [[0, 0]]}, "'start[0]': expected [x, y, theta]"),
        ({"units": "cm"}, "'units': only 'm'"),
        ({"goal": {"x": 1, "y": 2}}, "'goal': expected keys"),
        ({"goal": {"x": 1, "y": 2, "radius": 0}}, "'goal.radius': expected a positive radius"),
        ({"exits": [[1, 1, 0, 2]]}, "'exits[0]': expected xmin < xmax"),
        ({"name": ""}, "'name': expected a non-empty string"),
        ({"walls": []}, "unknown field(s) ['walls']"),
    ],
)
def test_bad_map_files_name_file_and_field(tmp_path, change, needle):
    data = dict(GOOD)
    for k, v in change.items():
        if v is None:
            data.pop(k)
        else:
            data[k] = v
    p = tmp_path / "bad.json"
    p.write_text(json.dumps(data))
    with pytest.raises(MapError) as err:
        load_map(p)
    assert needle in str(err.value)
    assert str(p) in str(err.value)


def test_unreadable_map_files(tmp_path):
    p = tmp_path / "broken.json"
    p.write_text('{"name": "x", "segments": [[0, 0, 1, 0]],')
    with pytest.raises(MapError, match=r"broken.json: not valid JSON \(line 1"):
        load_map(p)
    with pytest.raises(MapError, match="map file not found"):
        load_map(tmp_path / "missing.json")
    p.write_text("[1, 2]")
    with pytest.raises(MapError, match="expected a JSON object"):
        load_map(p)
    with pytest.raises(MapError, match="not a built-in map"):
        get_map("no_such_maze")
    with pytest.raises(MapError, match="random_maze:ROWSxCOLS"):
        get_map("random_maze:6by8")
    for bad in ("random_maze:4x4:1:wide", "random_maze:4x4:1:0.8:9", "random_mazes:4x4"):
        with pytest.raises(MapError, match=r"random_maze:ROWSxCOLS\[:SEED\[:CELL\]\]"):
            get_map(bad)
    with pytest.raises(MapError, match="cell must be a positive size"):
        get_map("random_maze:4x4:1:-0.5")


def test_random_maze_cell_size_by_name():
    """``random_maze:RxC:SEED:CELL``: the same maze scaled to CELL-metre cells, named apart."""
    wide, narrow = get_map("random_maze:4x4:101"), get_map("random_maze:4x4:101:0.8")
    assert np.allclose(narrow.segments, wide.segments * 0.8, atol=1e-6)
    assert wide.name == "random_maze_4x4_s101" and narrow.name == "random_maze_4x4_s101_c0.8"


def test_map_objects_are_validated_too():
    with pytest.raises(MapError, match="zero-length"):
        Map(name="x", segments=[[0, 0, 0, 0]], start=[[0, 0, 0]])
