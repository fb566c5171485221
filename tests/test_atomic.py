"""The one atomic writer (`jaxinterp.inputs._atomic`): a file appears complete or not at all, and
a failed write leaves the old file and no temporary file."""

import pathlib

import pytest

from jaxinterp.inputs._atomic import atomic_path, is_temp_of, write_atomically


def test_text_and_bytes_are_written_whole_and_replace_the_old_file(tmp_path):
    path = tmp_path / "a.json"
    write_atomically(path, "old\n")
    write_atomically(path, "caf\u00e9\r\nnew\n")
    assert path.read_bytes() == "caf\u00e9\r\nnew\n".encode()  # UTF-8, no newline translation
    write_atomically(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    assert [p.name for p in tmp_path.iterdir()] == ["a.json"]


def test_a_failed_writer_leaves_the_old_file_and_no_temporary_file(tmp_path):
    path = tmp_path / "fig.png"
    path.write_bytes(b"old")
    seen: list[pathlib.Path] = []
    with pytest.raises(KeyboardInterrupt):
        with atomic_path(path) as tmp:
            seen.append(tmp)
            tmp.write_bytes(b"half")
            raise KeyboardInterrupt
    assert path.read_bytes() == b"old"
    assert [p.name for p in tmp_path.iterdir()] == ["fig.png"]
    # the temporary file was next to the target, named by the one scheme
    assert seen[0].parent == tmp_path and is_temp_of(seen[0].name, "fig.png")


def test_a_writer_by_name_replaces_the_file_on_success(tmp_path):
    path = tmp_path / "anim.gif"
    with atomic_path(path) as tmp:
        assert tmp.exists() and tmp != path  # reserved exclusively before the writer opens it
        tmp.write_bytes(b"GIF89a")
    assert path.read_bytes() == b"GIF89a"
    assert [p.name for p in tmp_path.iterdir()] == ["anim.gif"]


def test_the_temporary_names_are_one_pattern():
    assert is_temp_of(".report.json.0123456789ab.tmp", "report.json")
    assert not is_temp_of(".report.json.0123456789.tmp", "report.json")  # 10 digits
    assert not is_temp_of(".report.json.0123456789AB.tmp", "report.json")  # upper case
    assert not is_temp_of(".other.json.0123456789ab.tmp", "report.json")
    assert not is_temp_of(".frame_000.0123abcd.tmp.obj", "frame_000.obj")
