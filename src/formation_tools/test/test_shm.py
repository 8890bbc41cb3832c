"""formation_tools.shm: a Fast DDS file no process maps goes, one mapped or just made stays."""

import mmap
import os
import time

import pytest

from formation_tools import shm

pytestmark = pytest.mark.unit


def _file(folder, name, age_s):
    path = folder / name
    path.write_bytes(b"\0" * 4096)
    then = time.time() - age_s
    os.utime(path, (then, then))
    return path


def test_only_old_fast_dds_files_are_removed_when_no_process_maps_any(tmp_path):
    stale = _file(tmp_path, "fastrtps_port91234", 120)
    stale_mutex = _file(tmp_path, "sem.fastrtps_port91234_mutex", 120)
    fresh = _file(tmp_path, "fastrtps_port91235", 1)
    other = _file(tmp_path, "not_fast_dds", 120)
    removed, left = shm.clean_stale(tmp_path, min_age_s=30)
    assert removed == sorted([stale.name, stale_mutex.name])
    assert left == 1 and fresh.exists() and other.exists()
    assert not stale.exists() and not stale_mutex.exists()


def test_nothing_is_removed_while_a_participant_maps_a_fast_dds_file(tmp_path):
    """A live participant opens a port's files again by name: one it does not map now may be its own."""
    stale = _file(tmp_path, "sem.fastrtps_port91234_mutex", 120)
    in_use = _file(tmp_path, "fastrtps_0123456789abcdef", 120)
    with open(in_use, "r+b") as f, mmap.mmap(f.fileno(), 4096) as _mapped:
        assert str(in_use) in shm.mapped_files()
        assert shm.clean_stale(tmp_path, min_age_s=30) == ([], 2)
    assert stale.exists() and in_use.exists()


def test_a_folder_that_is_not_there_removes_nothing(tmp_path):
    assert shm.clean_stale(tmp_path / "nowhere") == ([], 0)
