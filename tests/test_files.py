"""Bounded, kind-checked reads of user files (elasticgl.io.files)."""

from __future__ import annotations

import os
import threading

import pytest

from elasticgl.errors import UserError
from elasticgl.face.landmarks import load_landmarks
from elasticgl.io import files
from elasticgl.io.images import read_image
from elasticgl.io.scene import load_scene
from elasticgl.io.timeline import load_timeline
from elasticgl.io.tomlfile import load_toml


@pytest.mark.parametrize("reader", [load_landmarks, load_timeline, load_scene, load_toml])
def test_a_device_is_refused_before_any_read(reader):
    with pytest.raises(UserError, match="not a regular file") as info:
        reader("/dev/zero")
    assert "\n" not in str(info.value)


def test_a_named_pipe_is_refused_without_blocking(tmp_path):
    fifo = tmp_path / "face.png"
    os.mkfifo(fifo)
    outcome: list[BaseException] = []

    def read() -> None:
        try:
            read_image(fifo)
        except BaseException as exc:  # the test asserts on it below
            outcome.append(exc)

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    reader.join(timeout=5)
    if reader.is_alive():  # unblock the reader so the test process can end
        with open(fifo, "wb"):
            pass
        pytest.fail("read_image blocked on a named pipe")
    assert isinstance(outcome[0], UserError) and "not a regular file" in str(outcome[0])


def test_a_scene_whose_image_is_a_pipe_fails_cleanly(tmp_path):
    os.mkfifo(tmp_path / "face.png")
    with pytest.raises(UserError, match="not a regular file"):
        read_image(tmp_path / "face.png")


def test_oversized_text_files_are_refused(tmp_path, monkeypatch):
    monkeypatch.setattr(files, "MAX_TEXT_BYTES", 100)
    path = tmp_path / "big.toml"
    path.write_text("# " + "x" * 200 + "\nversion = 1\n")
    with pytest.raises(UserError, match="too large"):
        files.read_text(path, what="scene file", limit=files.MAX_TEXT_BYTES)


def test_the_error_names_only_the_file_for_a_file_of_another_kind(tmp_path):
    with pytest.raises(UserError) as info:
        load_landmarks("/dev/null")
    assert str(info.value).startswith("null:")


@pytest.mark.parametrize("depth", [65, 3000])
def test_deep_toml_is_a_one_line_error(tmp_path, depth):
    path = tmp_path / "deep.toml"
    path.write_text("version = 1\nx = " + "[" * depth + "]" * depth + "\n")
    for reader in (load_toml, load_scene, load_timeline):
        with pytest.raises(UserError, match="nested more than 64"):
            reader(path)


def test_deep_json_landmarks_are_a_one_line_error(tmp_path):
    path = tmp_path / "deep.json"
    path.write_text('{"landmarks": ' + "[" * 100_000 + "]" * 100_000 + "}")
    with pytest.raises(UserError, match="nested more than 64"):
        load_landmarks(path)


def test_nesting_depth_counts_brackets():
    assert files.nesting_depth("a = [[1], {b = [2]}]") == 3
    assert files.nesting_depth("no brackets") == 0
