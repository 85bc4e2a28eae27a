"""Claims of SSP reading off the happy path: an archive that is not a regular
file, a duplicate, a zip bomb, a damaged member or garbage is an SSPError
naming the file (and the member), at once, with nothing extracted."""
import os
import struct
import threading
import zipfile

import pytest

from cosim.ssp import SSD_NAME, SSPError, load_ssp, validate_ssp

MiB = 1 << 20


def _archive(path, members, compression=zipfile.ZIP_DEFLATED):
    """A zip with ``members`` (name -> bytes), written as given (duplicates too)."""
    with zipfile.ZipFile(path, "w", compression) as zf:
        for name, data in members:
            zf.writestr(name, data)
    return path


def _ssp(path, *extra, compression=zipfile.ZIP_DEFLATED):
    """An archive whose .ssd is not SSP: reading it fails at the schema, after extraction."""
    return _archive(path, [(SSD_NAME, b"<not-an-ssd/>"), *extra], compression)


@pytest.fixture
def tmp(tmp_path, monkeypatch):
    """The folder the reader extracts under (to check that nothing is left)."""
    d = tmp_path / "tmp"
    d.mkdir()
    monkeypatch.setattr("tempfile.tempdir", str(d))
    return d


def _finishes_within(seconds, fn, unblock):
    """Call ``fn`` in a thread: (whether it returned within ``seconds``, the
    exception it raised).  ``unblock`` frees a thread still blocked after that."""
    out = {}

    def call():
        try:
            fn()
        except Exception as exc:  # noqa: BLE001 - the claim is about which one
            out["exc"] = exc

    t = threading.Thread(target=call, daemon=True)
    t.start()
    t.join(seconds)
    finished = not t.is_alive()
    if not finished:
        unblock()
        t.join(10)
    return finished, out.get("exc")


def _writer_closes(fifo):
    """Open the FIFO for writing and close it: a reader blocked in open() sees end of file."""
    def unblock():
        os.close(os.open(fifo, os.O_WRONLY | os.O_NONBLOCK))
    return unblock


@pytest.mark.parametrize("name, read", [("x.ssp", load_ssp), ("x.ssp", validate_ssp),
                                        ("x.ssd", load_ssp), ("x.ssd", validate_ssp)])
def test_fifo_is_refused_at_once_instead_of_blocking_for_ever(tmp_path, tmp, name, read):
    fifo = tmp_path / name
    os.mkfifo(fifo)
    finished, exc = _finishes_within(3.0, lambda: read(fifo), _writer_closes(fifo))
    assert finished, f"{read.__name__}({name}) blocked on the FIFO"
    assert isinstance(exc, SSPError) and "not a regular file" in str(exc)
    assert str(fifo) in str(exc)
    assert list(tmp.iterdir()) == []


def test_device_is_refused_as_archive_and_as_ssd(tmp_path, tmp):
    with pytest.raises(SSPError, match=r"^/dev/null is a character device, not a regular file"):
        load_ssp("/dev/null")
    zero = tmp_path / "zero.ssd"
    zero.symlink_to("/dev/zero")  # reading it would never end
    with pytest.raises(SSPError, match=r"zero.ssd is a FIFO, a device or a socket, not a "
                                       r"regular file"):
        load_ssp(zero)
    assert list(tmp.iterdir()) == []


@pytest.mark.parametrize("read", [load_ssp, validate_ssp])
def test_directory_named_ssp_is_refused(tmp_path, read):
    d = tmp_path / "x.ssp"
    d.mkdir()
    (d / SSD_NAME).write_text("<x/>")  # not read: a folder is not an archive
    with pytest.raises(SSPError, match=r"x.ssp is a directory, not a regular file"):
        read(d)


@pytest.mark.parametrize("read", [load_ssp, validate_ssp])
def test_duplicate_member_is_refused_naming_it(tmp_path, tmp, read):
    ssv = b'<ssv:ParameterSet xmlns:ssv="http://ssp-standard.org/SSP1/' \
          b'SystemStructureParameterValues" version="1.0" name="p"/>'
    with pytest.warns(UserWarning, match="Duplicate name"):  # zipfile writes it all the same
        bad = _ssp(tmp_path / "dup.ssp", ("resources/parameters.ssv", ssv),
                   ("resources/parameters.ssv", ssv.replace(b'"p"', b'"q"')))
    with pytest.raises(SSPError, match=r"dup.ssp: member 'resources/parameters.ssv' occurs "
                                       r"twice in the SSP archive"):
        read(bad)
    assert list(tmp.iterdir()) == []


