"""Determinism, interruption, bad input, cache recovery and safe loading."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np
import pytest

from tests.conftest import run_cli
from viewer import cli
from viewer.assets import read_npz, write_npz
from viewer.bake.bakefile import read_bake
from viewer.bake import BakeSettings
from viewer.cache import cached_bake_path, load_or_bake
from viewer.errors import UserError
from viewer.scene import builtin_scene


def test_same_arguments_give_identical_bytes(tmp_path):
    a, b = tmp_path / "a.npz", tmp_path / "b.npz"
    for out in (a, b):
        assert cli.main(["bake", "--resolution", "48", "--samples", "6", "--quiet", "--out", str(out)]) == 0
    assert a.read_bytes() == b.read_bytes()
    c = tmp_path / "c.npz"
    assert cli.main(["bake", "--resolution", "48", "--samples", "6", "--yaw-deg", "0", "--quiet",
                     "--out", str(c)]) == 0
    assert c.read_bytes() != a.read_bytes()


def leftovers(folder):
    return sorted(p.name for p in folder.iterdir())


@pytest.mark.parametrize("pool", [False, True])
def test_interrupt_during_bake_leaves_no_file(tmp_path, monkeypatch, capsys, pool):
    """Interrupted in the middle of the samples: no output, and (with helper processes) no
    process and no shared memory left behind."""
    import multiprocessing

    import viewer.bake as bake_module
    from viewer.bake.parallel import TracePool

    calls = {"n": 0}
    real = TracePool.collect

    def interrupted(self, *args, **kwargs):
        calls["n"] += 1
        if calls["n"] > 3:
            raise KeyboardInterrupt
        return real(self, *args, **kwargs)

    monkeypatch.setattr(TracePool, "collect", interrupted)
    if pool:
        monkeypatch.setattr(bake_module, "POOL_MIN_RAYS", 0)
        monkeypatch.setattr(bake_module, "cores", lambda: 2)
    shm = Path("/dev/shm")
    before = set(shm.iterdir()) if shm.is_dir() else set()
    out = tmp_path / "out.npz"
    assert cli.main(["bake", "--resolution", "32", "--samples", "8", "--quiet", "--out", str(out)]) == 130
    assert calls["n"] == 4
    assert leftovers(tmp_path) == []
    assert "interrupted" in capsys.readouterr().err
    assert not multiprocessing.active_children()
    if shm.is_dir():
        assert set(shm.iterdir()) <= before


def test_interrupt_while_writing_leaves_the_old_file(tmp_path, monkeypatch):
    out = tmp_path / "out.npz"
    out.write_bytes(b"previous contents")
    real = np.lib.format.write_array

    def interrupted(fh, array, **kwargs):
        if array.ndim == 4:  # the samples entry, half-way through the archive
            raise KeyboardInterrupt
        return real(fh, array, **kwargs)

    monkeypatch.setattr(np.lib.format, "write_array", interrupted)
    assert cli.main(["bake", "--resolution", "32", "--samples", "4", "--quiet", "--out", str(out)]) == 130
    assert leftovers(tmp_path) == ["out.npz"]
    assert out.read_bytes() == b"previous contents"


class StreamReader:
    """Reads a child's pipe on a thread, so a test can wait for a line with a deadline and still
    collect everything the child writes afterwards."""

    def __init__(self, pipe):
        import threading

        self.text, self._changed = "", threading.Condition()
        self._thread = threading.Thread(target=self._read, args=(pipe,), daemon=True)
        self._thread.start()

    def _read(self, pipe):
        while chunk := pipe.read(1):  # tqdm ends its lines with "\r": read characters, not lines
            with self._changed:
                self.text += chunk
                self._changed.notify_all()
        with self._changed:
            self.closed = True
            self._changed.notify_all()

    closed = False

    def wait_for(self, needle: str, timeout: float) -> bool:
        """True once ``needle`` was written, False at EOF or after ``timeout`` seconds."""
        deadline = time.monotonic() + timeout
        with self._changed:
            while needle not in self.text and not self.closed:
                left = deadline - time.monotonic()
                if left <= 0:
                    break
                self._changed.wait(left)
            return needle in self.text

    def finish(self, timeout: float = 60) -> str:
        self._thread.join(timeout)
        return self.text


def test_sigint_to_a_running_bake(tmp_path):
    out = tmp_path / "big.npz"
    proc = subprocess.Popen([sys.executable, "-m", "viewer", "bake", "--resolution", "512", "--samples", "128",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    err = StreamReader(proc.stderr)
    try:
        # the sun's samples' progress bar: the sky is traced and the sun's shadow rays under way
        assert err.wait_for("bake:", timeout=120), f"no progress line from the bake: {err.text!r}"
        assert proc.poll() is None, "the bake finished before it could be interrupted"
        proc.send_signal(signal.SIGINT)
        proc.wait(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    text = err.finish()
    assert proc.returncode == 130, text
    assert "Traceback" not in text
    assert leftovers(tmp_path) == []


def test_ctrl_c_to_the_process_group_of_a_bake_with_helpers(tmp_path):
    """Ctrl-C reaches every process of the terminal's group: the bake and its tracing helpers. One
    line, exit 130, no traceback from any helper, no file and no process left."""
    out = tmp_path / "big.npz"
    proc = subprocess.Popen([sys.executable, "-m", "viewer", "bake", "--resolution", "512", "--samples", "128",
                             "--out", str(out)], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                            start_new_session=True)
    deadline = time.time() + 60
    while time.time() < deadline and proc.poll() is None:  # wait until the sun's samples are traced
        time.sleep(0.5)
        children = subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True, text=True).stdout.split()
        if len(children) > 1:
            time.sleep(2.0)
            break
    assert proc.poll() is None, "the bake finished before it could be interrupted"
    os.killpg(proc.pid, signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 130, err
    assert "Traceback" not in err and err.strip().splitlines()[-1].startswith("dynlight: interrupted"), err
    assert leftovers(tmp_path) == []
    for _ in range(50):  # multiprocessing's resource tracker leaves a moment after the bake
        if subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True).returncode == 1:
            break
        time.sleep(0.1)
    assert subprocess.run(["pgrep", "-g", str(proc.pid)], capture_output=True).returncode == 1  # none left


@pytest.mark.parametrize("args, message", [
    (["--scene", "no-such-scene"], "unknown scene"),
    (["--resolution", "0"], "--resolution"),
    (["--samples", "-3"], "--samples"),
    (["--samples", "many"], "--samples"),
    (["--scene", "missing/scene.glb"], "not found"),
    (["--scene", "{corrupt}"], "cannot read scene file"),
    (["--scene", "{empty}"], "scene file"),
])
def test_bad_input_is_one_line_and_exit_2(tmp_path, args, message):
    corrupt = tmp_path / "corrupt.glb"
    corrupt.write_bytes(b"glTF\x02\x00\x00\x00" + os.urandom(64))
    empty = tmp_path / "empty.obj"
    empty.write_text("# nothing here\n")
    args = [a.format(corrupt=corrupt, empty=empty) for a in args]
    out = tmp_path / "out" / "bake.npz"
    proc = run_cli("bake", *args, "--quiet", "--out", out)
    assert proc.returncode == 2, proc.stderr
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("dynlight: error:") and message in lines[0], proc.stderr
    assert not out.exists() and not out.parent.exists()


def test_out_must_be_an_npz_file(tmp_path):
    proc = run_cli("bake", "--resolution", "16", "--samples", "2", "--out", tmp_path)
    assert proc.returncode == 2 and "directory" in proc.stderr


def test_corrupt_cache_is_detected_and_rebuilt(tmp_path, monkeypatch, capsys):
    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path / "cache"))
    scene = builtin_scene("thesis-room")
    settings = BakeSettings(resolution=32, samples=4, sky_rays=8, shadow_rays=2)
    path, _, arrays = load_or_bake(scene, settings, progress=False, log=lambda *_: None)
    assert path == cached_bake_path(scene, settings) and path.parent == tmp_path / "cache"
    good = path.read_bytes()

    def damaged_versions():
        yield good[: len(good) // 2]  # truncated
        flipped = bytearray(good)
        flipped[len(good) // 3] ^= 0xFF  # one bad byte inside the compressed samples
        yield bytes(flipped)
        yield b""  # empty

    for damaged in damaged_versions():
        path.write_bytes(damaged)
        messages = []
        again, _, rebuilt = load_or_bake(scene, settings, progress=False, log=messages.append)
        assert "baking again" in capsys.readouterr().err
        assert not any("using cached" in m for m in messages)
        assert again.read_bytes() == good
        assert np.array_equal(rebuilt["samples"], arrays["samples"])
    messages = []
    load_or_bake(scene, settings, progress=False, log=messages.append)
    assert any("using cached" in m for m in messages)


def test_cache_key_follows_the_bake_parameters(tmp_path, monkeypatch):
    monkeypatch.setenv("DYNLIGHT_CACHE_DIR", str(tmp_path))
    scene = builtin_scene("thesis-room")
    base = cached_bake_path(scene, BakeSettings())
    assert cached_bake_path(scene, BakeSettings(samples=64)) != base
    assert cached_bake_path(scene, BakeSettings(shadow_rays=4)) != base
    assert cached_bake_path(builtin_scene("five-cubes"), BakeSettings()) != base
    assert cached_bake_path(scene, BakeSettings()) == base


def test_loader_refuses_object_arrays(tmp_path):
    path = tmp_path / "evil.npz"
    np.savez(path, meta=np.asarray('{"format": "dynlight-bake", "version": 1}'),
             samples=np.array([{"a": 1}], dtype=object))
    with pytest.raises(UserError, match="object arrays"):
        read_bake(path)
    with pytest.raises(ValueError):
        write_npz(tmp_path / "x.npz", {"bad": np.array([None], dtype=object)}, {})


@pytest.mark.parametrize("change, message", [
    (lambda m, a: m.update(format="something-else"), "format"),
    (lambda m, a: m.update(version=99), "version"),
    (lambda m, a: a.update(mask=a["mask"][:-1]), "mask"),
    (lambda m, a: a.update(samples=a["samples"].astype(np.float32)), "samples"),
    (lambda m, a: a.pop("toward_sun"), "toward_sun"),
])
def test_loader_rejects_mismatched_files(small_bake_path, tmp_path, change, message):
    meta, arrays = read_bake(small_bake_path)
    change(meta, arrays)
    bad = tmp_path / "bad.npz"
    write_npz(bad, arrays, meta)
    with pytest.raises(UserError, match=message):
        read_bake(bad)


def test_not_a_zip_file(tmp_path):
    bad = tmp_path / "plain.npz"
    bad.write_text("hello")
    with pytest.raises(UserError, match="corrupt"):
        read_npz(bad)
    assert not zipfile.is_zipfile(bad)


def _typed_options():
    """(command, flag, a value its type refuses) for every option of every command whose type is one
    of viewer/cli/types.py's."""
    from viewer.cli import types

    bad = {types.positive_int: "0", types.integer: "many", types.number: "many", types.phase: "1.5",
           types.phases: "0.5,2", types.size: "big", types.mode: "raytrace", types.camera: "1,2",
           types.view_quantizer: "jpeg"}
    parser = cli.build_parser()
    for name, sub in parser._subparsers._group_actions[0].choices.items():
        for action in sub._actions:
            if action.option_strings and action.type in bad:
                yield name, action.option_strings[0], bad[action.type]


def test_every_typed_option_refuses_a_bad_value_in_one_line(capsys):
    seen = set()
    for command, flag, value in _typed_options():
        positional = {"encode": ["b.npz"], "expand": ["c.npz"], "cache": ["list"]}.get(command, [])
        with pytest.raises(SystemExit) as exc:
            cli.main([command, *positional, flag, value])
        lines = capsys.readouterr().err.strip().splitlines()
        assert exc.value.code == 2 and len(lines) == 1, (command, flag, lines)
        assert lines[0].startswith(f"dynlight: error: argument {flag}: "), (command, flag, lines)
        seen.add(flag)
    assert {"--resolution", "--phase", "--phases", "--size", "--mode", "--camera", "--quant", "--bounces",
            "--speed", "--seconds", "--factor"} <= seen


def test_every_command_s_help_is_written(capsys):
    parser = cli.build_parser()
    for name, sub in parser._subparsers._group_actions[0].choices.items():
        text = sub.format_help()  # a stray '%' in a help string would raise here
        assert text.startswith(f"usage: dynlight {name}"), name
    assert all(name in parser.format_help() for name in cli.COMMANDS)
