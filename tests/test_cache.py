"""The bake cache: XDG_CACHE_HOME, stale temporary files, the size cap with
least-recently-used eviction, `dynlight cache list|clear`; and where export-scenes writes (item 12)."""

from __future__ import annotations

import os
import time
from pathlib import Path

import pytest

from tests.conftest import run_cli
from viewer import cache
from viewer.resources import asset_dir


@pytest.fixture
def cache_at(tmp_path, monkeypatch):
    folder = tmp_path / "cache"
    folder.mkdir()
    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(folder))
    monkeypatch.delenv("DYNLIGHT_CACHE_MAX_GB", raising=False)
    monkeypatch.setattr(cache, "_in_use", set())
    return folder


def fake_entry(folder: Path, name: str, size: int, age_s: float) -> Path:
    path = folder / name
    path.write_bytes(b"\0" * size)
    when = time.time() - age_s
    os.utime(path, (when, when))
    return path


# --- where the cache is ------------------------------------------------------------------

def test_a_relative_xdg_cache_home_is_ignored(tmp_path, monkeypatch):
    monkeypatch.delenv("DYNLIGHT_CACHE_DIR", raising=False)
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    monkeypatch.setenv("XDG_CACHE_HOME", "relative/cache")
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "dynlight"
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert cache.cache_dir() == tmp_path / "xdg" / "dynlight"
    monkeypatch.setenv("XDG_CACHE_HOME", "")
    assert cache.cache_dir() == tmp_path / "home" / ".cache" / "dynlight"


# --- stale temporary files ----------------------------------------------------------------

def test_stale_temporary_files_are_swept_and_nothing_else(cache_at, tmp_path):
    stale = fake_entry(cache_at, ".bake-thesis-room-1024-128-0123456789abcdef0123.npz.k2j_x9.tmp", 10, 7200)
    fresh = fake_entry(cache_at, ".bake-thesis-room-1024-128-0123456789abcdef0123.npz.a8b3kk.tmp", 10, 60)
    other = fake_entry(cache_at, ".notes.txt.abc.tmp", 10, 7200)  # not one of ours
    outside = fake_entry(tmp_path, "precious", 10, 7200)
    link = cache_at / ".bake-x.npz.zzz.tmp"
    link.symlink_to(outside)
    os.utime(link, (time.time() - 7200,) * 2, follow_symlinks=False)
    proc = run_cli("cache", "list", env={"DYNLIGHT_CACHE_DIR": str(cache_at)})
    assert proc.returncode == 0, proc.stderr
    assert not stale.exists()
    assert fresh.exists() and other.exists() and outside.exists() and link.is_symlink()


def test_a_bake_into_the_cache_sweeps_stale_temporary_files(cache_at):
    from viewer.bake import BakeSettings
    from viewer.scene import load_scene

    stale = fake_entry(cache_at, ".bake-old.npz.q1w2e3.tmp", 10, 7200)
    cache.load_or_bake(load_scene("thesis-room"), BakeSettings(resolution=32, samples=2), progress=False,
                       log=lambda *a: None)
    assert not stale.exists()


# --- size cap, least recently used first ------------------------------------------------------

def test_the_cap_evicts_least_recently_used_first(cache_at, monkeypatch):
    monkeypatch.setenv("DYNLIGHT_CACHE_MAX_GB", str(2500 / 1e9))  # 2500 bytes
    oldest = fake_entry(cache_at, "bake-a-8-2-aaaa.npz", 1000, 400)
    used = fake_entry(cache_at, "bake-b-8-2-bbbb.npz", 1000, 300)
    middle = fake_entry(cache_at, "bake-c-8-2-cccc.npz", 1000, 200)
    new = fake_entry(cache_at, "bake-d-8-2-dddd-k32-affine8-none.npz", 1000, 0)
    unrelated = fake_entry(cache_at, "my-notes.npz", 5000, 1000)  # not a cache entry: never touched
    cache.touch(used)  # its last use is now: most recent
    removed = cache.enforce_cap(just_written=new)
    assert [e.path for e in removed] == [oldest, middle]
    assert used.exists() and new.exists() and unrelated.exists()


