"""A user's data is never lost: output folders that would replace inputs are refused before any
work, a failed or stopped run leaves the network as it was, network creation is exclusive, and
every expected failure is one line."""

from __future__ import annotations

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

from vcrn.navigation.runner import run_mission
from vcrn.network.store import NetworkStore
from vcrn.sim.warped_texture import WarpedTextureConfig, WarpedTextureSequence, write_kitti_folder

from helpers.cli import run_vcrn as vcrn
from helpers.files import folder_state, network_copy, network_dump

STOP = Path(__file__).parent / "helpers" / "stop_at_point.py"
pytestmark = pytest.mark.slow  # real runs, and the refusals on their site: not the inner loop
FRAMES = 8
EXIT_BY_SIGNAL = {"KILL": -9, "TERM": 143, "INT": 130}


def mission(folder: Path, frames: int = FRAMES) -> Path:
    """A short down-looking KITTI-layout mission over the one gravel seabed all missions share."""
    config = WarpedTextureConfig(width=320, height=240, frames=frames, altitude=2.5, speed=1.5)
    return write_kitti_folder(WarpedTextureSequence(config), folder)


def stopped(signal: str, stop: str, args: list) -> subprocess.CompletedProcess:
    """``vcrn ARGS`` that sends itself SIGNAL at STOP (helpers/stop_at_point.py)."""
    command = [sys.executable, STOP, signal, stop, "--", *(str(a) for a in args)]
    return subprocess.run(command, capture_output=True, text=True, timeout=300)


def one_error_line(done: subprocess.CompletedProcess, *words: str) -> str:
    """Exit status 2 and one line on stderr, ``vcrn: error: ...`` with ``words`` in it."""
    assert done.returncode == 2, done.stderr
    lines = done.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("vcrn: error: "), done.stderr
    for word in words:
        assert word in lines[0], lines[0]
    return lines[0]


@pytest.fixture(scope="module")
def site(tmp_path_factory) -> dict[str, Path]:
    """A survey mission and network, an inspection mission; tests work on copies."""
    root = tmp_path_factory.mktemp("site")
    paths = {"survey": mission(root / "survey"), "inspection": mission(root / "near", 6)}
    paths["network"] = root / "net" / "site.sqlite"
    paths["network"].parent.mkdir()
    run_mission(paths["survey"], paths["network"], None, root / "res_survey", "survey")
    return paths


@pytest.fixture
def net(site, tmp_path) -> Path:
    """A copy of the surveyed network, alone in its folder."""
    return network_copy(site["network"], tmp_path / "net")


def test_a_result_folder_that_holds_the_network_is_refused(site, net):
    before = network_dump(net)
    done = vcrn("inspect", site["inspection"], "--network", net, "--out", net.parent, "--overwrite")
    one_error_line(done, str(net.parent), "would replace the input", str(net))
    assert network_dump(net) == before and [p.name for p in net.parent.iterdir()] == [net.name]


def test_a_survey_into_the_folder_of_its_network_is_refused(site, tmp_path):
    network = tmp_path / "R" / "net.sqlite"
    network.parent.mkdir()
    done = vcrn("survey", site["survey"], "--network", network, "--out", network.parent)
    one_error_line(done, "R", "would replace the input")
    assert list(network.parent.iterdir()) == []  # no network was created either


def test_an_output_inside_or_over_the_mission_is_refused(site, net, tmp_path):
    copy = shutil.copytree(site["inspection"], tmp_path / "m")
    before = folder_state(copy)
    for out in (copy, copy / "results"):
        done = vcrn("inspect", copy, "--network", net, "--out", out, "--overwrite")
        one_error_line(done, str(out), str(copy))
    assert folder_state(copy) == before


def test_an_experiment_into_its_own_simulation_is_refused_before_any_work(site, tmp_path):
    sim = tmp_path / "sim"
    for name in ("survey", "near"):
        shutil.copytree(site["survey" if name == "survey" else "inspection"], sim / name)
    before = folder_state(sim)
    one_error_line(vcrn("experiment", sim, "--out", sim, "--runs", "near"), "would replace the input")
    one_error_line(vcrn("experiment", sim, "--out", sim / "res", "--runs", "near"), "lies inside the input")
    assert folder_state(sim) == before


def test_overwrite_replaces_only_a_folder_vcrn_wrote(site, net, tmp_path):
    mine = tmp_path / "mine"
    mine.mkdir()
    (mine / "thesis.tex").write_text("years of work")
    done = vcrn("inspect", site["inspection"], "--network", net, "--out", mine, "--overwrite")
    one_error_line(done, "not a folder vcrn wrote")
    assert (mine / "thesis.tex").read_text() == "years of work"


@pytest.mark.parametrize(
    ("make", "words"),
    [
        (lambda tmp: (tmp / "a-file").write_text("x") and tmp / "a-file", "is not a folder"),
        (lambda tmp: (tmp / "a-file").write_text("x") and tmp / "a-file" / "res", "is a file, not a folder"),
    ],
)
def test_an_output_folder_that_cannot_be_one_is_refused_before_the_run(site, net, tmp_path, make, words):
    before = network_dump(net)
    out = make(tmp_path)
    one_error_line(vcrn("inspect", site["inspection"], "--network", net, "--out", out), words)
    assert network_dump(net) == before


def test_file_outputs_naming_a_folder_are_one_line(site, net, tmp_path):
    one_error_line(vcrn("odometry", site["survey"], "--out", tmp_path), str(tmp_path), "is a folder")
    one_error_line(vcrn("network", "plot", net, "--out", tmp_path), str(tmp_path), "is a folder")
    one_error_line(vcrn("odometry", site["survey"], "--out", tmp_path / "no" / "t.tum"), "does not exist")


