"""The kernels' numba caches go together: a change to any kernel module's source clears them
all, because a kernel that calls another module's kernel has the callee compiled into its own
cached code (numba keys that cache on the caller's file only)."""

from __future__ import annotations

from pathlib import Path

from planner import kernels
from planner.kernels import interp_at


def _setup(tmp_path: Path) -> tuple[Path, Path]:
    src, cache = tmp_path / "kernels", tmp_path / "kernels" / "__pycache__"
    cache.mkdir(parents=True)
    (src / "a.py").write_text("x = 1\n")
    (src / "b.py").write_text("y = 2\n")
    for name in ("a.f-1.py311.nbi", "a.f-1.py311.1.nbc", "b.g-3.py311.nbi"):
        (cache / name).write_bytes(b"cached")
    (cache / "a.cpython-311.pyc").write_bytes(b"bytecode")
    return src, cache


def test_unstamped_caches_are_cleared_then_kept_until_a_source_changes(tmp_path):
    src, cache = _setup(tmp_path)
    assert kernels.refresh_stale_caches(src, [cache])  # no stamp yet: compiled from unknown sources
    assert not list(cache.glob("*.nb?"))
    assert (cache / "a.cpython-311.pyc").exists()  # only numba's files go
    assert (cache / kernels._STAMP).read_text().strip() == kernels.sources_digest(src)
    (cache / "a.f-1.py311.nbi").write_bytes(b"compiled now")
    assert not kernels.refresh_stale_caches(src, [cache])  # same sources: kept
    assert (cache / "a.f-1.py311.nbi").exists()
    (src / "b.py").write_text("y = 3\n")  # another module changed: a's cache may inline it
    assert kernels.refresh_stale_caches(src, [cache])
    assert not (cache / "a.f-1.py311.nbi").exists()


def test_a_missing_cache_folder_is_made_with_its_stamp(tmp_path):
    src, _ = _setup(tmp_path)
    other = tmp_path / "mirror" / "kernels"
    kernels.refresh_stale_caches(src, [other])
    assert (other / kernels._STAMP).read_text().strip() == kernels.sources_digest(src)


def test_digest_depends_on_names_and_contents(tmp_path):
    src, _ = _setup(tmp_path)
    d0 = kernels.sources_digest(src)
    (src / "b.py").rename(src / "c.py")
    d1 = kernels.sources_digest(src)
    (src / "c.py").write_text("y = 2 \n")
    assert len({d0, d1, kernels.sources_digest(src)}) == 3


def test_numba_cache_dir_is_one_of_the_folders(tmp_path, monkeypatch):
    monkeypatch.setenv("NUMBA_CACHE_DIR", str(tmp_path / "nc"))
    folder = Path(kernels.__file__).resolve().parent
    found = kernels.cache_folders(folder)
    assert found[0] == folder / "__pycache__"
    assert found[1].is_relative_to(tmp_path / "nc") and found[1].parts[-2:] == ("planner", "kernels")


def test_the_package_caches_carry_the_current_digest():
    interp_at.interp_at.compiled()  # any kernel: the first compile in a process checks the caches
    folder = Path(kernels.__file__).resolve().parent
    stamp = folder / "__pycache__" / kernels._STAMP
    assert stamp.read_text().strip() == kernels.sources_digest(folder)
