"""The reference-network store: round trips, spatial queries, bad files, read-only use, kills."""

from __future__ import annotations

import dataclasses
import math
import multiprocessing
import sqlite3
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import shapely

from vcrn.core.camera import StereoCamera
from vcrn.errors import InputError
from vcrn.network import (
    SCHEMA_VERSION,
    FilmingParameters,
    FrameFeatures,
    NetworkFileError,
    NetworkStore,
    ReferencePoint,
    Run,
)

from helpers.files import file_state
from helpers.network_store_writer import KILL_WRITER_FEATURES, kill_writer_point, sample_point

WRITER = Path(__file__).parent / "helpers" / "network_store_writer.py"


def assert_identical(a: object, b: object, where: str = "point") -> None:
    """Every field equal, arrays bit-exact with the same dtype and shape, recursively."""
    if dataclasses.is_dataclass(a) and not isinstance(a, type):
        assert type(a) is type(b), where
        for field in dataclasses.fields(a):
            assert_identical(getattr(a, field.name), getattr(b, field.name), f"{where}.{field.name}")
    elif isinstance(a, np.ndarray):
        assert isinstance(b, np.ndarray), where
        assert (a.dtype, a.shape) == (b.dtype, b.shape), where
        assert a.tobytes() == b.tobytes(), where
    else:
        assert type(a) is type(b) and a == b, f"{where}: {a!r} != {b!r}"


@pytest.fixture
def network(tmp_path: Path) -> tuple[Path, list[ReferencePoint]]:
    """A closed network with a survey run, a linked inspection run and three stored points."""
    path = tmp_path / "site.vcrn"
    with NetworkStore.create(path) as store:
        survey = store.add_run(Run(name="survey", kind="survey"))
        points = [
            sample_point(1, survey, stereo_pair=True),
            sample_point(2, survey, kind="PR2", rough=False),
            sample_point(3, survey, n_features=0),
        ]
        ids = [store.add_reference_point(p) for p in points]
    return path, [dataclasses.replace(p, id=i) for p, i in zip(points, ids, strict=True)]


def test_every_field_of_pr1_and_pr2_round_trips_bit_exact(network) -> None:
    path, stored = network
    with NetworkStore.open(path, readonly=True) as store:
        for point in stored:
            loaded = store.get_reference_point(point.id, with_stereo_pair=True)
            assert_identical(point, loaded, f"point {point.id}")
            assert not loaded.features.points_cam.flags.writeable
        without_pair = store.get_reference_point(stored[0].id)
        assert without_pair.stereo_pair is None
        assert_identical(dataclasses.replace(stored[0], stereo_pair=None), without_pair)
        assert stored[0].stereo_pair is not None
        assert [p.id for p in store.reference_points()] == [p.id for p in stored]
        assert store.reference_point_ids(kind="PR2") == [stored[1].id]
        assert store.object_ids() == [stored[1].object_id]
        assert set(store.cameras()) == {p.filming.camera for p in stored}


def make_offset(rng: np.random.Generator) -> np.ndarray:
    T = np.eye(4)
    T[:3, 3] = rng.uniform(1, 2, 3)
    return T


def test_runs_round_trip_and_take_their_link(tmp_path: Path) -> None:
    rng = np.random.default_rng(5)
    with NetworkStore.create(tmp_path / "n.vcrn") as store:
        survey = store.add_run(Run(name="survey", kind="survey"))
        linked = Run(name="near", kind="inspection", T_w1_w2=np.eye(4), link_method="start-pair")
        near = store.add_run(linked)
        far = store.add_run(Run(name="far", kind="inspection"))
        pr1 = store.add_reference_point(sample_point(7, survey))
        T_w1_w2 = sample_point(8, far).T_w1_pr
        store.update_run_link(far, T_w1_w2, "reference-point", position_index=42, point_id=pr1)
        expected = [
            Run(name="survey", kind="survey", id=survey),
            dataclasses.replace(linked, id=near),
            Run("far", "inspection", T_w1_w2, "reference-point", 42, pr1, id=far),
        ]
    with NetworkStore.open(tmp_path / "n.vcrn") as store:
        for run, loaded in zip(expected, store.runs(), strict=True):
            assert_identical(run, loaded, run.name)
        assert np.array_equal(store.get_run(survey).T_w1_w2, np.eye(4))
        with pytest.raises(ValueError, match="identity"):
            store.update_run_link(survey, make_offset(rng), "survey")
        with pytest.raises(KeyError):
            store.update_run_link(far, T_w1_w2, "reference-point", point_id=999)
        assert_identical(expected[2], store.get_run(far))