def test_a_run_that_fails_half_way_leaves_the_network_as_it_was_and_can_run_again(site, net, tmp_path):
    broken = shutil.copytree(site["inspection"], tmp_path / "near")
    image = sorted((broken / "image_0").iterdir())[3]
    good = image.read_bytes()
    image.write_bytes(good[: len(good) // 3])  # truncated mid-run
    before = network_dump(net)
    out = tmp_path / "res"
    done = vcrn("inspect", broken, "--network", net, "--out", out)  # its progress bar, then the error
    assert done.returncode == 2 and done.stderr.count("vcrn: error: ") == 1, done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("vcrn: error: ") and image.name in done.stderr
    assert network_dump(net) == before and not out.exists()
    assert not list(tmp_path.glob(".res.partial-*"))
    image.write_bytes(good)
    done = vcrn("inspect", broken, "--network", net, "--out", out)
    assert done.returncode == 0, done.stderr
    assert (out / "summary.json").is_file()


STOPS = [
    ("survey", "KILL", "position:3"),
    ("survey", "KILL", "point:1"),
    ("survey", "KILL", "commit"),
    ("survey", "TERM", "position:3"),
    ("survey", "TERM", "point:1"),
    ("survey", "INT", "position:3"),
    ("inspect", "KILL", "position:2"),
    ("inspect", "KILL", "commit"),
    ("inspect", "TERM", "position:2"),
    ("inspect", "INT", "position:2"),
]


@pytest.mark.parametrize(("command", "signal", "stop"), STOPS)
def test_a_stopped_run_leaves_the_network_as_it_was_and_runs_again(site, tmp_path, command, signal, stop):
    network = tmp_path / "net" / "site.sqlite"
    network.parent.mkdir()
    if command == "survey":
        NetworkStore.create(network).close()
        target = site["survey"]
    else:
        shutil.copyfile(site["network"], network)
        target = site["inspection"]
    before = network_dump(network)
    out = tmp_path / "res"
    args = [*command.split(), target, "--network", network, "--out", out]
    done = stopped(signal, stop, args)
    assert done.returncode == EXIT_BY_SIGNAL[signal], done.stderr
    if signal != "KILL":
        assert done.stderr.strip().splitlines()[-1].startswith("vcrn: stopped"), done.stderr
        assert not list(tmp_path.glob(".res.partial-*"))  # its staging folder went too
    assert not out.exists()
    assert network_dump(network) == before
    again = vcrn(*args)
    assert again.returncode == 0, again.stderr
    assert (out / "summary.json").is_file()


def test_a_stopped_survey_that_created_the_network_leaves_no_network(site, tmp_path):
    """Stopped while creating the file, or during its run (which then removes what it created)."""
    for signal, stop in (("KILL", "create"), ("TERM", "position:2")):
        network, out = tmp_path / f"{signal}.sqlite", tmp_path / f"res-{signal}"
        args = ["survey", site["survey"], "--network", network, "--out", out]
        done = subprocess.run(
            [sys.executable, STOP, signal, stop, "--", *(str(a) for a in args)],
            capture_output=True,
            text=True,
        )
        assert done.returncode == EXIT_BY_SIGNAL[signal], done.stderr
        assert not network.exists() and not out.exists()
        assert vcrn(*args).returncode == 0


def test_an_empty_file_from_a_stopped_creation_is_named_as_such(site, tmp_path):
    network = tmp_path / "net.sqlite"
    network.write_bytes(b"")
    network.with_name(network.name + "-journal").write_bytes(b"\0" * 512)
    done = vcrn("survey", site["survey"], "--network", network, "--out", tmp_path / "res")
    one_error_line(done, str(network), "stopped", "delete")
    assert network.read_bytes() == b""


def test_remove_run_takes_a_run_and_its_points_out_in_one_go(site, net, tmp_path):
    before = network_dump(net)
    done = vcrn("inspect", site["inspection"], "--network", net, "--out", tmp_path / "res")
    assert done.returncode == 0, done.stderr
    one_error_line(vcrn("network", "remove-run", net, "near"), "--yes")
    one_error_line(vcrn("network", "remove-run", net, "survey", "--yes"), "remove them first")
    one_error_line(vcrn("network", "remove-run", net, "nope", "--yes"), "no run named 'nope'")
    removed = vcrn("network", "remove-run", net, "near", "--yes")
    assert removed.returncode == 0, removed.stderr
    assert network_dump(net) == before
    assert vcrn("inspect", site["inspection"], "--network", net, "--out", tmp_path / "res2").returncode == 0


def test_debug_shows_the_traceback_of_an_expected_error(site, net):
    done = vcrn("--debug", "inspect", site["inspection"], "--network", net, "--out", net.parent)
    assert done.returncode == 2
    assert "Traceback (most recent call last)" in done.stderr
    assert done.stderr.strip().splitlines()[-1].startswith("vcrn: error: ")


def test_a_place_that_cannot_be_written_is_refused_before_the_run(site, net, tmp_path, monkeypatch):
    """Tests run as root, whom permissions do not stop: the folder is made unwritable for vcrn's
    own check of it, the one a user without write access there meets."""
    locked = tmp_path / "locked"
    locked.mkdir()
    real_access = os.access
    monkeypatch.setattr(os, "access", lambda p, mode: Path(p) != locked and real_access(p, mode))
    before = network_dump(net)
    done = vcrn("inspect", site["inspection"], "--network", net, "--out", locked / "res")
    one_error_line(done, f"cannot write in {locked}")
    assert network_dump(net) == before and list(locked.iterdir()) == []