def test_the_entry_just_written_and_those_in_use_are_never_evicted(cache_at, monkeypatch):
    monkeypatch.setenv("DYNLIGHT_CACHE_MAX_GB", "0")
    in_use = fake_entry(cache_at, "bake-a-8-2-aaaa.npz", 1000, 900)
    cache.touch(in_use)
    os.utime(in_use, (time.time() - 900,) * 2)  # used long ago by the clock, but still in use here
    other = fake_entry(cache_at, "bake-b-8-2-bbbb.npz", 1000, 100)
    new = fake_entry(cache_at, "user-0123456789abcdef0123-k32-affine8-none.npz", 1000, 0)
    cache.enforce_cap(just_written=new)
    assert in_use.exists() and new.exists() and not other.exists()


def test_a_bake_into_a_full_cache_evicts_the_oldest_and_keeps_its_own(cache_at, monkeypatch):
    from viewer.bake import BakeSettings
    from viewer.scene import load_scene

    monkeypatch.setenv("DYNLIGHT_CACHE_MAX_GB", str(1e6 / 1e9))  # 1 MB: room for the new bake only
    old = fake_entry(cache_at, "bake-old-16-2-0000.npz", 999_000, 3600)
    path, _, _ = cache.load_or_bake(load_scene("thesis-room"), BakeSettings(resolution=32, samples=2),
                                    progress=False, log=lambda *a: None)
    assert path.exists() and not old.exists()
    # using the cached file touches it
    os.utime(path, (time.time() - 3600,) * 2)
    cache.load_or_bake(load_scene("thesis-room"), BakeSettings(resolution=32, samples=2), progress=False,
                       log=lambda *a: None)
    assert time.time() - path.stat().st_mtime < 60


def test_a_bad_cap_is_one_line(cache_at):
    proc = run_cli("cache", "list", env={"DYNLIGHT_CACHE_DIR": str(cache_at), "DYNLIGHT_CACHE_MAX_GB": "-1"})
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1 and "DYNLIGHT_CACHE_MAX_GB" in proc.stderr


# --- dynlight cache list | clear ---------------------------------------------------------------

def test_cache_list_and_clear(cache_at):
    env = {"DYNLIGHT_CACHE_DIR": str(cache_at)}
    a = fake_entry(cache_at, "bake-thesis-room-1024-128-aaaa.npz", 3_000_000, 86400)
    b = fake_entry(cache_at, "bake-thesis-room-1024-128-aaaa-k32-affine8-none.npz", 1_000_000, 60)
    keep = fake_entry(cache_at, "README.txt", 10, 0)
    proc = run_cli("cache", "list", env=env)
    assert proc.returncode == 0, proc.stderr
    lines = proc.stdout.splitlines()
    assert [line.split()[-1] for line in lines[:2]] == [b.name, a.name]  # most recently used first
    assert "3.0 MB" in lines[1] and time.strftime("%Y-%m-%d", time.localtime(a.stat().st_mtime)) in lines[1]
    assert lines[-1].startswith("cache: 2 entries, 4.0 MB of the 4.0 GB cap") and str(cache_at) in lines[-1]
    proc = run_cli("cache", "clear", env=env)
    assert proc.returncode == 0 and "removed 2 entries (4.0 MB)" in proc.stdout, proc.stdout
    assert not a.exists() and not b.exists() and keep.exists()
    proc = run_cli("cache", "list", env=env)
    assert proc.stdout.splitlines()[-1].startswith("cache: 0 entries")


# --- export-scenes (item 12) -----------------------------------------------------------------

def test_export_scenes_writes_into_the_current_directory(tmp_path):
    installed = sorted((asset_dir() / "scenes").glob("*.glb"))
    before = {p: p.stat().st_mtime_ns for p in installed}
    proc = run_cli("export-scenes", cwd=tmp_path)
    assert proc.returncode == 0, proc.stderr
    assert sorted(p.name for p in tmp_path.glob("*.glb")) == ["five-cubes.glb", "thesis-room.glb"]
    assert {p: p.stat().st_mtime_ns for p in installed} == before  # the package's copies untouched
    proc = run_cli("export-scenes", "--out-dir", tmp_path / "sub", cwd=tmp_path)
    assert proc.returncode == 0 and len(list((tmp_path / "sub").glob("*.glb"))) == 2
    (tmp_path / "file").write_text("x")
    proc = run_cli("export-scenes", "--out-dir", tmp_path / "file")
    assert proc.returncode == 2 and proc.stderr.count("\n") == 1