def test_refused_writes_leave_the_file_as_it_was(network) -> None:
    path, stored = network
    before = path.read_bytes()
    with NetworkStore.open(path) as store:
        with pytest.raises(ValueError, match="exists already"):
            store.add_run(Run(name="survey", kind="inspection"))
        with pytest.raises(ValueError, match="survey run already"):
            store.add_run(Run(name="second survey", kind="survey"))
        with pytest.raises(KeyError, match="no run 99"):
            store.add_reference_point(sample_point(4, 99))
        with pytest.raises(ValueError, match="has id"):
            store.add_reference_point(stored[0])
        with pytest.raises(KeyError, match="no reference point 99"):
            store.get_reference_point(99)
        assert store.reference_point_ids() == [p.id for p in stored]
    assert path.read_bytes() == before


def brute_force(positions: dict[int, np.ndarray | None], box: tuple[float, ...]) -> list[int]:
    lo, hi = np.array(box[::2]), np.array(box[1::2])
    return sorted(i for i, p in positions.items() if p is not None and np.all(lo <= p) and np.all(p <= hi))


def random_boxes(rng: np.random.Generator, coordinates: np.ndarray, n: int) -> list[tuple]:
    """Boxes of many sizes; some bounds sit exactly on, or one ulp beside, a stored coordinate."""
    boxes = []
    for _ in range(n):
        centre = rng.uniform(-60, 60, 3)
        half = rng.uniform(0.1, 40, 3)
        lo, hi = centre - half, centre + half
        if rng.random() < 0.5:
            p = coordinates[rng.integers(len(coordinates))]
            axis = rng.integers(3)
            edge = [p[axis], np.nextafter(p[axis], -math.inf), np.nextafter(p[axis], math.inf)]
            if rng.random() < 0.5:
                lo[axis] = edge[rng.integers(3)]
                hi[axis] = max(hi[axis], lo[axis])
            else:
                hi[axis] = edge[rng.integers(3)]
                lo[axis] = min(lo[axis], hi[axis])
        boxes.append(tuple(float(v) for pair in zip(lo, hi, strict=True) for v in pair))
    return boxes


@pytest.mark.slow
def test_box_queries_match_brute_force(tmp_path: Path) -> None:
    rng = np.random.default_rng(11)
    w1: dict[int, np.ndarray] = {}
    rough: dict[int, np.ndarray | None] = {}
    kinds: dict[int, str] = {}
    with NetworkStore.create(tmp_path / "n.vcrn") as store:
        run = store.add_run(Run(name="survey", kind="survey"))
        for seed in range(300):
            kind = "PR2" if seed % 3 == 0 else "PR1"
            point = sample_point(seed, run, kind=kind, n_features=1, rough=seed % 4 != 0)
            point_id = store.add_reference_point(point)
            w1[point_id], rough[point_id] = point.position_w1, point.rough_position
            kinds[point_id] = kind
        coordinates = np.array(list(w1.values()) + [r for r in rough.values() if r is not None])
        boxes = random_boxes(rng, coordinates, 400)
        hits = 0
        for box in boxes:
            expected_w1 = brute_force(w1, box)
            assert store.query_w1_box(*box) == expected_w1, box
            assert store.query_rough_box(*box) == brute_force(rough, box), box
            pr2 = [i for i in expected_w1 if kinds[i] == "PR2"]
            assert store.query_w1_box(*box, kind="PR2") == pr2, box
            hits += len(expected_w1)
        assert hits > 1000  # the boxes do find points, not only empty answers
        column = list(w1.values())[0]
        assert store.query_w1_box(column[0], column[0], column[1], column[1]) == brute_force(
            w1, (column[0], column[0], column[1], column[1], -math.inf, math.inf)
        )


@pytest.mark.parametrize("box", [(1.0, 0.0, 0.0, 1.0, 0.0, 1.0), (0.0, 1.0, math.nan, 1.0, 0.0, 1.0)])
def test_box_query_refuses_inverted_or_nan_bounds(network, box) -> None:
    path, _ = network
    with NetworkStore.open(path, readonly=True) as store, pytest.raises(ValueError, match="box"):
        store.query_w1_box(*box)


def set_pragma(path: Path, pragma: str, value: int) -> None:
    connection = sqlite3.connect(path)
    connection.execute(f"PRAGMA {pragma} = {value}")
    connection.commit()
    connection.close()


