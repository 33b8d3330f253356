"""Issue 7: no half-written results.  ``atomic_write`` writes a temporary file in the same folder and
renames it into place; an interrupted write leaves the old file intact and no temporary file behind."""

import hashlib
import json
import os
import stat

import numpy as np
import pytest

import petlab
import petlab.io as pio
from petlab.io import atomic_write, write_bytes_atomic, write_run


class Interrupted(Exception):
    pass


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_a_successful_write_replaces_the_file(tmp_path):
    f = tmp_path / "out.txt"
    f.write_text("old\n")
    write_bytes_atomic(f, b"new\n")
    assert f.read_bytes() == b"new\n" and _leftovers(tmp_path) == []


def test_an_exception_inside_the_block_keeps_the_old_file(tmp_path):
    f = tmp_path / "out.txt"
    f.write_text("old complete contents\n")
    with pytest.raises(Interrupted):
        with atomic_write(f, "w") as fh:
            fh.write("new but only ha")
            fh.flush()
            # the partial bytes live in a temporary file in the same folder, not in out.txt
            (tmp,) = _leftovers(tmp_path)
            assert (tmp_path / tmp).read_text() == "new but only ha"
            raise Interrupted
    assert f.read_text() == "old complete contents\n"
    assert _leftovers(tmp_path) == []


def test_keyboard_interrupt_keeps_the_old_file(tmp_path):
    f = tmp_path / "out.bin"
    f.write_bytes(b"old")
    with pytest.raises(KeyboardInterrupt):
        with atomic_write(f) as fh:
            fh.write(b"xx")
            raise KeyboardInterrupt
    assert f.read_bytes() == b"old" and _leftovers(tmp_path) == []


def test_a_failing_rename_keeps_the_old_file(tmp_path, monkeypatch):
    f = tmp_path / "out.txt"
    f.write_text("old\n")

    def broken_replace(src, dst):
        raise OSError(28, "No space left on device")

    monkeypatch.setattr(os, "replace", broken_replace)
    with pytest.raises(OSError, match="No space left"):
        write_bytes_atomic(f, b"new\n")
    monkeypatch.undo()
    assert f.read_text() == "old\n" and _leftovers(tmp_path) == []


def test_a_failed_first_write_creates_no_file(tmp_path):
    f = tmp_path / "sub" / "new.txt"
    with pytest.raises(Interrupted):
        with atomic_write(f, "w") as fh:
            fh.write("half")
            raise Interrupted
    assert not f.exists() and _leftovers(tmp_path / "sub") == []


def test_written_file_has_the_usual_permissions(tmp_path):
    f = tmp_path / "perm.txt"
    write_bytes_atomic(f, b"x")
    umask = os.umask(0)
    os.umask(umask)
    assert stat.S_IMODE(f.stat().st_mode) == 0o666 & ~umask


@pytest.fixture(scope="module")
def short_run():
    cfg = petlab.load_paper_example()
    return petlab.run_config(cfg, horizon=0.5), petlab.run_config(cfg, horizon=0.5, seed=1)


def test_write_run_interrupted_while_rendering_leaves_the_previous_run(tmp_path, short_run, monkeypatch):
    first, second = short_run
    write_run(first, tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}

    def broken_npz(**arrays):
        raise Interrupted("killed while rendering states.npz")

    monkeypatch.setattr(pio, "_npz_bytes", broken_npz)
    with pytest.raises(Interrupted):
        write_run(second, tmp_path)
    after = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert after == before  # nothing was touched, not even meta.json or events.csv


def test_write_run_interrupted_while_writing_leaves_whole_files_and_a_detectable_mismatch(
        tmp_path, short_run, monkeypatch):
    first, second = short_run
    write_run(first, tmp_path)
    old_meta = (tmp_path / "meta.json").read_bytes()
    real = pio.write_bytes_atomic
    calls = []

    def dies_on_states(path, data):
        calls.append(path.name)
        if path.name == "states.npz":
            with atomic_write(path) as fh:
                fh.write(data[: len(data) // 2])
                raise Interrupted("killed half-way through states.npz")
        real(path, data)

    monkeypatch.setattr(pio, "write_bytes_atomic", dies_on_states)
    with pytest.raises(Interrupted):
        write_run(second, tmp_path)
    assert calls == ["events.csv", "states.npz"]  # meta.json is written last, so it was never reached
    assert (tmp_path / "meta.json").read_bytes() == old_meta
    assert _leftovers(tmp_path) == []
    with np.load(tmp_path / "states.npz") as z:  # the old states file is whole and readable
        np.testing.assert_array_equal(z["x"], first.x)
    # events.csv is new but meta.json is old: its SHA-256 record shows the mismatch
    meta = json.loads(old_meta)
    digest = hashlib.sha256((tmp_path / "events.csv").read_bytes()).hexdigest()
    assert digest != meta["files"]["events.csv"]
    assert hashlib.sha256((tmp_path / "states.npz").read_bytes()).hexdigest() == meta["files"]["states.npz"]


def test_meta_records_the_hashes_of_the_data_files(tmp_path, short_run):
    meta = write_run(short_run[0], tmp_path)
    for name in ("events.csv", "states.npz"):
        assert meta["files"][name] == hashlib.sha256((tmp_path / name).read_bytes()).hexdigest()
