"""The one atomic-replace helper every writer uses: all or nothing, readable modes, clear errors."""
import os

import pytest

from difface_usd.atomic import replacing, write_bytes, write_text
from difface_usd.errors import OutputError


def _umask() -> int:
    mask = os.umask(0)
    os.umask(mask)
    return mask


def test_new_file_gets_the_umask_mode_and_no_temporary_is_left(tmp_path):
    dest = write_text(tmp_path / "a.json", "{}\n")
    assert dest.read_text() == "{}\n"
    assert dest.stat().st_mode & 0o777 == 0o666 & ~_umask()
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.json"]


def test_existing_file_keeps_its_mode_and_is_replaced_whole(tmp_path):
    dest = tmp_path / "layer.usda"
    dest.write_text("old")
    dest.chmod(0o640)
    write_bytes(dest, b"new")
    assert dest.read_bytes() == b"new" and dest.stat().st_mode & 0o777 == 0o640


def test_temporary_keeps_the_suffix_and_sits_beside_the_target(tmp_path):
    with replacing(tmp_path / "frame.0001.exr") as tmp:
        assert tmp.parent == tmp_path and tmp.suffix == ".exr" and tmp.name.startswith(".frame.0001.")
        assert tmp.exists() and tmp.stat().st_size == 0      # created exclusively, empty
        tmp.write_bytes(b"x")
    assert (tmp_path / "frame.0001.exr").read_bytes() == b"x"


def test_a_failing_writer_leaves_the_old_file_and_nothing_else(tmp_path):
    dest = tmp_path / "result.usda"
    dest.write_text("published")
    with pytest.raises(RuntimeError, match="boom"):
        with replacing(dest) as tmp:
            tmp.write_text("half")
            raise RuntimeError("boom")
    assert dest.read_text() == "published"
    assert [p.name for p in tmp_path.iterdir()] == ["result.usda"]


def test_missing_folder_is_named_unless_parents_are_made(tmp_path):
    with pytest.raises(OutputError, match="folder .*nope does not exist"):
        write_text(tmp_path / "nope" / "x.txt", "x")
    assert write_text(tmp_path / "made" / "x.txt", "x", make_parents=True).read_text() == "x"


@pytest.mark.skipif(os.geteuid() == 0, reason="root writes into read-only folders")
def test_unwritable_folder_is_one_clear_error(tmp_path):
    ro = tmp_path / "ro"
    ro.mkdir()
    ro.chmod(0o555)
    try:
        with pytest.raises(OutputError, match="x.txt: cannot write"):
            write_text(ro / "x.txt", "x")
    finally:
        ro.chmod(0o755)