@pytest.mark.parametrize("readonly", [False, True])
@pytest.mark.parametrize(
    ("version", "message"),
    [(SCHEMA_VERSION + 1, "schema version 2 is newer"), (0, "schema version 0 is not supported")],
)
def test_other_schema_version_is_refused_untouched(network, readonly, version, message) -> None:
    path, _ = network
    set_pragma(path, "user_version", version)
    before = file_state(path.parent)
    with pytest.raises(NetworkFileError, match=message) as error:
        NetworkStore.open(path, readonly=readonly)
    assert str(path) in str(error.value) and "\n" not in str(error.value)
    assert isinstance(error.value, InputError)
    assert file_state(path.parent) == before


def test_sqlite_file_of_another_application_is_refused(tmp_path: Path) -> None:
    path = tmp_path / "other.db"
    connection = sqlite3.connect(path)
    connection.execute("CREATE TABLE t (x)")
    connection.commit()
    connection.close()
    before = path.read_bytes()
    with pytest.raises(NetworkFileError, match="not a vcrn network .an SQLite file of another"):
        NetworkStore.open(path)
    assert path.read_bytes() == before


@pytest.mark.parametrize(
    ("content", "message"),
    [
        (b"", "empty file"),
        (b"t x y z qx qy qz qw\n" * 40, "not a vcrn network"),
        (np.random.default_rng(3).integers(0, 256, 8192, dtype=np.uint8).tobytes(), "not a vcrn"),
    ],
)
def test_non_sqlite_file_is_refused(tmp_path: Path, content: bytes, message: str) -> None:
    path = tmp_path / "site.vcrn"
    path.write_bytes(content)
    with pytest.raises(NetworkFileError, match=message) as error:
        NetworkStore.open(path)
    assert str(path) in str(error.value)
    assert file_state(tmp_path) == {"site.vcrn": content}


def test_missing_file_and_existing_target_are_refused(tmp_path: Path, network) -> None:
    path, _ = network
    with pytest.raises(NetworkFileError, match="not found"):
        NetworkStore.open(tmp_path / "nowhere.vcrn")
    before = path.read_bytes()
    with pytest.raises(NetworkFileError, match="already exists"):
        NetworkStore.create(path)
    assert path.read_bytes() == before


@pytest.mark.parametrize("keep", [0.5, 0.1, 0.999])
def test_truncated_file_is_refused_untouched(network, keep: float) -> None:
    path, _ = network
    data = path.read_bytes()
    path.write_bytes(data[: int(len(data) * keep)])
    before = file_state(path.parent)
    with pytest.raises(NetworkFileError, match="truncated"):
        NetworkStore.open(path)
    assert file_state(path.parent) == before


def root_page(path: Path, table: str) -> tuple[int, int]:
    """(root page number, page size) of a table."""
    connection = sqlite3.connect(path)
    page = connection.execute("SELECT rootpage FROM sqlite_schema WHERE name = ?", (table,))
    result = page.fetchone()[0], connection.execute("PRAGMA page_size").fetchone()[0]
    connection.close()
    return result


@pytest.mark.parametrize("table", ["reference_points", "point_arrays", "w1_index_node"])
def test_corrupt_page_is_refused_untouched(network, table: str) -> None:
    path, _ = network
    page, page_size = root_page(path, table)
    data = bytearray(path.read_bytes())
    garbage = np.random.default_rng(page).integers(0, 256, page_size, dtype=np.uint8)
    data[(page - 1) * page_size : page * page_size] = garbage.tobytes()
    path.write_bytes(bytes(data))
    before = file_state(path.parent)
    with pytest.raises(NetworkFileError, match="corrupt network") as error:
        NetworkStore.open(path)
    assert str(path) in str(error.value) and "\n" not in str(error.value)
    assert file_state(path.parent) == before


@pytest.mark.parametrize(
    ("column", "value", "message"),
    [
        ("shape", "[999, 32]", "holds 3200 bytes"),
        ("dtype", "<f8", "holds 3200 bytes"),
        ("dtype", "|O", "unsupported dtype"),
        ("shape", "[[1]]", "malformed shape"),
    ],
)
def test_inconsistent_array_row_is_reported(network, column, value, message) -> None:
    path, stored = network
    connection = sqlite3.connect(path)
    connection.execute(
        f"UPDATE point_arrays SET {column} = ? WHERE point_id = ? AND name = 'descriptors'",
        (value, stored[0].id),
    )
    connection.commit()
    connection.close()
    with NetworkStore.open(path, readonly=True) as store:
        with pytest.raises(NetworkFileError, match=f"corrupt reference point {stored[0].id}"):
            store.get_reference_point(stored[0].id)
        with pytest.raises(NetworkFileError, match=message):
            store.get_reference_point(stored[0].id)
        assert_identical(stored[1], store.get_reference_point(stored[1].id))