def test_zip_bomb_is_refused_before_anything_is_written_and_the_ratio_can_be_raised(
        tmp_path, tmp, monkeypatch):
    bomb = _ssp(tmp_path / "bomb.ssp", ("resources/zeros.bin", bytes(8 * MiB)))
    info = zipfile.ZipFile(bomb).getinfo("resources/zeros.bin")
    ratio = info.file_size / info.compress_size
    assert ratio > 500  # 8 MiB of zeros deflate about a thousand times
    with pytest.raises(SSPError) as err:
        load_ssp(bomb)
    msg = str(err.value)
    assert "bomb.ssp: member 'resources/zeros.bin' expands" in msg
    assert "over the compression ratio limit of 200" in msg
    assert "AUV_MAX_EXTRACT_RATIO=" in msg  # how to raise it
    assert list(tmp.iterdir()) == []
    monkeypatch.setenv("AUV_MAX_EXTRACT_RATIO", str(int(2 * ratio)))
    with pytest.raises(SSPError, match=r"SystemStructure.ssd: not valid against the SSP 1.0"):
        load_ssp(bomb)  # extracted: the next check is the schema
    assert list(tmp.iterdir()) == []


def test_total_size_over_the_limit_is_refused_with_the_limit_and_how_to_raise_it(
        tmp_path, tmp, monkeypatch):
    big = _ssp(tmp_path / "big.ssp", ("resources/a.bin", os.urandom(600_000)),
               ("resources/b.bin", os.urandom(600_000)), compression=zipfile.ZIP_STORED)
    monkeypatch.setenv("AUV_MAX_EXTRACT_BYTES", "1000000")
    with pytest.raises(SSPError) as err:
        load_ssp(big)
    total = 1_200_000 + len(b"<not-an-ssd/>")
    assert f"big.ssp: extracting the SSP archive would write {total} bytes, over the limit of " \
           f"1000000 bytes" in str(err.value)
    assert "AUV_MAX_EXTRACT_BYTES=" in str(err.value)
    assert list(tmp.iterdir()) == []
    monkeypatch.setenv("AUV_MAX_EXTRACT_BYTES", "2000000")
    with pytest.raises(SSPError, match=r"SystemStructure.ssd: not valid against the SSP 1.0"):
        load_ssp(big)
    monkeypatch.setenv("AUV_MAX_EXTRACT_BYTES", "lots")
    with pytest.raises(SSPError, match=r"AUV_MAX_EXTRACT_BYTES='lots' is not a positive integer"):
        load_ssp(big)


def _patch_central_size(path, name, size):
    """Make the central directory declare ``size`` uncompressed bytes for ``name``."""
    data = bytearray(path.read_bytes())
    at = data.find(b"PK\x01\x02")
    while data[at + 46:at + 46 + len(name)] != name.encode():
        at = data.find(b"PK\x01\x02", at + 4)
    data[at + 24:at + 28] = struct.pack("<I", size)
    path.write_bytes(bytes(data))


@pytest.mark.parametrize("damage", ["bad-crc", "size-lie"])
def test_damaged_member_is_an_error_naming_it_and_nothing_is_kept(tmp_path, damage):
    path = tmp_path / f"{damage}.ssp"
    if damage == "bad-crc":
        payload = b"0123456789" * 1000
        _ssp(path, ("resources/data.bin", payload), compression=zipfile.ZIP_STORED)
        data = path.read_bytes()
        at = data.index(payload) + 5000
        path.write_bytes(data[:at] + b"X" + data[at + 1:])
    else:  # a bomb that declares 1000 bytes: the limits pass, extraction stops at 1000
        _ssp(path, ("resources/data.bin", bytes(64 * MiB)))
        _patch_central_size(path, "resources/data.bin", 1000)
    dest = tmp_path / "out"
    dest.mkdir()
    (dest / "mine.txt").write_text("kept")  # the user's own file in the folder
    with pytest.raises(SSPError, match=rf"{damage}.ssp: member 'resources/data.bin' is damaged "
                                       r"\(BadZipFile: Bad CRC-32"):
        load_ssp(path, extract_to=dest)
    assert sorted(p.name for p in dest.rglob("*")) == ["mine.txt"]


def test_garbage_bytes_as_ssp_give_an_error_line_naming_the_file(tmp_path, capsys):
    from cosim.cli.ssp import main

    junk = tmp_path / "junk.ssp"
    junk.write_bytes(bytes(range(256)) * 40)
    for command in ("validate", "run"):
        assert main([command, str(junk)]) == 2
        err = capsys.readouterr().err
        assert err.startswith(f"error: {junk}") and "not a readable SSP archive" in err
        assert "Traceback" not in err
