"""cosim.files: atomic output writing, links never written through, output folder checks."""

from __future__ import annotations

import os
import stat
import subprocess
import sys
import textwrap
import time

import pytest

from cosim.files import (AtomicFile, OutputError, atomic_path, atomic_write, check_output_dir,
                         remove_temporaries)


def _leftovers(folder):
    return sorted(p.name for p in folder.iterdir() if p.name.endswith(".tmp"))


def test_atomic_write_writes_bytes_and_text_with_ordinary_permissions(tmp_path):
    umask = os.umask(0o022)
    os.umask(umask)
    path = atomic_write(tmp_path / "a" / "b.json", '{"x": 1}\n')
    assert path.read_text() == '{"x": 1}\n'
    assert stat.S_IMODE(path.stat().st_mode) == 0o666 & ~umask
    atomic_write(path, b"\x00\x01")
    assert path.read_bytes() == b"\x00\x01"
    atomic_write(path, lambda f: f.write(b"by a function"))
    assert path.read_bytes() == b"by a function"
    assert _leftovers(path.parent) == []


def test_a_failing_writer_leaves_the_previous_file_and_no_temporary(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("old complete file\n")
    with pytest.raises(RuntimeError, match="half way"):
        with AtomicFile(path) as out:
            out.write("new, cut ")
            raise RuntimeError("half way")
    assert path.read_text() == "old complete file\n"
    with pytest.raises(RuntimeError):
        with atomic_path(path) as tmp:
            tmp.write_text("partial")
            raise RuntimeError("writer failed")
    assert path.read_text() == "old complete file\n"
    assert _leftovers(tmp_path) == []


def test_the_new_file_appears_only_on_commit(tmp_path):
    path = tmp_path / "results.csv"
    path.write_text("old\n")
    out = AtomicFile(path)
    out.write("new\n")
    out.flush()
    assert path.read_text() == "old\n"  # a reader (or a kill now) sees the old file
    assert len(_leftovers(tmp_path)) == 1
    assert out.commit() == path
    assert path.read_text() == "new\n"
    assert _leftovers(tmp_path) == []


def test_a_link_at_the_final_name_is_replaced_not_written_through(tmp_path):
    outside = tmp_path / "outside.txt"
    outside.write_text("precious")
    out = tmp_path / "out"
    out.mkdir()
    for name, write in (("summary.json", lambda p: atomic_write(p, "{}\n")),
                        ("errors.png", None), ("results.csv", None)):
        link = out / name
        link.symlink_to(outside)
        if write is not None:
            write(link)
        elif name == "errors.png":
            with atomic_path(link) as tmp:
                tmp.write_bytes(b"png")
        else:
            with AtomicFile(link) as f:
                f.write("time\n")
        assert not link.is_symlink() and link.is_file()
    assert outside.read_text() == "precious"
    assert (out / "summary.json").read_text() == "{}\n"
    assert (out / "errors.png").read_bytes() == b"png"


def test_a_dangling_link_and_a_link_to_a_folder_are_replaced(tmp_path):
    target_dir = tmp_path / "elsewhere"
    target_dir.mkdir()
    (tmp_path / "dangling").symlink_to(tmp_path / "missing" / "x")
    (tmp_path / "to_dir").symlink_to(target_dir)
    atomic_write(tmp_path / "dangling", "a")
    atomic_write(tmp_path / "to_dir", "b")
    assert (tmp_path / "dangling").read_text() == "a"
    assert (tmp_path / "to_dir").read_text() == "b"
    assert not (tmp_path / "missing").exists() and list(target_dir.iterdir()) == []


def test_a_folder_at_the_final_name_is_refused(tmp_path):
    (tmp_path / "results.csv").mkdir()
    with pytest.raises(OutputError, match=r"results\.csv: it is a folder, expected a file"):
        atomic_write(tmp_path / "results.csv", "x")


def test_a_file_in_the_way_of_the_folder_is_named(tmp_path):
    (tmp_path / "blocker").write_text("")
    with pytest.raises(OutputError, match=r"blocker is a file, expected a folder"):
        atomic_write(tmp_path / "blocker" / "sub" / "x.csv", "x")


def test_a_full_disk_keeps_the_previous_file_and_says_so(tmp_path):
    """RLIMIT_FSIZE makes writes beyond 64 kB fail (EFBIG) as a full disk does (ENOSPC)."""
    path = tmp_path / "results.csv"
    path.write_text("old complete file\n")
    script = textwrap.dedent(f"""
        import resource, signal, sys
        from cosim.files import AtomicFile, OutputError
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (65536, resource.RLIM_INFINITY))
        try:
            with AtomicFile({str(path)!r}) as out:
                for _ in range(1000):
                    out.write("1.0,2.0,3.0,4.0\\n" * 100)
        except OutputError as e:
            print(e)
            sys.exit(3)
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 3, proc.stderr
    assert f"cannot write {path}: file too large (the previous file, if any, is kept)" in proc.stdout
    assert path.read_text() == "old complete file\n"
    assert _leftovers(tmp_path) == []


def test_check_output_dir_makes_a_missing_folder(tmp_path):
    folder = tmp_path / "a" / "b"
    assert check_output_dir(folder) == folder
    assert folder.is_dir() and list(folder.iterdir()) == []


def test_check_output_dir_accepts_a_link_to_a_folder(tmp_path):
    (tmp_path / "real").mkdir()
    (tmp_path / "link").symlink_to(tmp_path / "real")
    check_output_dir(tmp_path / "link")


def test_check_output_dir_refuses_a_file_in_one_line(tmp_path):
    target = tmp_path / "hostname"
    target.write_text("box\n")
    with pytest.raises(OutputError) as info:
        check_output_dir(target)
    message = str(info.value)
    assert message == f"--out {target}: is an existing file, expected a folder (or a path where one can be made)"
    assert "\n" not in message and "Errno" not in message
    assert target.read_text() == "box\n"


def test_check_output_dir_names_the_file_in_the_way(tmp_path):
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match=r"--out .*/f/sub: cannot make the folder: .*/f is a file"):
        check_output_dir(tmp_path / "f" / "sub")


@pytest.mark.skipif(os.geteuid() == 0, reason="root may write into any folder")
def test_check_output_dir_refuses_an_unwritable_folder(tmp_path):
    folder = tmp_path / "ro"
    folder.mkdir()
    folder.chmod(0o500)
    try:
        with pytest.raises(OutputError, match=r"the folder is not writable \(permission denied\)"):
            check_output_dir(folder)
    finally:
        folder.chmod(0o700)


def test_check_output_dir_refuses_a_folder_no_file_can_be_made_in():
    """/proc/sys takes no new files from anyone, root included."""
    with pytest.raises(OutputError, match=r"^--out /proc/sys: the folder is not writable \("):
        check_output_dir("/proc/sys")
    with pytest.raises(OutputError, match=r"^--out /proc/sys/auv-cosim-out: cannot make the folder \("):
        check_output_dir("/proc/sys/auv-cosim-out")


def test_remove_temporaries_by_age_and_size(tmp_path):
    old_empty = tmp_path / ".a.parquet.1234.tmp"
    old_full = tmp_path / ".b.parquet.5678.tmp"
    fresh = tmp_path / ".c.parquet.9abc.tmp"
    kept = tmp_path / "d.parquet"
    visible_tmp = tmp_path / "e.tmp"  # not one of ours
    for path in (old_empty, fresh, kept, visible_tmp):
        path.write_bytes(b"")
    old_full.write_bytes(b"data")
    past = time.time() - 3600
    for path in (old_empty, old_full):
        os.utime(path, (past, past))
    assert remove_temporaries(tmp_path, older_than_s=60, empty_only=True) == [old_empty]
    assert sorted(p.name for p in remove_temporaries(tmp_path, older_than_s=60)) == [old_full.name]
    assert fresh.exists() and kept.exists() and visible_tmp.exists()
    assert remove_temporaries(tmp_path / "missing") == []


def test_check_output_dir_can_check_without_making_anything(tmp_path):
    assert check_output_dir(tmp_path / "a" / "b", create=False) == tmp_path / "a" / "b"
    assert not (tmp_path / "a").exists() and list(tmp_path.iterdir()) == []
    (tmp_path / "f").write_text("")
    with pytest.raises(OutputError, match=r"--out .*/f/sub: cannot make the folder: .*/f is a file"):
        check_output_dir(tmp_path / "f" / "sub", create=False)
    with pytest.raises(OutputError, match=r"--out .*/f: is an existing file"):
        check_output_dir(tmp_path / "f", create=False)
    with pytest.raises(OutputError, match=r"^--out /proc/sys/x/y: cannot make the folder in /proc/sys \("):
        check_output_dir("/proc/sys/x/y", create=False)


# ----------------------------------------------------------------------------- one writer per folder

HOLD = textwrap.dedent("""
    import sys, time
    from cosim.files import FolderLock
    lock = FolderLock(sys.argv[1], "run")
    print("held", flush=True)
    time.sleep(float(sys.argv[2]))
""")


def _holder(folder, seconds=30.0):
    proc = subprocess.Popen([sys.executable, "-c", HOLD, str(folder), str(seconds)], stdout=subprocess.PIPE,
                            text=True)
    assert proc.stdout.readline() == "held\n"
    return proc


def test_a_folder_locked_by_another_process_is_refused_naming_it_and_its_holder(tmp_path):
    from cosim.files import LOCK_FILE, FolderLock

    folder = tmp_path / "out"
    proc = _holder(folder)
    try:
        with pytest.raises(OutputError) as error:
            FolderLock(folder, "sweep")
        assert str(error.value) == (f"--out {folder}: another auv-cosim run (pid {proc.pid}) is writing this "
                                    f"folder (it holds {folder / LOCK_FILE}); wait for it to end or give another "
                                    f"--out")
    finally:
        proc.kill()
        proc.wait()
    with FolderLock(folder, "sweep"):  # the kernel released the killed holder's lock; its file is taken over
        assert (folder / LOCK_FILE).read_text() == f"sweep (pid {os.getpid()})\n"
    assert not (folder / LOCK_FILE).exists()


def test_the_lock_is_reentrant_and_leaves_no_file_nor_a_folder_it_made_empty(tmp_path):
    from cosim.files import LOCK_FILE, FolderLock

    folder = tmp_path / "new" / "er"
    outer = FolderLock(folder, "sweep")
    inner = FolderLock(folder, "sweep")  # the sweep a sweep command runs
    inner.release()
    assert (folder / LOCK_FILE).exists()
    outer.release()
    outer.release()
    assert not (tmp_path / "new").exists()  # made by the lock with its parent, left empty
    with FolderLock(folder, "run"):
        (folder / "results.csv").write_text("t\n")
    assert sorted(p.name for p in folder.iterdir()) == ["results.csv"]


def test_a_link_planted_as_the_lock_file_is_replaced_not_followed(tmp_path):
    from cosim.files import LOCK_FILE, FolderLock

    folder, target = tmp_path / "out", tmp_path / "precious.txt"
    folder.mkdir()
    target.write_text("keep me\n")
    (folder / LOCK_FILE).symlink_to(target)
    with FolderLock(folder, "run"):
        assert not (folder / LOCK_FILE).is_symlink()
    assert target.read_text() == "keep me\n"


def test_a_full_disk_while_the_fmus_are_built_names_the_fmu(tmp_path):
    """RLIMIT_FSIZE (128 kB) stops the first FMU (about 400 kB) as a full disk would."""
    out = tmp_path / "fmus"
    script = textwrap.dedent(f"""
        import resource, signal, sys
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (131072, resource.RLIM_INFINITY))
        from cosim.cli import main
        sys.exit(main(["build", "--no-native", "--out", {str(out)!r}]))
    """)
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True)
    assert proc.returncode == 1, proc.stderr
    assert proc.stderr.splitlines() == [f"auv-cosim build: error: cannot write {out / 'AUVPlant.fmu'}: file too large "
                                        f"(the previous file, if any, is kept)"]
    assert not out.exists() or not [p for p in out.rglob("*") if p.is_file()]