def test_summaries_hold_what_the_full_points_hold(network) -> None:
    path, stored = network
    with NetworkStore.open(path, readonly=True) as store:
        summaries = store.point_summaries([p.id for p in reversed(stored)])
        assert [s.id for s in summaries] == sorted(p.id for p in stored)
        for summary, point in zip(summaries, sorted(stored, key=lambda p: p.id), strict=True):
            assert (summary.kind, summary.run_id, summary.position_index, summary.sigma_m) == (
                point.kind, point.run_id, point.position_index, point.sigma_m
            )  # fmt: skip
            assert_identical(point.filming.T_w1_plane, summary.T_w1_plane)
            assert_identical(point.rough_position, summary.rough_position)
            hull = point.filming.footprint_polygon().convex_hull  # float32 in the summary
            assert hull.symmetric_difference(shapely.Polygon(summary.footprint_hull)).area < 1e-5 * hull.area
        assert store.point_summaries([]) == []
        with pytest.raises(KeyError, match="no reference point"):
            store.point_summaries([stored[0].id, 999])


SET_PLANE = "UPDATE reference_points SET T_w1_plane = ? WHERE id = ?"


@pytest.mark.parametrize(
    ("sql", "value", "message"),
    [
        ("UPDATE point_arrays SET shape = ? WHERE point_id = ? AND name = 'footprint_xy'", "[1, 2]", "holds"),
        (SET_PLANE, (2 * np.eye(4)).tobytes(), "not a rigid"),
        (SET_PLANE, np.full((4, 4), np.nan).tobytes(), "not a rigid"),
    ],
)
def test_corrupt_summary_is_reported(network, sql: str, value: object, message: str) -> None:
    path, stored = network
    connection = sqlite3.connect(path)
    connection.execute(sql, (value, stored[1].id))
    connection.commit()
    connection.close()
    with NetworkStore.open(path, readonly=True) as store:
        with pytest.raises(NetworkFileError, match=f"corrupt reference point {stored[1].id}.*{message}"):
            store.point_summaries([stored[0].id, stored[1].id])
        assert store.point_summaries([stored[0].id])[0].id == stored[0].id


def test_readonly_open_reads_everything_and_changes_nothing(network) -> None:
    path, stored = network
    before = file_state(path.parent)
    mtime = path.stat().st_mtime_ns
    with NetworkStore.open(path, readonly=True) as store:
        assert len(list(store.reference_points())) == len(stored)
        assert store.query_w1_box(-math.inf, math.inf, -math.inf, math.inf) == [p.id for p in stored]
        with pytest.raises(NetworkFileError, match="read-only"):
            store.add_run(Run(name="near", kind="inspection"))
        with pytest.raises(NetworkFileError, match="read-only"):
            store.add_reference_point(sample_point(9, stored[0].run_id))
    assert file_state(path.parent) == before
    assert path.stat().st_mtime_ns == mtime


def run_killed_writer(path: Path, n: int, mode: str) -> None:
    result = subprocess.run(
        [sys.executable, str(WRITER), str(path), str(n), mode],
        capture_output=True,
        text=True,
        timeout=120,
    )
    assert result.returncode == -9, result.stderr  # SIGKILL, not a normal exit


def assert_exactly_n_complete_points(path: Path, n: int) -> None:
    """The store opens it (rolling back a killed transaction), it is intact, holds n points."""
    with NetworkStore.open(path) as store:  # verifies structure and both R*Trees
        run_id = store.runs()[0].id
        assert store.reference_point_ids() == list(range(1, n + 1))
        assert store.query_w1_box(*[-math.inf, math.inf] * 3) == list(range(1, n + 1))
        for seed, point in enumerate(store.reference_points()):
            expected = dataclasses.replace(kill_writer_point(seed, run_id), id=seed + 1)
            assert_identical(expected, point, f"point {seed + 1}")
            assert len(point.features) == KILL_WRITER_FEATURES
    connection = sqlite3.connect(path)
    assert connection.execute("PRAGMA integrity_check").fetchall() == [("ok",)]
    connection.close()


def test_killed_right_after_the_nth_point_leaves_n_points(tmp_path: Path) -> None:
    path = tmp_path / "site.vcrn"
    run_killed_writer(path, 6, "after-point")
    assert_exactly_n_complete_points(path, 6)


