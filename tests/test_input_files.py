"""The rules every reader and writer shares (format/files.py, format/atomic.py): regular
files only, bounded reads, no output over an input, and a failed write that names its
file and leaves the old one as it was."""

import errno
import os
import stat

import pytest

from artprt.format import atomic
from artprt.format.atomic import atomic_file, write_atomic
from artprt.format.files import TooLarge, WriteError, check_writable, inputs_guarded, read_regular


def special_files(tmp_path):
    """Things a path can name that are not regular files: a FIFO (reading blocks
    forever), a symlink to a never-ending device, a folder; and a device node of our own
    where the process may make one."""
    os.mkfifo(tmp_path / "fifo")
    (tmp_path / "zero").symlink_to("/dev/zero")
    (tmp_path / "folder").mkdir()
    found = [tmp_path / "fifo", tmp_path / "zero", tmp_path / "folder"]
    try:
        os.mknod(tmp_path / "null", stat.S_IFCHR | 0o666, os.makedev(1, 3))
        found.append(tmp_path / "null")
    except (PermissionError, AttributeError):
        pass
    return found


def test_only_regular_files_are_read(tmp_path):
    for path in special_files(tmp_path):
        with pytest.raises(OSError) as refused:
            read_regular(path)
        assert refused.value.errno == errno.EINVAL and "not a regular file" in refused.value.strerror


def test_reads_are_bounded_and_whole_reads_refuse_longer_files(tmp_path):
    path = tmp_path / "data"
    path.write_bytes(bytes(range(100)))
    assert read_regular(path, 10) == bytes(range(10))
    assert read_regular(path, 10**12) == bytes(range(100))  # asks for no more than the file holds
    with pytest.raises(TooLarge, match="holds 100 bytes, more than the 99"):
        read_regular(path, 99, whole=True)


def test_no_write_replaces_a_file_read_by_any_name(tmp_path):
    source = tmp_path / "texture.png"
    source.write_bytes(b"pixels")
    (tmp_path / "link.png").symlink_to(source)
    os.link(source, tmp_path / "hard.png")
    with inputs_guarded():
        read_regular(tmp_path / "link.png")
        for name in ("texture.png", "link.png", "hard.png"):
            with pytest.raises(WriteError, match=rf"{name}: is an input of this command"):
                write_atomic(tmp_path / name, b"over")
        write_atomic(tmp_path / "other.png", b"fine")
    assert source.read_bytes() == b"pixels"
    write_atomic(tmp_path / "hard.png", b"after the command, a file like any other")
    assert (tmp_path / "hard.png").read_bytes() == b"after the command, a file like any other"
    assert not [p for p in tmp_path.iterdir() if p.name.startswith(".")]


def test_a_file_read_while_a_write_is_under_way_is_still_kept(tmp_path):
    source = tmp_path / "late.bin"
    source.write_bytes(b"read later")
    with inputs_guarded():
        with pytest.raises(WriteError, match="is an input"):
            with atomic_file(source) as handle:
                handle.write(b"x")
                read_regular(source)  # what a renderer reads while frames are written
    assert source.read_bytes() == b"read later" and sorted(tmp_path.iterdir()) == [source]


def test_special_files_are_never_replaced(tmp_path):
    for path in special_files(tmp_path):
        kind = os.lstat(path).st_mode
        with pytest.raises(WriteError, match="is not a regular file"):
            write_atomic(path, b"x")
        assert os.lstat(path).st_mode == kind
    check_writable(tmp_path / "absent")  # a new file is fine


class FullDisk:
    """A file handle on a disk with no room left."""

    def __init__(self, path, mode):
        self.handle = open(path, mode)

    def write(self, data):
        raise OSError(errno.ENOSPC, os.strerror(errno.ENOSPC))

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.handle.close()


def test_a_full_disk_names_the_file_and_keeps_the_old_one(tmp_path, monkeypatch):
    target = tmp_path / "asset.prt"
    target.write_bytes(b"old")
    monkeypatch.setattr(atomic, "open", FullDisk, raising=False)
    with pytest.raises(WriteError) as failed:
        write_atomic(target, b"new bytes")
    assert str(failed.value) == f"{target}: cannot write file: No space left on device"
    assert failed.value.errno == errno.ENOSPC
    assert target.read_bytes() == b"old" and sorted(tmp_path.iterdir()) == [target]