def test_killed_inside_the_next_point_rolls_back_to_n_points(tmp_path: Path) -> None:
    path = tmp_path / "site.vcrn"
    run_killed_writer(path, 6, "inside-next-point")
    journal = tmp_path / "site.vcrn-journal"
    assert journal.stat().st_size > 0  # killed mid-transaction: SQLite's rollback journal is hot
    with pytest.raises(NetworkFileError, match="killed writer left site.vcrn-journal"):
        NetworkStore.open(path, readonly=True)
    assert_exactly_n_complete_points(path, 6)
    assert not journal.exists()


def test_records_refuse_malformed_values() -> None:
    camera = StereoCamera.from_fov(640, 480, 70.0, 0.2)
    square = [[0, 0], [1, 0], [1, 1], [0, 1]]
    with pytest.raises(ValueError, match="differ in length"):
        FrameFeatures(np.zeros((3, 2)), np.zeros((2, 32), np.uint8), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="uint8"):
        FrameFeatures(np.zeros((3, 2)), np.zeros((3, 32)), np.zeros((3, 3)))
    with pytest.raises(ValueError, match="NaN"):
        FrameFeatures(np.zeros((1, 2)), np.zeros((1, 32), np.uint8), [[0, 0, np.nan]])
    with pytest.raises(ValueError, match="positive area"):
        FilmingParameters(camera, 2.0, np.eye(4), [[0, 0], [1, 1], [2, 2]])
    with pytest.raises(ValueError, match="orthonormal"):
        FilmingParameters(camera, 2.0, np.diag([2.0, 1, 1, 1]), square)
    point = sample_point(1, 1)
    with pytest.raises(ValueError, match="PR2 needs"):
        dataclasses.replace(point, kind="PR2")
    with pytest.raises(ValueError, match="PR1 has no"):
        dataclasses.replace(point, object_id="manifold", T_obj_pr=np.eye(4))
    with pytest.raises(ValueError, match="rough_position"):
        dataclasses.replace(point, rough_position=[1.0, 2.0])
    with pytest.raises(ValueError, match="'survey' link"):
        Run(name="near", kind="inspection", T_w1_w2=np.eye(4), link_method="survey")
    with pytest.raises(ValueError, match="link_point_id"):
        Run(name="far", kind="inspection", T_w1_w2=np.eye(4), link_method="reference-point")


def test_thinned_features_keep_whole_rows_spread_over_the_frame() -> None:
    rng = np.random.default_rng(3)
    n = 1900
    features = FrameFeatures(
        rng.uniform(0, 1200, (n, 2)).astype(np.float32),
        rng.integers(0, 256, (n, 32), dtype=np.uint8),
        rng.uniform(-2, 2, (n, 3)).astype(np.float32),
    )
    kept = features.thinned(1200)
    assert len(kept) == 1200
    rows = {tuple(k): i for i, k in enumerate(features.keypoints.tolist())}
    index = np.array([rows[tuple(k)] for k in kept.keypoints.tolist()])
    assert np.all(np.diff(index) > 0) and index[0] == 0 and index[-1] == n - 1  # in order, end to end
    np.testing.assert_array_equal(kept.descriptors, features.descriptors[index])
    np.testing.assert_array_equal(kept.points_cam, features.points_cam[index])
    assert features.thinned(n) is features


def _create(path: Path, barrier, results) -> None:
    barrier.wait()
    try:
        NetworkStore.create(path).close()
        results.put("created")
    except Exception as exc:  # the loser's error is the result
        results.put(str(exc))


def test_two_processes_creating_one_network_never_lose_the_winners_file(tmp_path):
    context = multiprocessing.get_context("fork")
    for attempt in range(25):
        path = tmp_path / f"net-{attempt}.sqlite"
        barrier, results = context.Barrier(2), context.Queue()
        workers = [context.Process(target=_create, args=(path, barrier, results)) for _ in range(2)]
        for w in workers:
            w.start()
        for w in workers:
            w.join(60)
        outcomes = sorted(results.get(timeout=5) for _ in workers)
        assert outcomes[0].endswith("already exists; refusing to overwrite a network"), outcomes
        assert outcomes[1] == "created", outcomes
        with NetworkStore.open(path) as store:  # the winner's file, whole
            assert store.runs() == []
        assert [p.name for p in tmp_path.iterdir() if p.name.startswith(f".net-{attempt}")] == []
